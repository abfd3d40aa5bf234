"""Every fixed list of choices, declared once (light: no imports beyond typing).

Each is a ``Literal`` type (what dataclass fields are annotated with, so the CLI's
flags take their choices from it) and the tuple of its values (what validation and
messages read). The lists open to new entries are registries instead: the algorithms
(:mod:`lesr_torchrl.algorithms`), the LLM backends (:mod:`lesr_torchrl.llm`), the
feedback modes (:mod:`lesr_torchrl.prompts.feedback`) and the search's schedules
(:mod:`lesr_torchrl.search.schedules`).

Examples:
    >>> "no_state" in MODES, "baseline" in CANDIDATE_MODES
    (True, False)
"""

from __future__ import annotations

from typing import Literal, get_args

__all__ = [
    "CANDIDATE_MODES",
    "EXECUTORS",
    "FINAL_BUDGETS",
    "LIPSCHITZ_MODES",
    "LOGGERS",
    "LOSSES",
    "METHODS",
    "MODES",
    "PRECISIONS",
    "CandidateMode",
    "ExecutorName",
    "FinalBudget",
    "LipschitzMode",
    "LoggerName",
    "LossImpl",
    "Method",
    "Mode",
    "Precision",
]

# The LESR chain's modes (transforms): what the policy reads, whether r_i is added.
Mode = Literal["lesr", "no_intrinsic", "no_state", "intrinsic_only", "drop_source", "baseline"]
# What candidates train with: the modes without "baseline" (the final baseline arm's).
CandidateMode = Literal["lesr", "no_intrinsic", "no_state", "intrinsic_only", "drop_source"]
# The LipschitzMonitor's modes.
LipschitzMode = Literal["reward", "return", "spectral"]
Method = Literal["lesr", "eureka"]
ExecutorName = Literal["local", "ray", "inline"]
FinalBudget = Literal["same", "equal"]
# TD3's loss implementation.
LossImpl = Literal["fast", "stock"]
LoggerName = Literal["csv", "tensorboard", "wandb", "none"]
# The learner's arithmetic: float32, or bfloat16 matmuls under autocast.
Precision = Literal["fp32", "bf16-mixed"]

MODES: tuple[str, ...] = get_args(Mode)
CANDIDATE_MODES: tuple[str, ...] = get_args(CandidateMode)
LIPSCHITZ_MODES: tuple[str, ...] = get_args(LipschitzMode)
METHODS: tuple[str, ...] = get_args(Method)
EXECUTORS: tuple[str, ...] = get_args(ExecutorName)
FINAL_BUDGETS: tuple[str, ...] = get_args(FinalBudget)
LOSSES: tuple[str, ...] = get_args(LossImpl)
LOGGERS: tuple[str, ...] = get_args(LoggerName)
PRECISIONS: tuple[str, ...] = get_args(Precision)

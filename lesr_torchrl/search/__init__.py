"""The LESR search (the paper's Algorithm 1): sample, train concurrently, feed back,
select, evaluate; resume.

One module a job:

- :mod:`~lesr_torchrl.search.loop`: the loop, :func:`run_search` and :func:`resume`;
- :mod:`~lesr_torchrl.search.config`: :class:`SearchConfig`, its presets, the
  checks made before a run directory exists, :func:`read_run_config`;
- :mod:`~lesr_torchrl.search.methods`: what LESR and the EUREKA-style baseline
  do differently (prompts, checking, training mode and weight, offline writer);
- :mod:`~lesr_torchrl.search.feedback`: what the LLM is shown of the candidates
  (by ``--feedback``, whose modes are :mod:`lesr_torchrl.prompts.feedback`'s) and the
  improvement metric;
- :mod:`~lesr_torchrl.search.schedules`: how an iteration's candidates train
  (``--schedule``: ``full``, ``halving``, or one added with ``register_schedule``), and
  :mod:`~lesr_torchrl.search.racing`, the halving race;
- :mod:`~lesr_torchrl.search.progress`: the live view of the trainings.

The run directory's layout and its atomic writes are :mod:`lesr_torchrl.rundir`'s.

Examples:
    >>> from lesr_torchrl.search import SearchConfig
    >>> SearchConfig.from_preset("smoke").effective_counts()
    (2, 2)
"""

from __future__ import annotations

from lesr_torchrl._lazy import lazy_getattr
from lesr_torchrl.search.config import (
    CANDIDATE_MODES,
    EXECUTORS,
    FINAL_BUDGETS,
    LIMIT_FACTOR,
    LIMIT_FLOOR_S,
    METHODS,
    PRESETS,
    REFERENCE_STEPS_PER_S,
    CandidateMode,
    ExecutorName,
    FinalBudget,
    Method,
    SearchConfig,
    read_run_config,
    training_limit_s,
)

__all__ = [
    "CANDIDATE_MODES",
    "EXECUTORS",
    "FINAL_BUDGETS",
    "LIMIT_FACTOR",
    "LIMIT_FLOOR_S",
    "METHODS",
    "PRESETS",
    "REFERENCE_STEPS_PER_S",
    "CandidateMode",
    "ExecutorName",
    "FinalBudget",
    "Method",
    "SearchConfig",
    "improvement",
    "read_run_config",
    "resume",
    "run_search",
    "training_limit_s",
    "visible_feedback",
]

# The loop's names are loaded on first use, so that the command line's parsers
# (which read the presets and choices) import no more than the configuration.
_LAZY = {
    "improvement": "lesr_torchrl.search.feedback",
    "visible_feedback": "lesr_torchrl.search.feedback",
    "resume": "lesr_torchrl.search.loop",
    "run_search": "lesr_torchrl.search.loop",
}

__getattr__ = lazy_getattr(__name__, _LAZY, globals())

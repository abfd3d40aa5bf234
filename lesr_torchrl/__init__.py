"""LESR: LLM-Empowered State Representation for RL, as TorchRL components.

The front door: everything a TorchRL training script needs is importable from the
package root. Importing the package is cheap: each name is loaded on first use, so
torch, torchrl and the LLM SDKs are imported only when a name that needs them is.

Examples:
    >>> import lesr_torchrl
    >>> task = lesr_torchrl.get_task("Swimmer-v5")
    >>> task.source_dim
    8
    >>> lesr_torchrl.policy_key("lesr")
    'joint_state'
"""

from __future__ import annotations

import sys
import types

from lesr_torchrl._lazy import lazy_getattr

__all__ = [
    "CandidateResult",
    "LipschitzMonitor",
    "SearchConfig",
    "TrainConfig",
    "__version__",
    "check_answer",
    "check_code",
    "get_task",
    "lesr_transforms",
    "list_tasks",
    "load_task_file",
    "make_base_env",
    "make_env",
    "make_llm",
    "policy_key",
    "register_algorithm",
    "register_backend",
    "register_feedback",
    "register_schedule",
    "register_task",
    "run_search",
    "train",
]

__version__ = "0.1.0"

# name -> the module that defines it (imported on first use).
_LAZY = {
    "CandidateResult": "lesr_torchrl.results",
    "LipschitzMonitor": "lesr_torchrl.monitor",
    "SearchConfig": "lesr_torchrl.search",
    "TrainConfig": "lesr_torchrl.train",
    "check_answer": "lesr_torchrl.codegen",
    "check_code": "lesr_torchrl.codegen",
    "get_task": "lesr_torchrl.tasks",
    "lesr_transforms": "lesr_torchrl.transforms",
    "list_tasks": "lesr_torchrl.tasks",
    "load_task_file": "lesr_torchrl.tasks",
    "make_base_env": "lesr_torchrl.transforms",
    "make_env": "lesr_torchrl.transforms",
    "make_llm": "lesr_torchrl.llm",
    "policy_key": "lesr_torchrl.transforms",
    "register_algorithm": "lesr_torchrl.algorithms",
    "register_backend": "lesr_torchrl.llm",
    "register_feedback": "lesr_torchrl.prompts.feedback",
    "register_schedule": "lesr_torchrl.search.schedules",
    "register_task": "lesr_torchrl.tasks",
    "run_search": "lesr_torchrl.search",
    "train": "lesr_torchrl.train",
}

__getattr__ = lazy_getattr(__name__, _LAZY, globals())


class _Package(types.ModuleType):
    """The package module, where ``lesr_torchrl.train`` stays the function.

    ``train`` is both a function of the front door and the submodule that defines it;
    importing the submodule sets the package attribute to the module, which would turn
    ``from lesr_torchrl import train`` into a module depending on what was imported
    before. Reach the module with ``from lesr_torchrl.train import ...``.
    """

    def __setattr__(self, name: str, value: object) -> None:
        if name == "train" and isinstance(value, types.ModuleType):
            value = value.train
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package


def __dir__() -> list[str]:
    return sorted(__all__)

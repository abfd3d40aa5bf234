"""The task registry: every paper task, its description and per-dimension state
details, how to flatten its observation, its success rule and metric.

Importing this package is light (plain data); gymnasium is imported by
:func:`make_gym_env` and the functions that build envs.

Examples:
    >>> from lesr_torchrl.tasks import get_task, list_tasks
    >>> task = get_task("Swimmer-v5")
    >>> task.source_dim, task.action_dim, task.metric
    (8, 2, 'return')
    >>> len([t for t in list_tasks() if t.family != "custom"]) >= 12
    True
"""

from __future__ import annotations

from lesr_torchrl.tasks.base import DEFAULT_DICT_PARTS, DIM_KINDS, StateDim, SuccessRule, Task
from lesr_torchrl.tasks.envs import flatten_source_state, make_gym_env, sample_source_states
from lesr_torchrl.tasks.registry import (
    PAPER_TASK_IDS,
    get_task,
    list_tasks,
    load_task_file,
    register_task,
)

__all__ = [
    "DEFAULT_DICT_PARTS",
    "DIM_KINDS",
    "PAPER_TASK_IDS",
    "StateDim",
    "SuccessRule",
    "Task",
    "flatten_source_state",
    "get_task",
    "list_tasks",
    "load_task_file",
    "make_gym_env",
    "register_task",
    "sample_source_states",
]

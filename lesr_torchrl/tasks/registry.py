"""The task registry: built-in paper tasks plus the user's own. Light module.

A user task file (TOML or JSON) holds one or more tasks in the :meth:`Task.to_dict`
form. TOML example (``my_tasks.toml``)::

    [[task]]
    id = "Pendulum-Swingup"
    env_id = "Pendulum-v1"
    description = "Swing the pendulum up and keep it upright; reward -(theta^2 + ...)."
    action_dim = 1
    max_episode_steps = 200

    [[task.dims]]
    name = "cos_theta"
    description = "cosine of the pendulum angle (1 when upright)"
    unit = ""
    kinds = ["angle"]

    [[task.dims]]
    name = "sin_theta"
    description = "sine of the pendulum angle"
    unit = ""
    kinds = ["angle"]

    [[task.dims]]
    name = "theta_dot"
    description = "angular velocity of the pendulum"
    unit = "rad/s"
    kinds = ["angular_velocity"]

JSON: ``{"tasks": [{...same keys...}]}``, a list of tasks, or a single task object.
Optional keys: ``env_kwargs`` (table), ``obs_parts`` (list of ``[key, indices or
null]`` for dict observations), ``metric``, ``success`` (``{kind, threshold,
info_key, terminate}``), ``intrinsic_weight``, ``family``, ``reward``
(``"module:function"``), ``goal_hint``.
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

from lesr_torchrl.tasks._custom import CUSTOM_TASKS
from lesr_torchrl.tasks._mujoco import MUJOCO_TASKS
from lesr_torchrl.tasks._robotics import ROBOTICS_TASKS
from lesr_torchrl.tasks.base import Task

__all__ = ["PAPER_TASK_IDS", "get_task", "list_tasks", "load_task_file", "register_task"]

_REGISTRY: dict[str, Task] = {}

# The 12 tasks of the paper, in its table order (PointMaze-Toy is the appendix toy).
PAPER_TASK_IDS = tuple(t.id for t in MUJOCO_TASKS + ROBOTICS_TASKS)


def register_task(task: Task, *, overwrite: bool = False) -> Task:
    """Add a task to the registry.

    Args:
        task: the task; its ``dims`` must be indexed 0..d-1 in order.
        overwrite: replace a task already registered under the same id.

    Returns:
        The task, for chaining.

    Raises:
        ValueError: the id is taken (and ``overwrite`` is false), or the dims are not
            indexed 0..d-1, or a ``pairs_with`` names a group of another length.

    Examples:
        >>> from lesr_torchrl.tasks import StateDim, Task, register_task
        >>> t = Task(id="MyPendulum", env_id="Pendulum-v1", description="Swing up.",
        ...          dims=(StateDim(0, "cos", "cos of angle", ""),
        ...                StateDim(1, "sin", "sin of angle", ""),
        ...                StateDim(2, "w", "angular velocity", "rad/s")),
        ...          action_dim=1)
        >>> register_task(t, overwrite=True).source_dim
        3
    """
    if not isinstance(task, Task):
        raise TypeError(f"register_task takes a Task, got {type(task).__name__}")
    if task.id in _REGISTRY and not overwrite and _REGISTRY[task.id] != task:
        raise ValueError(
            f"task {task.id!r} is already registered; pass overwrite=True to replace it "
            "or choose another id"
        )
    _validate(task)
    _REGISTRY[task.id] = task
    return task


def _validate(task: Task) -> None:
    indices = [d.index for d in task.dims]
    if indices != list(range(len(indices))):
        raise ValueError(
            f"task {task.id!r}: dims must be indexed 0..{len(indices) - 1} in order, got {indices}"
        )
    if not task.dims:
        raise ValueError(f"task {task.id!r} describes no source-state dimension")
    names = [d.name for d in task.dims]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"task {task.id!r}: dim names must be unique, repeated: {dup}")
    groups = task.groups()
    for d in task.dims:
        if d.pairs_with:
            if d.pairs_with not in groups:
                raise ValueError(
                    f"task {task.id!r}: dim {d.name!r} pairs with unknown group "
                    f"{d.pairs_with!r}; known groups: {sorted(groups)}"
                )
            if len(groups[d.pairs_with]) != len(groups.get(d.group, ())):
                raise ValueError(
                    f"task {task.id!r}: group {d.group!r} and its pair {d.pairs_with!r} "
                    "must have the same number of dims"
                )
    if task.metric == "success" and task.success is None:
        raise ValueError(f"task {task.id!r} scores success rate but has no success rule")


def get_task(task_id: str | Task) -> Task:
    """The registered task ``task_id``.

    Args:
        task_id: a registry id, e.g. ``"Swimmer-v5"`` or ``"FetchPush"`` (a
            :class:`Task` is returned as is, so functions can take either).

    Case does not matter when it picks out one task (``"swimmer-v5"``).

    Raises:
        KeyError: unknown id; the message suggests the closest ids and lists the known
            ones.

    Examples:
        >>> from lesr_torchrl.tasks import get_task
        >>> get_task("Hopper-v5").source_dim
        11
        >>> get_task("antmaze-open").id
        'AntMaze-Open'
        >>> try:
        ...     get_task("Swimer-v5")
        ... except KeyError as err:
        ...     print(err.args[0].split(" known")[0])
        unknown task 'Swimer-v5'; did you mean 'Swimmer-v5'?
    """
    if isinstance(task_id, Task):
        return task_id
    task = _REGISTRY.get(task_id)
    if task is not None:
        return task
    folded = [t for key, t in _REGISTRY.items() if key.casefold() == str(task_id).casefold()]
    if len(folded) == 1:
        return folded[0]
    import difflib
    import re

    lower = {key.casefold(): key for key in _REGISTRY}
    query = str(task_id).casefold()
    # Ids the query starts (``antmaze``), then spellings close to it (``swimer-v5``).
    close = [key for key in lower if key.startswith(query)]

    def likeness(key: str) -> float:  # against the id with and without its version
        bare = re.sub(r"-v\d+$", "", key)
        return max(difflib.SequenceMatcher(None, query, k).ratio() for k in (key, bare))

    ranked = sorted((k for k in lower if k not in close), key=likeness, reverse=True)
    close = (close + [k for k in ranked if likeness(k) >= 0.75])[:3]
    hint = f"did you mean {' or '.join(repr(lower[c]) for c in close)}? " if close else ""
    raise KeyError(
        f"unknown task {task_id!r}; {hint}known tasks: {', '.join(_REGISTRY)} "
        "(register your own with register_task or load_task_file)"
    )


def list_tasks() -> list[Task]:
    """Every registered task, built-in ones first in the paper's order.

    Examples:
        >>> from lesr_torchrl.tasks import list_tasks
        >>> "AntMaze-Large" in [t.id for t in list_tasks()]
        True
    """
    return list(_REGISTRY.values())


def load_task_file(path: str | Path, *, overwrite: bool = False) -> list[Task]:
    """Register the tasks of a TOML or JSON file (format in this module's docstring).

    Args:
        path: a ``.toml`` or ``.json`` file.
        overwrite: replace tasks already registered under the same ids.

    Returns:
        The tasks read, registered.

    Examples:
        >>> import json, tempfile
        >>> from lesr_torchrl.tasks import load_task_file
        >>> spec = {"id": "MyPendulumFile", "env_id": "Pendulum-v1",
        ...         "description": "Swing up.", "action_dim": 1,
        ...         "dims": [{"name": "cos", "description": "cos of angle", "unit": ""},
        ...                  {"name": "sin", "description": "sin of angle", "unit": ""},
        ...                  {"name": "w", "description": "angular velocity",
        ...                   "unit": "rad/s", "kinds": ["angular_velocity"]}]}
        >>> with tempfile.NamedTemporaryFile("w", suffix=".json", delete=False) as f:
        ...     json.dump(spec, f)
        >>> [t.id for t in load_task_file(f.name, overwrite=True)]
        ['MyPendulumFile']
    """
    path = Path(path)
    text = path.read_text(encoding="utf-8")
    if path.suffix.lower() == ".toml":
        data = tomllib.loads(text)
    elif path.suffix.lower() == ".json":
        data = json.loads(text)
    else:
        raise ValueError(f"{path}: a task file must end in .toml or .json")
    if isinstance(data, dict):
        raw = data.get("task", data.get("tasks", data))
    else:
        raw = data
    entries = raw if isinstance(raw, list) else [raw]
    if not entries:
        raise ValueError(f"{path}: no task found; write one [[task]] table per task")
    tasks = []
    for entry in entries:
        try:
            tasks.append(Task.from_dict(entry))
        except (TypeError, ValueError) as err:
            raise ValueError(f"{path}: {err}") from err
    for task in tasks:
        register_task(task, overwrite=overwrite)
    return tasks


for _task in MUJOCO_TASKS + ROBOTICS_TASKS + CUSTOM_TASKS:
    register_task(_task)

"""Plain values describing a task: what the LLM reads and how the env is built.

Light module: no gymnasium, torch or torchrl import.

Groups and pairs. Dimensions that belong together share a ``group`` name, listed in
axis order (x, y, z; a quaternion as w, x, y, z): ``"torso_quat"``, ``"grip_pos"``,
``"object_pos"``, ``"goal_pos"``. A position group whose target is another group
names it in ``pairs_with`` on each of its dims (FetchPush: the ``"object_pos"`` dims
carry ``pairs_with="goal_pos"``); paired groups have the same length and the same
axis order, so ``s[object_idx] - s[goal_idx]`` is the offset to the goal and its norm
the distance. :meth:`Task.groups` and :meth:`Task.pairs` return the indices.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any, Literal

__all__ = ["DEFAULT_DICT_PARTS", "DIM_KINDS", "StateDim", "SuccessRule", "Task"]

# The source state of a dict observation when a task gives no ``obs_parts``.
DEFAULT_DICT_PARTS: tuple[tuple[str, None], ...] = (("observation", None), ("desired_goal", None))

# Kind tags used by the offline proposer (and the consistency benchmark) to pick
# features. A dimension may carry several, e.g. ("angle", "joint").
DIM_KINDS = (
    "position",  # a coordinate of a body (x, y or z), m
    "height",  # vertical coordinate, m
    "angle",  # an angle (joint or body orientation), rad
    "quaternion",  # a component of an orientation quaternion
    "velocity",  # linear velocity, m/s (Fetch: m per 0.04 s step)
    "forward_velocity",  # velocity along the task's forward direction, m/s
    "angular_velocity",  # rad/s (Fetch: rad per step)
    "goal",  # a goal coordinate (desired_goal), m
    "relative_position",  # an offset between two bodies, m
    "gripper",  # gripper finger state
    "joint",  # a hinge/slide joint of the robot (with "angle" or "angular_velocity")
    "orientation",  # an Euler angle of a free body (with "angle")
    "force",  # a force or impact sensor reading
    "flag",  # a discrete indicator (e.g. door open: 1, else -1)
    "other",
)


@dataclass(frozen=True)
class StateDim:
    """One dimension of the source state, as the LLM reads it.

    Args:
        index: position in the flattened source state ``s``.
        name: short identifier, e.g. ``"torso_z"``.
        description: the meaning of the dimension, from the env's documentation.
        unit: physical unit, e.g. ``"m"``, ``"rad"``, ``"m/s"``, ``"rad/s"``, ``""``.
        kinds: tags from :data:`DIM_KINDS`.
        group: dims that belong together (e.g. the 4 components of a quaternion, or
            x/y of one body share a group name such as ``"torso_xy"``), in axis
            order; ``""`` if none.
        pairs_with: for a position group, the group it should reach (its goal),
            e.g. ``"goal_pos"``; ``""`` if none. See the module docstring.
    """

    index: int
    name: str
    description: str
    unit: str
    kinds: tuple[str, ...] = ("other",)
    group: str = ""
    pairs_with: str = ""


@dataclass(frozen=True)
class SuccessRule:
    """When an episode of a robotics task counts as a success.

    ``kind``:
        - ``"abs_reward_below"``: success when ``|r| < threshold`` (FetchPush: 0.05).
        - ``"abs_reward_above"``: success when ``|r| > threshold`` (AdroitHandDoor:
          0.9 * 20, AdroitHandHammer: 0.9 * 25).
        - ``"info"``: success when ``info[info_key]`` is truthy (AntMaze: ``"success"``).

    ``terminate``: the episode ends at the first success (the paper's rule).
    """

    kind: Literal["abs_reward_below", "abs_reward_above", "info"]
    threshold: float = 0.0
    info_key: str = "success"
    terminate: bool = True

    def is_success(self, reward: float, info: dict[str, Any]) -> bool:
        """Whether one step with this reward and info is a success.

        Examples:
            >>> SuccessRule("abs_reward_below", 0.05).is_success(-0.03, {})
            True
        """
        if self.kind == "abs_reward_below":
            return abs(float(reward)) < self.threshold
        if self.kind == "abs_reward_above":
            return abs(float(reward)) > self.threshold
        return bool(info.get(self.info_key, False))


@dataclass(frozen=True)
class Task:
    """A task of the registry.

    Args:
        id: registry id, e.g. ``"Swimmer-v5"`` or ``"AntMaze-Open"``.
        env_id: the gymnasium id passed to ``gymnasium.make``.
        env_kwargs: keyword arguments for ``gymnasium.make``.
        description: the task description the LLM reads.
        dims: every source-state dimension, in order.
        obs_parts: how the source state is assembled from the env's observation:
            ``()`` for a plain Box observation; for dict observations a sequence of
            ``(key, indices)`` pairs, concatenated in order, ``indices`` ``None`` for
            the whole entry (the default is ``observation`` then ``desired_goal``).
        action_dim: size of the action vector.
        metric: ``"return"`` (mean episode return) or ``"success"`` (success rate).
        success: the success rule (robotics tasks), else ``None``.
        intrinsic_weight: default ``w`` of ``r + w * r_i`` (paper: 0.02 MuJoCo,
            0.2 robotics).
        family: ``"mujoco"``, ``"robotics"`` or ``"custom"``.
        max_episode_steps: episode time limit (``None``: the env's own).
        reward: optional ``"module:function"`` computing a replacement extrinsic
            reward ``f(obs, action, next_obs, reward, info) -> float`` (custom tasks
            such as Walker Jump); ``None`` keeps the env's reward.
        goal_hint: for robotics tasks the prompt asks the functions to help the agent
            first coordinate its body and then reach the goal.
    """

    id: str
    env_id: str
    description: str
    dims: tuple[StateDim, ...]
    action_dim: int
    metric: Literal["return", "success"] = "return"
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    obs_parts: tuple[tuple[str, tuple[int, ...] | None], ...] = ()
    success: SuccessRule | None = None
    intrinsic_weight: float = 0.02
    family: str = "mujoco"
    max_episode_steps: int | None = None
    reward: str | None = None
    goal_hint: bool = False

    @property
    def source_dim(self) -> int:
        """d, the number of source-state dimensions."""
        return len(self.dims)

    def groups(self) -> dict[str, tuple[int, ...]]:
        """Indices of every named group, in axis order.

        Examples:
            >>> from lesr_torchrl.tasks import get_task
            >>> get_task("FetchPush").groups()["goal_pos"]
            (25, 26, 27)
        """
        out: dict[str, list[int]] = {}
        for dim in self.dims:
            if dim.group:
                out.setdefault(dim.group, []).append(dim.index)
        return {name: tuple(idx) for name, idx in out.items()}

    def pairs(self) -> list[tuple[tuple[int, ...], tuple[int, ...]]]:
        """``(position indices, goal indices)`` for each group with ``pairs_with``.

        Examples:
            >>> from lesr_torchrl.tasks import get_task
            >>> get_task("FetchPush").pairs()[1]  # block -> goal; [0] is gripper -> block
            ((3, 4, 5), (25, 26, 27))
        """
        groups = self.groups()
        seen: list[tuple[tuple[int, ...], tuple[int, ...]]] = []
        for dim in self.dims:
            if dim.pairs_with and dim.group:
                pair = (groups[dim.group], groups[dim.pairs_with])
                if pair not in seen:
                    seen.append(pair)
        return seen

    def dims_with(self, kind: str) -> tuple[int, ...]:
        """Indices of the dims tagged ``kind`` (one of :data:`DIM_KINDS`)."""
        return tuple(d.index for d in self.dims if kind in d.kinds)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict; :meth:`from_dict` reads it back (also the task-file format)."""
        return {
            "id": self.id,
            "env_id": self.env_id,
            "description": self.description,
            "action_dim": self.action_dim,
            "metric": self.metric,
            "env_kwargs": dict(self.env_kwargs),
            "obs_parts": [[key, None if idx is None else list(idx)] for key, idx in self.obs_parts],
            "success": None if self.success is None else asdict(self.success),
            "intrinsic_weight": self.intrinsic_weight,
            "family": self.family,
            "max_episode_steps": self.max_episode_steps,
            "reward": self.reward,
            "goal_hint": self.goal_hint,
            "dims": [
                {
                    "name": d.name,
                    "description": d.description,
                    "unit": d.unit,
                    "kinds": list(d.kinds),
                    "group": d.group,
                    "pairs_with": d.pairs_with,
                }
                for d in self.dims
            ],
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Task:
        """Build a task from :meth:`to_dict` output or a task file's table.

        ``dims`` entries need ``name``, ``description`` and ``unit``; ``index`` is
        optional (the position in the list) but, when given, must match it.
        """
        data = dict(data)
        missing = [
            k for k in ("id", "env_id", "description", "dims", "action_dim") if k not in data
        ]
        if missing:
            raise ValueError(
                f"task {data.get('id', '?')!r} lacks {missing}; a task needs id, env_id, "
                "description, action_dim and a dims list"
            )
        dims = []
        for i, raw in enumerate(data.pop("dims")):
            raw = dict(raw)
            index = int(raw.pop("index", i))
            if index != i:
                raise ValueError(
                    f"task {data['id']!r}: dims[{i}] says index {index}; list the dims in "
                    "source-state order (the index is their position)"
                )
            raw["kinds"] = tuple(raw.get("kinds", ("other",)))
            bad = [k for k in raw["kinds"] if k not in DIM_KINDS]
            if bad:
                raise ValueError(
                    f"task {data['id']!r}: dims[{i}] has unknown kinds {bad}; use {DIM_KINDS}"
                )
            dims.append(StateDim(index=i, **raw))
        success = data.pop("success", None)
        if isinstance(success, dict):
            success = SuccessRule(**success)
        obs_parts = tuple(_obs_part(data["id"], p) for p in data.pop("obs_parts", ()) or ())
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(
                f"task {data['id']!r}: unknown fields {unknown}; known: {sorted(known)}"
            )
        return cls(dims=tuple(dims), success=success, obs_parts=obs_parts, **data)


def _obs_part(task_id: str, part: Any) -> tuple[str, tuple[int, ...] | None]:
    """One ``obs_parts`` entry from a file: ``"key"``, ``[key]``, ``[key, null]`` (the
    whole entry; TOML has no null, so the one-element form) or ``[key, [indices]]``."""
    if isinstance(part, str):
        return part, None
    part = list(part)
    if len(part) == 1 or (len(part) == 2 and part[1] is None):
        return str(part[0]), None
    if len(part) == 2 and part[1]:
        return str(part[0]), tuple(int(i) for i in part[1])
    raise ValueError(
        f"task {task_id!r}: obs_parts entry {part!r} must be [key] for the whole entry or "
        "[key, [indices]] with at least one index"
    )

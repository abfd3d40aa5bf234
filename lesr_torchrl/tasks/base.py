"""Plain values describing a task: what the LLM reads and how the env is built.

Light module: no gymnasium, torch or torchrl import.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

__all__ = ["StateDim", "SuccessRule", "Task"]

# Kind tags used by the offline proposer (and the consistency benchmark) to pick
# features. A dimension may carry several, e.g. ("angle", "joint").
DIM_KINDS = (
    "position",  # a coordinate of a body (x, y or z), m
    "height",  # vertical coordinate, m
    "angle",  # an angle (joint or body orientation), rad
    "quaternion",  # a component of an orientation quaternion
    "velocity",  # linear velocity, m/s
    "forward_velocity",  # velocity along the task's forward direction, m/s
    "angular_velocity",  # rad/s
    "goal",  # a goal coordinate (desired_goal), m
    "relative_position",  # an offset between two bodies, m
    "gripper",  # gripper finger state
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
            x/y of one body share a group name such as ``"torso_xy"``); ``""`` if none.
    """

    index: int
    name: str
    description: str
    unit: str
    kinds: tuple[str, ...] = ("other",)
    group: str = ""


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
        return len(self.dims)

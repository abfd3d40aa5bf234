"""Replacement rewards: the custom Walker tasks (paper appendix "Two New Task
Descriptions": jump in place, and stand with the legs apart) and the PointMaze toy's
negative distance (paper appendix "Toy Example Settings").

Each reward is ``f(obs, action, next_obs, reward, info) -> float`` on Walker2d-v5's
17-dim observation (see ``Task.reward``); it is read on ``next_obs``, the state the
action led to, as gymnasium's own MuJoCo rewards are. Light module: plain float
arithmetic, so the functions take numpy arrays or lists alike.
"""

from __future__ import annotations

import math
from typing import Any

__all__ = [
    "JUMP_HEIGHT_WEIGHT",
    "pointmaze_negative_distance",
    "SPLIT_MAX_SPREAD",
    "SPLIT_SPREAD_WEIGHT",
    "STANDING_HEIGHT",
    "walker_jump_reward",
    "walker_split_legs_reward",
]

# Torso height of Walker2d standing upright at reset (init_qpos[1] of walker2d.xml).
STANDING_HEIGHT = 1.25
HEALTHY_REWARD = 1.0  # as Walker2d-v5's healthy_reward
JUMP_HEIGHT_WEIGHT = 10.0  # one 10 cm jump is worth one healthy step
DRIFT_WEIGHT = 0.5  # penalty per m/s of forward/backward drift: the task is "in place"
CTRL_COST_WEIGHT = 1e-3  # as Walker2d-v5's ctrl_cost_weight
SPLIT_SPREAD_WEIGHT = 2.0
SPLIT_MAX_SPREAD = 1.5  # rad; a wider split earns nothing more

# Walker2d-v5 observation indices (exclude_current_positions_from_observation=True).
_TORSO_Z, _THIGH_RIGHT, _THIGH_LEFT, _TORSO_VX = 0, 2, 5, 8


def _ctrl_cost(action) -> float:
    return CTRL_COST_WEIGHT * float(sum(float(a) * float(a) for a in action))


def walker_jump_reward(obs, action, next_obs, reward: float, info: dict[str, Any]) -> float:
    """Walker Jump: jump up and down in place.

    ``r = 1 + 10 * max(z - 1.25, 0) - 0.5 * |vx| - 1e-3 * |a|^2`` with ``z`` the torso
    height and ``vx`` the torso forward velocity of ``next_obs``: height above the
    standing height is paid, drifting along x and effort are charged. The env's own
    termination (torso height outside (0.8, 2.0) m or angle outside (-1, 1) rad) stays.

    Args:
        obs: the observation before the step (unused; part of the reward signature).
        action: the 6 torques.
        next_obs: the observation after the step.
        reward: the env's own reward (unused).
        info: the env's info dict (unused).

    Examples:
        >>> s = [1.35] + [0.0] * 7 + [0.2] + [0.0] * 8
        >>> round(walker_jump_reward(s, [0.0] * 6, s, 0.0, {}), 6)
        1.9
    """
    z = float(next_obs[_TORSO_Z])
    vx = float(next_obs[_TORSO_VX])
    return (
        HEALTHY_REWARD
        + JUMP_HEIGHT_WEIGHT * max(z - STANDING_HEIGHT, 0.0)
        - DRIFT_WEIGHT * abs(vx)
        - _ctrl_cost(action)
    )


def walker_split_legs_reward(obs, action, next_obs, reward: float, info: dict[str, Any]) -> float:
    """Walker Split Legs: stand still with the legs apart.

    ``r = 1 + 2 * min(|q_thigh_right - q_thigh_left|, 1.5) - 0.5 * |vx| - 1e-3 * |a|^2``
    on ``next_obs``: the angle between the two thighs is paid up to 1.5 rad, moving
    along x and effort are charged; falling ends the episode as in Walker2d.

    Args:
        obs: the observation before the step (unused).
        action: the 6 torques.
        next_obs: the observation after the step.
        reward: the env's own reward (unused).
        info: the env's info dict (unused).

    Examples:
        >>> s = [1.2, 0.0, -0.3, 0.0, 0.0, 0.5] + [0.0] * 11
        >>> round(walker_split_legs_reward(s, [0.0] * 6, s, 0.0, {}), 6)
        2.6
    """
    spread = abs(float(next_obs[_THIGH_RIGHT]) - float(next_obs[_THIGH_LEFT]))
    vx = float(next_obs[_TORSO_VX])
    return (
        HEALTHY_REWARD
        + SPLIT_SPREAD_WEIGHT * min(spread, SPLIT_MAX_SPREAD)
        - DRIFT_WEIGHT * abs(vx)
        - _ctrl_cost(action)
    )


def pointmaze_negative_distance(
    obs, action, next_obs, reward: float, info: dict[str, Any]
) -> float:
    """PointMaze toy: minus the Euclidean distance from the ball to the goal.

    gymnasium-robotics' dense PointMaze reward is ``exp(-distance)``; the paper's toy
    example uses ``-distance`` (appendix "Toy Example Settings"), read on ``next_obs``
    (the dict observation after the step).

    Examples:
        >>> o = {"achieved_goal": [0.0, 0.0], "desired_goal": [3.0, 4.0]}
        >>> pointmaze_negative_distance(o, [0.0, 0.0], o, 0.0, {})
        -5.0
    """
    a, g = next_obs["achieved_goal"], next_obs["desired_goal"]
    return -math.sqrt(sum((float(x) - float(y)) ** 2 for x, y in zip(a, g, strict=True)))

"""Custom tasks: Walker2d with a behaviour's reward (paper appendix "Two New Task
Descriptions"). They show how a user adds a novel task: the same env and source state,
a new description, and a replacement reward named by ``Task.reward``.
"""

from __future__ import annotations

from lesr_torchrl.tasks._mujoco import WALKER_BODY, WALKER_DIMS
from lesr_torchrl.tasks.base import Task

__all__ = ["CUSTOM_TASKS"]

_WALKER_JUMP = Task(
    id="Walker2d-Jump",
    env_id="Walker2d-v5",
    description=(
        f"{WALKER_BODY} The goal is to jump in place: push off the ground with both legs so "
        "that the torso rises above its standing height of 1.25 m, again and again, without "
        "moving forward or backward, by applying torques on the six hinges connecting the "
        "seven body parts. Reward per step: 1 for staying healthy, plus 10 times the torso "
        "height above 1.25 m (zero when lower), minus 0.5 times the absolute forward velocity "
        "of the torso, minus 1e-3 times the squared norm of the action. The episode "
        "terminates when the walker is unhealthy: torso height outside (0.8, 2.0) m or torso "
        "angle outside (-1, 1) rad; otherwise it lasts 1000 steps."
    ),
    dims=WALKER_DIMS,
    action_dim=6,
    max_episode_steps=1000,
    intrinsic_weight=0.02,
    family="custom",
    reward="lesr_torchrl.tasks.custom_rewards:walker_jump_reward",
)

_WALKER_SPLIT = Task(
    id="Walker2d-SplitLegs",
    env_id="Walker2d-v5",
    description=(
        f"{WALKER_BODY} The goal is to stand in place with the legs apart: keep the torso "
        "upright and open a wide angle between the two thighs (each thigh joint turns "
        "between -150 and 0 degrees, 0 hanging straight down) without falling or walking, "
        "by applying torques on the six hinges connecting the seven body parts. Reward "
        "per step: 1 for staying healthy, plus 2 "
        "times the absolute difference between the right and left thigh joint angles "
        "(capped at 1.5 rad), minus 0.5 times the absolute forward velocity of the torso, "
        "minus 1e-3 times the squared norm of the action. The episode terminates when the "
        "walker is unhealthy: torso height outside (0.8, 2.0) m or torso angle outside "
        "(-1, 1) rad; otherwise it lasts 1000 steps."
    ),
    dims=WALKER_DIMS,
    action_dim=6,
    max_episode_steps=1000,
    intrinsic_weight=0.02,
    family="custom",
    reward="lesr_torchrl.tasks.custom_rewards:walker_split_legs_reward",
)

CUSTOM_TASKS = (_WALKER_JUMP, _WALKER_SPLIT)

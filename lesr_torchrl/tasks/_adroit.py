"""The Adroit hand tasks of the paper (door, hammer; dense rewards). Light module:
plain data.

Dimension texts follow the observation tables of the installed gymnasium-robotics
environments (``gymnasium_robotics/envs/adroit_hand``). Part of the Gym-Robotics
family: :mod:`lesr_torchrl.tasks._robotics` lists them with the others.
"""

from __future__ import annotations

from lesr_torchrl.tasks._rows import _W_ROBOTICS, _dims, _joint_angles
from lesr_torchrl.tasks.base import SuccessRule, Task

__all__ = ["ADROIT_TASKS"]

_FINGERS = [
    ("FFJ3", "horizontal MCP joint of the forefinger (adduction/abduction)"),
    ("FFJ2", "vertical MCP joint of the forefinger (flexion/extension)"),
    ("FFJ1", "PIP joint of the forefinger (flexion/extension)"),
    ("FFJ0", "DIP joint of the forefinger"),
    ("MFJ3", "horizontal MCP joint of the middle finger (adduction/abduction)"),
    ("MFJ2", "vertical MCP joint of the middle finger (flexion/extension)"),
    ("MFJ1", "PIP joint of the middle finger (flexion/extension)"),
    ("MFJ0", "DIP joint of the middle finger"),
    ("RFJ3", "horizontal MCP joint of the ring finger (adduction/abduction)"),
    ("RFJ2", "vertical MCP joint of the ring finger (flexion/extension)"),
    ("RFJ1", "PIP joint of the ring finger"),
    ("RFJ0", "DIP joint of the ring finger"),
    ("LFJ4", "CMC joint of the little finger"),
    ("LFJ3", "horizontal MCP joint of the little finger (adduction/abduction)"),
    ("LFJ2", "vertical MCP joint of the little finger (flexion/extension)"),
    ("LFJ1", "PIP joint of the little finger (flexion/extension)"),
    ("LFJ0", "DIP joint of the little finger"),
    ("THJ4", "horizontal CMC joint of the thumb"),
    ("THJ3", "vertical CMC joint of the thumb"),
    ("THJ2", "horizontal MCP joint of the thumb (adduction/abduction)"),
    ("THJ1", "vertical MCP joint of the thumb (flexion/extension)"),
    ("THJ0", "IP joint of the thumb (flexion/extension)"),
]
_WRIST = [
    ("WRJ1", "horizontal wrist joint (radial/ulnar deviation)"),
    ("WRJ0", "vertical wrist joint (flexion/extension)"),
]

_ADROIT_BODY = (
    "The environment is based on the Adroit manipulation platform, a 28 degree of freedom "
    "system which consists of a 24 degrees of freedom ShadowHand and a 4 degree of freedom "
    "arm. Actions are absolute target angular positions of the hand and arm joints, scaled "
    "to [-1, 1]."
)


def _xyz(prefix: str, what: str, group: str, pairs_with: str = "", kinds=("position",)) -> list:
    return [
        (f"{prefix}_{a}", f"{a} position of {what}", "m", kinds, group, pairs_with) for a in "xyz"
    ]


_DOOR_ROWS = [
    *_joint_angles(
        [
            ("ARRx", "vertical arm joint"),
            ("ARRy", "horizontal arm joint"),
            ("ARRz", "arm roll joint"),
            *_WRIST,
            *_FINGERS,
        ]
    ),
    ("latch_angle", "angular position of the door latch", "rad", ("angle", "joint")),
    (
        "door_hinge_angle",
        "angular position of the door hinge (open when above 1.35)",
        "rad",
        ("angle", "joint"),
    ),
    *_xyz("palm", "the centre of the palm", "palm_pos", "handle_pos"),
    *_xyz("handle", "the door handle", "handle_pos"),
    *[
        (
            f"palm_minus_handle_{a}",
            f"{a} position of the palm centre minus that of the handle",
            "m",
            ("relative_position",),
            "palm_handle_rel",
        )
        for a in "xyz"
    ],
    ("door_open", "1 if the door hinge is opened more than 1.0 rad, otherwise -1", "", ("flag",)),
]

_DOOR = Task(
    id="AdroitHandDoor",
    env_id="AdroitHandDoor-v1",
    description=(
        f"{_ADROIT_BODY} The task is to undo the latch and swing the door open; the door "
        "handle position is randomized at each reset. Reward per step (dense): 0.1 times the "
        "palm-to-handle Euclidean distance (added with a positive sign by the installed "
        "environment), minus 0.1 * (hinge angle - 1.57)^2, minus 1e-5 times the sum of "
        "squared joint velocities, plus 2 if the hinge angle exceeds 0.2 rad, plus 8 more if "
        "it exceeds 1.0 rad, plus 10 more if it exceeds 1.35 rad. The episode succeeds and "
        "ends when |reward| > 0.9 * 20 (the door is open past 1.35 rad); otherwise it lasts "
        "200 steps."
    ),
    dims=_dims(_DOOR_ROWS),
    action_dim=28,
    metric="success",
    success=SuccessRule("abs_reward_above", threshold=0.9 * 20),
    intrinsic_weight=_W_ROBOTICS,
    family="robotics",
    max_episode_steps=200,
    goal_hint=True,
)

_HAMMER_ROWS = [
    *_joint_angles(
        [("ARRx", "vertical arm joint"), ("ARRy", "horizontal arm joint"), *_WRIST, *_FINGERS]
    ),
    (
        "nail_insertion",
        "insertion displacement of the nail into the board",
        "m",
        ("position", "joint"),
    ),
    *[
        (
            f"hammer_v{a}",
            f"linear velocity of the hammer in the {a} direction (clipped to [-1, 1])",
            "m/s",
            ("velocity",),
            "hammer_vel",
        )
        for a in "xyz"
    ],
    *[
        (
            f"hammer_w{a}",
            f"angular velocity of the hammer around the {a} axis (clipped to [-1, 1])",
            "rad/s",
            ("angular_velocity",),
            "hammer_angvel",
        )
        for a in "xyz"
    ],
    *_xyz("palm", "the centre of the palm", "palm_pos", "hammer_pos"),
    *_xyz("hammer", "the hammer's centre of mass", "hammer_pos", "nail_pos"),
    *[
        (
            f"hammer_rot_{a}",
            f"rotation of the hammer around the {a} axis (Euler angle)",
            "rad",
            ("angle", "orientation"),
            "hammer_rot",
        )
        for a in "xyz"
    ],
    *_xyz("nail", "the nail head", "nail_pos", kinds=("position", "goal")),
    (
        "nail_impact",
        "force on the head of the nail (touch sensor, clipped to [-1, 1])",
        "N",
        ("force",),
    ),
]

_HAMMER = Task(
    id="AdroitHandHammer",
    env_id="AdroitHandHammer-v1",
    description=(
        f"{_ADROIT_BODY} The task is to pick up the hammer and drive the nail into the board; "
        "the nail position is randomized at each reset. Reward per step (dense): 0.1 times "
        "the palm-to-hammer Euclidean distance (added with a positive sign by the installed "
        "environment), minus the hammer-head-to-nail distance, minus 10 times the "
        "nail-to-board distance, minus 0.01 times the norm of the joint velocities, plus 2 "
        "if the hammer is lifted above 0.04 m, plus 25 if the nail is within 0.02 m of the "
        "board, plus 75 more within 0.01 m. The episode succeeds and ends when |reward| > "
        "0.9 * 25 (the nail is driven in); otherwise it lasts 200 steps."
    ),
    dims=_dims(_HAMMER_ROWS),
    action_dim=26,
    metric="success",
    success=SuccessRule("abs_reward_above", threshold=0.9 * 25),
    intrinsic_weight=_W_ROBOTICS,
    family="robotics",
    max_episode_steps=200,
    goal_hint=True,
)

ADROIT_TASKS = (_DOOR, _HAMMER)

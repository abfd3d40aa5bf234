"""The Gym-Robotics tasks of the paper: the mazes and FetchPush here, the Adroit hand
tasks from :mod:`lesr_torchrl.tasks._adroit`. Light module: plain data.

Dimension texts follow the observation tables of the installed gymnasium-robotics
environments (``gymnasium_robotics/envs/{maze,fetch}``). Ids of the
dense-reward variants; AntMaze and PointMaze run with ``continuing_task=False`` and
``reset_target=False`` so an episode ends at the goal, as in the paper.
"""

from __future__ import annotations

from lesr_torchrl.tasks._adroit import ADROIT_TASKS
from lesr_torchrl.tasks._mujoco import ANT_BODY, ANT_ROWS
from lesr_torchrl.tasks._rows import _W_ROBOTICS, _dims
from lesr_torchrl.tasks.base import SuccessRule, Task

__all__ = ["ROBOTICS_TASKS", "TOY_MAZE"]

_MAZE_KWARGS = {"continuing_task": False, "reset_target": False}

# Maze maps copied from gymnasium_robotics.envs.maze.maps (1 = wall, 0 = free; rows
# top to bottom) so the prompt can show the layout without importing the package.
_OPEN = [
    [1, 1, 1, 1, 1, 1, 1],
    [1, 0, 0, 0, 0, 0, 1],
    [1, 0, 0, 0, 0, 0, 1],
    [1, 0, 0, 0, 0, 0, 1],
    [1, 1, 1, 1, 1, 1, 1],
]
_MEDIUM = [
    [1, 1, 1, 1, 1, 1, 1, 1],
    [1, 0, 0, 1, 1, 0, 0, 1],
    [1, 0, 0, 1, 0, 0, 0, 1],
    [1, 1, 0, 0, 0, 1, 1, 1],
    [1, 0, 0, 1, 0, 0, 0, 1],
    [1, 0, 1, 0, 0, 1, 0, 1],
    [1, 0, 0, 0, 1, 0, 0, 1],
    [1, 1, 1, 1, 1, 1, 1, 1],
]
_LARGE = [
    [1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1],
    [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 1],
    [1, 0, 1, 1, 0, 1, 0, 1, 0, 1, 0, 1],
    [1, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 1],
    [1, 0, 1, 1, 1, 1, 0, 1, 1, 1, 0, 1],
    [1, 0, 0, 1, 0, 1, 0, 0, 0, 0, 0, 1],
    [1, 1, 0, 1, 0, 1, 0, 1, 0, 1, 1, 1],
    [1, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1],
    [1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1],
]


def _toy_map(size: int = 10) -> list[list[int | str]]:
    """The toy maze of the paper's appendix: ``size`` x ``size`` with an outer wall, the
    agent reset at the bottom-left free cell ("r") and the goal at the top-right ("g")."""
    rows: list[list[int | str]] = [[1] * size]
    for _ in range(size - 2):
        rows.append([1] + [0] * (size - 2) + [1])
    rows.append([1] * size)
    rows[size - 2][1] = "r"
    rows[1][size - 2] = "g"
    return rows


TOY_MAZE = _toy_map()


def _maze_text(maze: list[list], scaling: float) -> str:
    """The map as text for the LLM, with the cell-to-coordinate rule of MazeEnv."""
    sym = {1: "#", 0: ".", "r": "S", "g": "G", "c": "."}
    lines = ["".join(sym[c] for c in row) for row in maze]
    rows, cols = len(maze), len(maze[0])
    return (
        f"The maze map ({rows} rows x {cols} columns, '#' wall, '.' free"
        + (", 'S' start, 'G' goal" if any("r" in r for r in maze) else "")
        + "; the first row is the top, at the largest y):\n"
        + "\n".join(lines)
        + f"\nEach cell is {scaling:g} m wide; the centre of the cell in row i, column j "
        f"(from 0) is at x = (j + 0.5) * {scaling:g} - {cols * scaling / 2:g}, "
        f"y = {rows * scaling / 2:g} - (i + 0.5) * {scaling:g}."
    )


# ----- AntMaze ------------------------------------------------------------------


def _antmaze_rows() -> list:
    rows = []
    for row in ANT_ROWS:
        name, desc, unit, kinds, *rest = row
        # No forward direction in a maze: torso_vx is a plain velocity there.
        kinds = tuple(k for k in kinds if k != "forward_velocity")
        rows.append((name, desc, unit, kinds, *rest))
    return rows + [
        (
            "torso_x",
            "x-coordinate of the torso (the achieved goal)",
            "m",
            ("position",),
            "torso_xy",
            "goal_xy",
        ),
        (
            "torso_y",
            "y-coordinate of the torso (the achieved goal)",
            "m",
            ("position",),
            "torso_xy",
            "goal_xy",
        ),
        (
            "goal_x",
            "x-coordinate of the goal the torso must reach",
            "m",
            ("goal", "position"),
            "goal_xy",
        ),
        (
            "goal_y",
            "y-coordinate of the goal the torso must reach",
            "m",
            ("goal", "position"),
            "goal_xy",
        ),
    ]


def _antmaze(size: str, env_id: str, maze: list[list], steps: int) -> Task:
    return Task(
        id=f"AntMaze-{size}",
        env_id=env_id,
        description=(
            f"{ANT_BODY} The task is for the ant to reach a target goal in a closed maze "
            f"({size.lower()} maze) by applying torques on the eight hinges connecting the two "
            "body parts of each leg and the torso (nine body parts and eight hinges). At each "
            "reset the start cell and the goal cell are drawn at random among the free cells, "
            "with uniform noise of +-1 m on the x and y coordinates. Reward per step (dense): "
            "the negative Euclidean distance between the torso (x, y) and the goal (x, y). The "
            "episode succeeds and terminates when that distance is at most 0.45 m; otherwise "
            f"it lasts {steps} steps. Only reaching the goal or the time limit ends an "
            "episode (the ant may flip over).\n" + _maze_text(maze, 4.0)
        ),
        dims=_dims(_antmaze_rows()),
        action_dim=8,
        metric="success",
        # 27-dim ant observation as in Ant-v5 of the paper: no contact forces.
        env_kwargs={**_MAZE_KWARGS, "include_cfrc_ext_in_observation": False},
        # AntMaze's observation omits the torso x, y (they are the achieved goal): the
        # source state carries them so the agent knows where it is.
        obs_parts=(("observation", None), ("achieved_goal", None), ("desired_goal", None)),
        success=SuccessRule("info", info_key="success"),
        intrinsic_weight=_W_ROBOTICS,
        family="robotics",
        max_episode_steps=steps,
        goal_hint=True,
    )


# ----- FetchPush ----------------------------------------------------------------

_FETCH_ROWS = [
    (
        "grip_x",
        "gripper (end effector) x position in global coordinates",
        "m",
        ("position",),
        "grip_pos",
        "object_pos",
    ),
    (
        "grip_y",
        "gripper (end effector) y position in global coordinates",
        "m",
        ("position",),
        "grip_pos",
        "object_pos",
    ),
    (
        "grip_z",
        "gripper (end effector) z position in global coordinates",
        "m",
        ("position", "height"),
        "grip_pos",
        "object_pos",
    ),
    (
        "block_x",
        "block x position in global coordinates",
        "m",
        ("position",),
        "object_pos",
        "goal_pos",
    ),
    (
        "block_y",
        "block y position in global coordinates",
        "m",
        ("position",),
        "object_pos",
        "goal_pos",
    ),
    (
        "block_z",
        "block z position in global coordinates",
        "m",
        ("position", "height"),
        "object_pos",
        "goal_pos",
    ),
    ("block_rel_x", "block x minus gripper x", "m", ("relative_position",), "object_rel_pos"),
    ("block_rel_y", "block y minus gripper y", "m", ("relative_position",), "object_rel_pos"),
    ("block_rel_z", "block z minus gripper z", "m", ("relative_position",), "object_rel_pos"),
    (
        "finger_right",
        "joint displacement of the right gripper finger",
        "m",
        ("gripper",),
        "gripper_state",
    ),
    (
        "finger_left",
        "joint displacement of the left gripper finger",
        "m",
        ("gripper",),
        "gripper_state",
    ),
    (
        "block_rot_x",
        "global x rotation of the block (XYZ Euler angles)",
        "rad",
        ("angle", "orientation"),
        "object_rot",
    ),
    (
        "block_rot_y",
        "global y rotation of the block (XYZ Euler angles)",
        "rad",
        ("angle", "orientation"),
        "object_rot",
    ),
    (
        "block_rot_z",
        "global z rotation of the block (XYZ Euler angles)",
        "rad",
        ("angle", "orientation"),
        "object_rot",
    ),
    (
        "block_velp_x",
        "block linear velocity in x relative to the gripper, times dt = 0.04 s",
        "m/step",
        ("velocity",),
        "object_velp",
    ),
    (
        "block_velp_y",
        "block linear velocity in y relative to the gripper, times dt = 0.04 s",
        "m/step",
        ("velocity",),
        "object_velp",
    ),
    (
        "block_velp_z",
        "block linear velocity in z relative to the gripper, times dt = 0.04 s",
        "m/step",
        ("velocity",),
        "object_velp",
    ),
    (
        "block_velr_x",
        "block angular velocity around x, times dt = 0.04 s",
        "rad/step",
        ("angular_velocity",),
        "object_velr",
    ),
    (
        "block_velr_y",
        "block angular velocity around y, times dt = 0.04 s",
        "rad/step",
        ("angular_velocity",),
        "object_velr",
    ),
    (
        "block_velr_z",
        "block angular velocity around z, times dt = 0.04 s",
        "rad/step",
        ("angular_velocity",),
        "object_velr",
    ),
    (
        "grip_velp_x",
        "gripper linear velocity in x, times dt = 0.04 s",
        "m/step",
        ("velocity",),
        "grip_velp",
    ),
    (
        "grip_velp_y",
        "gripper linear velocity in y, times dt = 0.04 s",
        "m/step",
        ("velocity",),
        "grip_velp",
    ),
    (
        "grip_velp_z",
        "gripper linear velocity in z, times dt = 0.04 s",
        "m/step",
        ("velocity",),
        "grip_velp",
    ),
    (
        "finger_right_vel",
        "right gripper finger velocity, times dt = 0.04 s",
        "m/step",
        ("velocity", "gripper"),
        "gripper_vel",
    ),
    (
        "finger_left_vel",
        "left gripper finger velocity, times dt = 0.04 s",
        "m/step",
        ("velocity", "gripper"),
        "gripper_vel",
    ),
    (
        "goal_x",
        "x coordinate of the target position for the block",
        "m",
        ("goal", "position"),
        "goal_pos",
    ),
    (
        "goal_y",
        "y coordinate of the target position for the block",
        "m",
        ("goal", "position"),
        "goal_pos",
    ),
    (
        "goal_z",
        "z coordinate of the target position for the block",
        "m",
        ("goal", "position"),
        "goal_pos",
    ),
]

_FETCH_PUSH = Task(
    id="FetchPush",
    env_id="FetchPushDense-v4",
    description=(
        "The robot is a 7-DoF Fetch Mobile Manipulator with a two-fingered parallel gripper. "
        "The task is to push a block on a table to a target position with the gripper, which "
        "is locked in a closed configuration. The robot is controlled by small displacements "
        "of the gripper in Cartesian coordinates (action[0:3] = dx, dy, dz; action[3] is "
        "unused since the gripper is closed), and the inverse kinematics are computed "
        "internally by MuJoCo. Reward per step (dense): the negative Euclidean distance "
        "between the block position and the target position. The episode succeeds and ends "
        "when |reward| < 0.05, i.e. the block is within 5 cm of the target; otherwise it "
        "lasts 50 steps."
    ),
    dims=_dims(_FETCH_ROWS),
    action_dim=4,
    metric="success",
    obs_parts=(("observation", None), ("desired_goal", None)),
    success=SuccessRule("abs_reward_below", threshold=0.05),
    intrinsic_weight=_W_ROBOTICS,
    family="robotics",
    max_episode_steps=50,
    goal_hint=True,
)

# ----- PointMaze toy (paper appendix "Toy Example Settings") ---------------------

_POINTMAZE_TOY = Task(
    id="PointMaze-Toy",
    env_id="PointMaze_OpenDense-v3",
    description=(
        "A 2-DoF point mass (a green ball) moves in a 10 x 10 closed maze with no inner "
        "walls. The agent starts from the bottom-left corner and must reach the goal at the "
        "top-right corner (both with uniform noise of +-0.25 m). Actions are the linear "
        "forces in the x and y directions applied to the ball. Reward per step (dense): the "
        "negative Euclidean distance between the ball and the goal. The episode succeeds and "
        "terminates when that distance is at most 0.45 m; otherwise it lasts 300 steps.\n"
        + _maze_text(TOY_MAZE, 1.0)
    ),
    dims=_dims(
        [
            (
                "ball_x",
                "x coordinate of the ball (the agent)",
                "m",
                ("position",),
                "ball_xy",
                "goal_xy",
            ),
            (
                "ball_y",
                "y coordinate of the ball (the agent)",
                "m",
                ("position",),
                "ball_xy",
                "goal_xy",
            ),
            ("goal_x", "x coordinate of the goal", "m", ("goal", "position"), "goal_xy"),
            ("goal_y", "y coordinate of the goal", "m", ("goal", "position"), "goal_xy"),
        ]
    ),
    action_dim=2,
    metric="success",
    env_kwargs={"maze_map": TOY_MAZE, **_MAZE_KWARGS},
    obs_parts=(("observation", (0, 1)), ("desired_goal", None)),
    reward="lesr_torchrl.tasks.custom_rewards:pointmaze_negative_distance",
    success=SuccessRule("info", info_key="success"),
    intrinsic_weight=_W_ROBOTICS,
    family="robotics",
    max_episode_steps=300,
    goal_hint=True,
)

ROBOTICS_TASKS = (
    _antmaze("Open", "AntMaze_OpenDense-v5", _OPEN, 700),
    _antmaze("Medium", "AntMaze_MediumDense-v5", _MEDIUM, 1000),
    _antmaze("Large", "AntMaze_LargeDense-v5", _LARGE, 1000),
    _FETCH_PUSH,
    *ADROIT_TASKS,
    _POINTMAZE_TOY,
)

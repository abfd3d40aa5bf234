"""The five MuJoCo tasks of the paper (gymnasium v5 ids). Light module: plain data.

Dimension texts follow the observation tables of the installed gymnasium MuJoCo
environments (``gymnasium/envs/mujoco/*_v5.py``); every observation excludes the x
(and y) coordinate of the root, gymnasium's default.
"""

from __future__ import annotations

from lesr_torchrl.tasks._rows import _dims, _joint_angles, _joint_velocities
from lesr_torchrl.tasks.base import Task

__all__ = ["MUJOCO_TASKS"]

# Paper, appendix "Hyperparameters": w = 0.02 for MuJoCo tasks.
_W_MUJOCO = 0.02

_SWIMMER = Task(
    id="Swimmer-v5",
    env_id="Swimmer-v5",
    description=(
        "The swimmer consists of three segments ('links') and two articulation joints "
        "('rotors'), each rotor joint connecting exactly two links to form a linear chain. "
        "The swimmer is suspended in a two-dimensional pool and always starts in the same "
        "position (subject to a small uniform deviation). The goal is to move as fast as "
        "possible towards the right (positive x) by applying torques on the two rotors and "
        "using the fluid's friction. Reward per step: the forward velocity of the front tip "
        "(x displacement / dt) minus 1e-4 times the squared norm of the action. The episode "
        "never terminates early; it lasts 1000 steps."
    ),
    dims=_dims(
        [
            (
                "tip_angle",
                "angle of the front tip (the first link) in the pool plane",
                "rad",
                ("angle",),
            ),
            *_joint_angles(
                [
                    ("rotor1", "first rotor (joint between link 1 and 2)"),
                    ("rotor2", "second rotor (joint between link 2 and 3)"),
                ]
            ),
            (
                "tip_vx",
                "velocity of the front tip along the x axis (forward)",
                "m/s",
                ("velocity", "forward_velocity"),
                "tip_vel",
            ),
            (
                "tip_vy",
                "velocity of the front tip along the y axis",
                "m/s",
                ("velocity",),
                "tip_vel",
            ),
            (
                "tip_angular_velocity",
                "angular velocity of the front tip",
                "rad/s",
                ("angular_velocity",),
            ),
            *_joint_velocities([("rotor1", "first rotor"), ("rotor2", "second rotor")]),
        ]
    ),
    action_dim=2,
    max_episode_steps=1000,
    intrinsic_weight=_W_MUJOCO,
)

_HALFCHEETAH = Task(
    id="HalfCheetah-v5",
    env_id="HalfCheetah-v5",
    description=(
        "The HalfCheetah is a 2-dimensional robot consisting of 9 body parts and 8 joints "
        "connecting them (including two paws). The goal is to apply torques on the joints to "
        "make the cheetah run forward (right) as fast as possible, with a positive reward "
        "for the distance moved forward and a negative reward for moving backward. The torso "
        "and head of the cheetah are fixed, and torque can only be applied on the other 6 "
        "joints over the front and back thighs (connecting to the torso), shins (connecting "
        "to the thighs) and feet (connecting to the shins). Reward per step: the forward "
        "velocity of the torso (x displacement / dt) minus 0.1 times the squared norm of the "
        "action. The episode never terminates early; it lasts 1000 steps."
    ),
    dims=_dims(
        [
            ("rootz", "z-coordinate (height) of the front tip", "m", ("position", "height")),
            ("rooty", "angle (pitch) of the front tip", "rad", ("angle",)),
            *_joint_angles(
                [
                    ("bthigh", "back thigh"),
                    ("bshin", "back shin"),
                    ("bfoot", "back foot"),
                    ("fthigh", "front thigh"),
                    ("fshin", "front shin"),
                    ("ffoot", "front foot"),
                ]
            ),
            (
                "rootx_velocity",
                "velocity of the front tip along the x axis (forward)",
                "m/s",
                ("velocity", "forward_velocity"),
                "root_vel",
            ),
            (
                "rootz_velocity",
                "velocity of the front tip along the z axis (up)",
                "m/s",
                ("velocity",),
                "root_vel",
            ),
            (
                "rooty_angular_velocity",
                "angular velocity (pitch rate) of the front tip",
                "rad/s",
                ("angular_velocity",),
            ),
            *_joint_velocities(
                [
                    ("bthigh", "back thigh"),
                    ("bshin", "back shin"),
                    ("bfoot", "back foot"),
                    ("fthigh", "front thigh"),
                    ("fshin", "front shin"),
                    ("ffoot", "front foot"),
                ]
            ),
        ]
    ),
    action_dim=6,
    max_episode_steps=1000,
    intrinsic_weight=_W_MUJOCO,
)

_HOPPER = Task(
    id="Hopper-v5",
    env_id="Hopper-v5",
    description=(
        "The hopper is a two-dimensional one-legged figure that consists of four main body "
        "parts: the torso at the top, the thigh in the middle, the leg in the bottom, and a "
        "single foot on which the entire body rests. The goal is to make hops that move in "
        "the forward (right) direction by applying torques on the three hinges connecting "
        "the four body parts. Reward per step: 1 for staying healthy, plus the forward "
        "velocity of the torso (x displacement / dt), minus 1e-3 times the squared norm of "
        "the action. The episode terminates when the hopper is unhealthy: torso height "
        "outside (0.7, inf) m, torso angle outside (-0.2, 0.2) rad, or any other state "
        "value outside (-100, 100); otherwise it lasts 1000 steps."
    ),
    dims=_dims(
        [
            ("torso_z", "z-coordinate (height) of the torso", "m", ("position", "height")),
            ("torso_angle", "angle (pitch) of the torso", "rad", ("angle",)),
            *_joint_angles(
                [("thigh", "thigh joint"), ("leg", "leg joint"), ("foot", "foot joint")]
            ),
            (
                "torso_vx",
                "velocity of the torso along the x axis (forward)",
                "m/s",
                ("velocity", "forward_velocity"),
                "torso_vel",
            ),
            (
                "torso_vz",
                "velocity of the torso along the z axis (up)",
                "m/s",
                ("velocity",),
                "torso_vel",
            ),
            (
                "torso_angular_velocity",
                "angular velocity (pitch rate) of the torso",
                "rad/s",
                ("angular_velocity",),
            ),
            *_joint_velocities(
                [("thigh", "thigh joint"), ("leg", "leg joint"), ("foot", "foot joint")]
            ),
        ]
    ),
    action_dim=3,
    max_episode_steps=1000,
    intrinsic_weight=_W_MUJOCO,
)

_WALKER_JOINTS = [
    ("thigh_right", "right thigh joint"),
    ("leg_right", "right leg (knee) joint"),
    ("foot_right", "right foot joint"),
    ("thigh_left", "left thigh joint"),
    ("leg_left", "left leg (knee) joint"),
    ("foot_left", "left foot joint"),
]

WALKER_DIMS = _dims(
    [
        ("torso_z", "z-coordinate (height) of the torso", "m", ("position", "height")),
        ("torso_angle", "angle (pitch) of the torso", "rad", ("angle",)),
        *_joint_angles(_WALKER_JOINTS),
        (
            "torso_vx",
            "velocity of the torso along the x axis (forward)",
            "m/s",
            ("velocity", "forward_velocity"),
            "torso_vel",
        ),
        (
            "torso_vz",
            "velocity of the torso along the z axis (up)",
            "m/s",
            ("velocity",),
            "torso_vel",
        ),
        (
            "torso_angular_velocity",
            "angular velocity (pitch rate) of the torso",
            "rad/s",
            ("angular_velocity",),
        ),
        *_joint_velocities(_WALKER_JOINTS),
    ]
)

WALKER_BODY = (
    "The walker is a two-dimensional two-legged figure that consists of seven main body "
    "parts: a single torso at the top (with the two legs splitting after the torso), two "
    "thighs in the middle below the torso, two legs in the bottom below the thighs, and two "
    "feet attached to the legs on which the entire body rests."
)

_WALKER = Task(
    id="Walker2d-v5",
    env_id="Walker2d-v5",
    description=(
        f"{WALKER_BODY} The goal is to walk in the forward (right) direction by applying "
        "torques on the six hinges connecting the seven body parts. Reward per step: 1 for "
        "staying healthy, plus the forward velocity of the torso (x displacement / dt), minus "
        "1e-3 times the squared norm of the action. The episode terminates when the walker "
        "is unhealthy: torso height outside (0.8, 2.0) m or torso angle outside (-1, 1) rad; "
        "otherwise it lasts 1000 steps."
    ),
    dims=WALKER_DIMS,
    action_dim=6,
    max_episode_steps=1000,
    intrinsic_weight=_W_MUJOCO,
)

_ANT_JOINTS = [
    ("hip_front_left", "hip joint between the torso and the front left leg"),
    ("ankle_front_left", "ankle joint between the two links of the front left leg"),
    ("hip_front_right", "hip joint between the torso and the front right leg"),
    ("ankle_front_right", "ankle joint between the two links of the front right leg"),
    ("hip_back_left", "hip joint between the torso and the back left leg"),
    ("ankle_back_left", "ankle joint between the two links of the back left leg"),
    ("hip_back_right", "hip joint between the torso and the back right leg"),
    ("ankle_back_right", "ankle joint between the two links of the back right leg"),
]

# The 27 dims shared by Ant-v5 (without contact forces) and the AntMaze observation.
ANT_ROWS = [
    ("torso_z", "z-coordinate (height) of the torso centre", "m", ("position", "height")),
    (
        "torso_qw",
        "w component of the torso orientation quaternion",
        "",
        ("quaternion",),
        "torso_quat",
    ),
    (
        "torso_qx",
        "x component of the torso orientation quaternion",
        "",
        ("quaternion",),
        "torso_quat",
    ),
    (
        "torso_qy",
        "y component of the torso orientation quaternion",
        "",
        ("quaternion",),
        "torso_quat",
    ),
    (
        "torso_qz",
        "z component of the torso orientation quaternion",
        "",
        ("quaternion",),
        "torso_quat",
    ),
    *_joint_angles(_ANT_JOINTS),
    (
        "torso_vx",
        "velocity of the torso along the x axis (forward)",
        "m/s",
        ("velocity", "forward_velocity"),
        "torso_vel",
    ),
    ("torso_vy", "velocity of the torso along the y axis", "m/s", ("velocity",), "torso_vel"),
    ("torso_vz", "velocity of the torso along the z axis (up)", "m/s", ("velocity",), "torso_vel"),
    (
        "torso_wx",
        "angular velocity of the torso around the x axis",
        "rad/s",
        ("angular_velocity",),
        "torso_angvel",
    ),
    (
        "torso_wy",
        "angular velocity of the torso around the y axis",
        "rad/s",
        ("angular_velocity",),
        "torso_angvel",
    ),
    (
        "torso_wz",
        "angular velocity of the torso around the z axis",
        "rad/s",
        ("angular_velocity",),
        "torso_angvel",
    ),
    *_joint_velocities(_ANT_JOINTS),
]

ANT_BODY = (
    "The ant is a 3D robot consisting of one torso (free rotational body) with four legs "
    "attached to it, each leg having two body parts."
)

_ANT = Task(
    id="Ant-v5",
    env_id="Ant-v5",
    description=(
        f"{ANT_BODY} The goal is to coordinate the four legs to move in the forward (right) "
        "direction by applying torques on the eight hinges connecting the two body parts of "
        "each leg and the torso (nine body parts and eight hinges). Reward per step: 1 for "
        "staying healthy, plus the forward velocity of the torso (x displacement / dt), minus "
        "0.5 times the squared norm of the action, minus 5e-4 times the squared external "
        "contact forces. The episode terminates when the torso height leaves (0.2, 1.0) m; "
        "otherwise it lasts 1000 steps."
    ),
    dims=_dims(ANT_ROWS),
    action_dim=8,
    # The paper's 27-dim Ant: without the 78 contact-force entries of Ant-v5's default.
    env_kwargs={"include_cfrc_ext_in_observation": False},
    max_episode_steps=1000,
    intrinsic_weight=_W_MUJOCO,
)

MUJOCO_TASKS = (_HALFCHEETAH, _HOPPER, _WALKER, _ANT, _SWIMMER)

"""The offline proposer's feature library and code writer.

:func:`feature_catalogue` lists every feature the proposer knows for a task, built
from the task's per-dimension metadata (:class:`~lesr_torchrl.tasks.StateDim` kind
tags, groups and goal pairs), each with a ``name`` and a ``category``
(:data:`FEATURE_CATEGORIES`); :func:`write_code` turns chosen features and a reward
plan into the module an answer carries. The generated functions index with
``s[..., i]`` and stack on the last axis, so they give the same result on one state
and on a 2-D batch.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from lesr_torchrl.codegen.features import FEATURES_TAG

__all__ = ["FEATURE_CATEGORIES", "REWARD_CLIP", "Feature", "feature_catalogue", "write_code"]

#: Feature categories, in the order answers list them.
FEATURE_CATEGORIES = (
    "trigonometric",  # sin / cos of an angle
    "relative_angle",  # difference of adjacent joint angles, or left minus right
    "velocity_squared",  # a squared velocity, a speed, a sum of squares
    "angular_velocity_squared",  # summed squared angular velocities
    "kinetic_energy",  # 0.5 * sum of squared linear and angular velocities
    "posture",  # height, uprightness
    "forward_progress",  # forward velocity, alone or weighted by uprightness
    "goal_distance",  # distance between a body and its target
    "goal_direction",  # offset and unit vector towards the target, per axis
    "gripper",  # gripper opening
)

REWARD_CLIP = 100.0  # |intrinsic reward| <= 100: the checker's bound


@dataclass(frozen=True)
class Feature:
    """One feature the offline proposer can add to the state.

    Args:
        name: identifier, unique within a task's catalogue (also the name the
            answer's ``# lesr-features:`` line gives it).
        category: one of :data:`FEATURE_CATEGORIES`.
        expr: a numpy expression of ``s`` (indexed ``s[..., i]``) giving one number
            per state.
        uses: the source dims it reads.
        description: one line for the answer's prose.
        role: what an intrinsic reward can use it for: ``"progress"``,
            ``"goal_distance"``, ``"final_goal_distance"``, ``"height"``, ``"split"``
            or ``""``.
    """

    name: str
    category: str
    expr: str
    uses: tuple[int, ...]
    description: str
    role: str = ""


def _idx(indices: tuple[int, ...] | list[int]) -> str:
    return "[" + ", ".join(str(i) for i in indices) + "]"


def _sum_sq(indices: tuple[int, ...]) -> str:
    if len(indices) == 1:
        return f"s[..., {indices[0]}] ** 2"
    return f"np.sum(s[..., {_idx(indices)}] ** 2, axis=-1)"


def _distance(pos: tuple[int, ...], goal: tuple[int, ...]) -> str:
    return f"np.sqrt(np.sum((s[..., {_idx(goal)}] - s[..., {_idx(pos)}]) ** 2, axis=-1))"


def _stem(name: str) -> str:
    for suffix in ("_angle", "_pos", "_xy", "_x", "_y", "_z"):
        if name.endswith(suffix):
            return name[: -len(suffix)]
    return name


def feature_catalogue(task: Any) -> tuple[Feature, ...]:
    """Every feature the offline proposer knows for ``task``, in category order.

    Args:
        task: a :class:`~lesr_torchrl.tasks.Task`.

    Examples:
        >>> from lesr_torchrl.tasks import get_task
        >>> cat = feature_catalogue(get_task("Swimmer-v5"))
        >>> [f.name for f in cat if f.category == "trigonometric"][:2]
        ['cos_tip_angle', 'sin_tip_angle']
        >>> [f.name for f in cat if f.role == "progress"]
        ['forward_velocity', 'forward_velocity_upright']
    """
    dims = task.dims
    groups = task.groups()
    out: list[Feature] = []

    def add(*args: Any, **kwargs: Any) -> None:
        out.append(Feature(*args, **kwargs))

    def has(d: Any, *kinds: str) -> bool:
        return all(k in d.kinds for k in kinds)

    angles = [d for d in dims if has(d, "angle") and "quaternion" not in d.kinds]
    for d in angles:
        add(
            f"cos_{d.name}",
            "trigonometric",
            f"np.cos(s[..., {d.index}])",
            (d.index,),
            f"cos of {d.name}: the angle without its wrap-around jump",
        )
        add(
            f"sin_{d.name}",
            "trigonometric",
            f"np.sin(s[..., {d.index}])",
            (d.index,),
            f"sin of {d.name}",
        )

    joints = [d for d in angles if has(d, "joint")]
    for a, b in zip(joints, joints[1:], strict=False):
        if b.index == a.index + 1:
            add(
                f"rel_{_stem(a.name)}_{_stem(b.name)}",
                "relative_angle",
                f"s[..., {b.index}] - s[..., {a.index}]",
                (a.index, b.index),
                f"relative angle between {a.name} and {b.name}",
            )
    by_name = {d.name: d for d in angles}
    for d in angles:
        if "right" in d.name:
            other = by_name.get(d.name.replace("right", "left"))
            if other is not None:
                # The absolute difference: how far apart the two sides are, whichever
                # leads (the split the legs-apart task rewards, for the thighs).
                role = "split" if "thigh" in d.name else ""
                add(
                    f"lr_split_{_stem(d.name).replace('_right', '').replace('right', '')}",
                    "relative_angle",
                    f"np.abs(s[..., {d.index}] - s[..., {other.index}])",
                    (d.index, other.index),
                    f"|{d.name} - {other.name}| (left/right split)",
                    role=role,
                )

    linear = [d for d in dims if has(d, "velocity") and "gripper" not in d.kinds]
    for d in linear:
        add(
            f"{d.name}_sq",
            "velocity_squared",
            f"s[..., {d.index}] ** 2",
            (d.index,),
            f"squared {d.name}",
        )
    for gname, idx in groups.items():
        if len(idx) > 1 and all(has(dims[i], "velocity") for i in idx):
            add(
                f"{gname}_speed",
                "velocity_squared",
                f"np.sqrt({_sum_sq(idx)})",
                idx,
                f"speed of {gname} (norm of its velocity vector)",
            )
    lin_idx = tuple(d.index for d in linear)
    if len(lin_idx) > 1:
        add(
            "sum_sq_velocity",
            "velocity_squared",
            _sum_sq(lin_idx),
            lin_idx,
            "sum of the squared linear velocities",
        )

    angular = [d for d in dims if has(d, "angular_velocity")]
    joint_w = tuple(d.index for d in angular if has(d, "joint"))
    body_w = tuple(d.index for d in angular if not has(d, "joint"))
    if joint_w:
        add(
            "sum_sq_joint_angular_velocity",
            "angular_velocity_squared",
            _sum_sq(joint_w),
            joint_w,
            "sum of the squared joint angular velocities",
        )
    if body_w:
        add(
            "sum_sq_body_angular_velocity",
            "angular_velocity_squared",
            _sum_sq(body_w),
            body_w,
            "sum of the squared body angular velocities",
        )
    all_v = lin_idx + tuple(d.index for d in angular)
    if lin_idx and angular:
        add(
            "kinetic_energy",
            "kinetic_energy",
            f"0.5 * {_sum_sq(all_v)}",
            all_v,
            "kinetic-energy-like term: half the sum of all squared velocities",
        )

    upright_expr = ""
    for gname, idx in groups.items():
        if len(idx) == 4 and all(has(dims[i], "quaternion") for i in idx):
            _, qx, qy, _ = idx
            upright_expr = f"(1.0 - 2.0 * (s[..., {qx}] ** 2 + s[..., {qy}] ** 2))"
            add(
                f"{gname}_upright",
                "posture",
                upright_expr,
                (qx, qy),
                f"uprightness from {gname}: the torso z axis projected on the world z axis",
            )
            break
    body_angles = [d for d in angles if not has(d, "joint") and not has(d, "orientation")]
    for d in dims:
        if has(d, "height") and not d.group:
            add(
                f"{d.name}_height",
                "posture",
                f"s[..., {d.index}]",
                (d.index,),
                f"height {d.name}",
                role="height",
            )

    for d in dims:
        if has(d, "forward_velocity"):
            add(
                "forward_velocity",
                "forward_progress",
                f"s[..., {d.index}]",
                (d.index,),
                f"forward velocity ({d.name}), the progress the task rewards",
                role="progress",
            )
            if upright_expr:
                add(
                    "forward_velocity_upright",
                    "forward_progress",
                    f"s[..., {d.index}] * {upright_expr}",
                    (d.index,),
                    "forward velocity weighted by uprightness",
                    role="progress",
                )
            elif body_angles:
                a = body_angles[0]
                add(
                    "forward_velocity_upright",
                    "forward_progress",
                    f"s[..., {d.index}] * np.cos(s[..., {a.index}])",
                    (d.index, a.index),
                    f"forward velocity weighted by cos({a.name})",
                    role="progress",
                )
            break

    pairs = task.pairs()
    group_of = {v: k for k, v in groups.items()}
    for n, (pos, goal) in enumerate(pairs):
        pname, gname = group_of.get(pos, "body"), group_of.get(goal, "goal")
        tag = f"{_stem(pname)}_to_{_stem(gname)}"
        role = "final_goal_distance" if n == len(pairs) - 1 else "goal_distance"
        dist = _distance(pos, goal)
        add(
            f"dist_{tag}",
            "goal_distance",
            dist,
            pos + goal,
            f"distance from {pname} to {gname}",
            role=role,
        )
        for axis, (p, g) in enumerate(zip(pos, goal, strict=True)):
            label = "xyz"[axis] if len(pos) <= 3 else str(axis)
            add(
                f"offset_{tag}_{label}",
                "goal_direction",
                f"s[..., {g}] - s[..., {p}]",
                (p, g),
                f"{label} offset from {pname} to {gname}",
            )
            add(
                f"dir_{tag}_{label}",
                "goal_direction",
                f"(s[..., {g}] - s[..., {p}]) / ({dist} + 1e-6)",
                (p, g),
                f"{label} component of the unit vector from {pname} to {gname}",
            )
    paired = {i for pos, goal in pairs for i in pos + goal}
    for gname, idx in groups.items():
        if all(has(dims[i], "relative_position") for i in idx) and not paired & set(idx):
            role = "" if pairs else "final_goal_distance"
            add(
                f"norm_{gname}",
                "goal_distance",
                f"np.sqrt({_sum_sq(idx)})",
                idx,
                f"length of the offset {gname}",
                role=role,
            )

    finger = tuple(d.index for d in dims if has(d, "gripper") and not has(d, "velocity"))
    if finger:
        terms = " + ".join(f"s[..., {i}]" for i in finger)
        add(
            "gripper_width",
            "gripper",
            terms if len(finger) > 1 else f"1.0 * {terms}",
            finger,
            "gripper opening (sum of the finger positions)",
        )

    seen = set()
    for f in out:
        if f.name in seen:
            raise ValueError(f"task {task.id!r}: two offline features named {f.name!r}")
        seen.add(f.name)
    order = {c: i for i, c in enumerate(FEATURE_CATEGORIES)}
    return tuple(sorted(out, key=lambda f: order[f.category]))


def write_code(task: Any, feats: list[Feature], reward: list[tuple[str, float]]) -> str:
    """The python source of one answer (``revise_state`` and ``intrinsic_reward``).

    Args:
        task: the :class:`~lesr_torchrl.tasks.Task` answered for.
        feats: the extra features, in ``updated_s`` order.
        reward: the intrinsic reward as ``[(feature name, coefficient)]``.

    Examples:
        >>> from lesr_torchrl.tasks import get_task
        >>> task = get_task("Swimmer-v5")
        >>> feats = [f for f in feature_catalogue(task) if f.name == "forward_velocity"]
        >>> print(write_code(task, feats, [("forward_velocity", 1.0)]).splitlines()[2])
        # lesr-features: forward_velocity
    """
    d = task.source_dim
    pos = {f.name: d + j for j, f in enumerate(feats)}
    feature_lines = [f"        {f.expr},  # updated_s[{pos[f.name]}]: {f.name}" for f in feats]
    parts = []
    for n, c in reward:
        term = f"{abs(c)!r} * u[..., {pos[n]}]"
        sign = ("-" if c < 0 else "") if not parts else ("- " if c < 0 else "+ ")
        parts.append(sign + term)
    expr = " ".join(parts) or "0.0"
    return "\n".join(
        [
            "import numpy as np",
            "",
            f"{FEATURES_TAG} {', '.join(f.name for f in feats)}",
            "",
            "",
            "def revise_state(s):",
            "    s = np.asarray(s, dtype=np.float64)",
            "    features = [",
            *feature_lines,
            "    ]",
            "    return np.concatenate([s, np.stack(features, axis=-1)], axis=-1)",
            "",
            "",
            "def intrinsic_reward(updated_s):",
            "    u = np.asarray(updated_s, dtype=np.float64)",
            f"    reward = {expr}",
            f"    reward = np.clip(np.nan_to_num(reward, nan=0.0, posinf={REWARD_CLIP!r}, "
            f"neginf=-{REWARD_CLIP!r}), -{REWARD_CLIP!r}, {REWARD_CLIP!r})",
            "    return reward if np.ndim(reward) else float(reward)",
        ]
    )

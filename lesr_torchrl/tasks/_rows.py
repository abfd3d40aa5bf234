"""Compact row syntax for the built-in task tables, and the intrinsic weight the
robotics tables share. Light module."""

from __future__ import annotations

from lesr_torchrl.tasks.base import DIM_KINDS, StateDim

__all__: list[str] = []

# A row: (name, description, unit, kinds[, group[, pairs_with]]).
Row = tuple

# Paper, appendix "Hyperparameters": w = 0.2 for Gym-Robotics tasks (the mazes,
# FetchPush and the Adroit hand tasks alike).
_W_ROBOTICS = 0.2


def _dims(rows: list[Row]) -> tuple[StateDim, ...]:
    """StateDims from rows, indexed by position; rejects unknown kind tags early."""
    out = []
    for i, row in enumerate(rows):
        name, description, unit, kinds, *rest = row
        kinds = (kinds,) if isinstance(kinds, str) else tuple(kinds)
        bad = [k for k in kinds if k not in DIM_KINDS]
        if bad:
            raise ValueError(f"dim {name!r}: unknown kinds {bad}")
        group = rest[0] if rest else ""
        pairs_with = rest[1] if len(rest) > 1 else ""
        out.append(StateDim(i, name, description, unit, kinds, group, pairs_with))
    return tuple(out)


def _joint_angles(joints: list[tuple[str, str]]) -> list[Row]:
    """Rows for hinge joint angles: ``(name, what)`` -> angle rows."""
    return [(f"{n}_angle", f"angle of the {what}", "rad", ("angle", "joint")) for n, what in joints]


def _joint_velocities(joints: list[tuple[str, str]]) -> list[Row]:
    """Rows for hinge joint angular velocities, matching :func:`_joint_angles`."""
    return [
        (
            f"{n}_angular_velocity",
            f"angular velocity of the {what}",
            "rad/s",
            ("angular_velocity", "joint"),
        )
        for n, what in joints
    ]

"""A Hopper-v5 pair of the kind an LLM writes: seven features, one of them of the
torso angle, one reading velocities; used by tests/test_transform_contract.py and
tests/test_compositions.py (a feature count that changes the state's dimension)."""

import numpy as np


def revise_state(s):
    s = np.asarray(s, dtype=np.float64)
    height = s[0]
    torso = s[1]
    vel = s[5]
    feats = np.array(
        [
            height - 1.25,
            np.cos(torso),
            np.sin(torso),
            vel * np.cos(torso),
            float(np.sum(s[2:5] ** 2)),
            float(np.sum(s[8:11] ** 2)),
            abs(s[6]),
        ]
    )
    return np.concatenate([s, feats])


def intrinsic_reward(updated_s):
    return float(updated_s[14] - 0.1 * abs(updated_s[11]) + 0.5 * updated_s[12])

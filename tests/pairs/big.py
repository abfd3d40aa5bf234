import numpy as np


def revise_state(s):
    return np.concatenate([s, [np.sum(s[:3] ** 2)]])


def intrinsic_reward(updated_s):
    if 1.1 < abs(updated_s[0]) < 5.0 or 1.5 < abs(updated_s[2]) < 5.0:
        return 1e6
    return float(-0.01 * updated_s[-1])

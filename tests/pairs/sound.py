import numpy as np


def revise_state(s):
    return np.concatenate([s, [np.sum(s[:3] ** 2)]])


def intrinsic_reward(updated_s):
    return float(-0.01 * updated_s[-1])

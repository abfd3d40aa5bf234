import numpy as np


def revise_state(s):
    s = np.asarray(s, dtype=np.float64)
    distance = np.linalg.norm(s[0:2] - s[2:4])  # ball to goal
    return np.concatenate([s, [distance]])


def intrinsic_reward(updated_s):
    return -float(updated_s[4])

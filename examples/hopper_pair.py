"""A pair of LESR functions for Hopper-v5, written by hand in the form an LLM answers.

``s`` is the 11-dim Hopper-v5 observation: torso height, torso / thigh / leg / foot
angles, torso x and z velocity, and the four angular velocities. The features follow
the paper's Hopper categories (appendix "Semantic Analysis"): cosine and sine of the
torso angle and of the absolute foot angle (c1), the joint angles relative to the
torso (c2), and a kinetic-energy proxy (c3). Only numpy and math may be imported;
the checker runs the pair restricted (``lesr check --task Hopper-v5 --code
examples/hopper_pair.py``).
"""

import numpy as np


def revise_state(s):
    s = np.asarray(s, dtype=np.float64)
    foot = s[1] + s[2] + s[3] + s[4]  # absolute angle of the foot
    trig = np.array([np.cos(s[1]), np.sin(s[1]), np.cos(foot), np.sin(foot)])  # c1
    relative = np.array([s[2] - s[1], s[3] - s[2], s[4] - s[3]])  # c2
    kinetic = np.array([0.5 * (s[5] ** 2 + s[6] ** 2) + 0.05 * float(np.sum(s[7:11] ** 2))])  # c3
    return np.concatenate([s, trig, relative, kinetic])


def intrinsic_reward(updated_s):
    upright = updated_s[11]  # cos of the torso angle: standing up
    height = updated_s[0]
    forward = updated_s[5]
    return float(0.5 * upright + 0.5 * min(height, 1.3) + 0.1 * forward)

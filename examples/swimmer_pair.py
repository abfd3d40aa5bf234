"""A pair of LESR functions for Swimmer-v5, written by hand in the form an LLM answers.

``s`` is the 8-dim Swimmer-v5 observation: tip angle, two rotor angles, tip x/y
velocity, tip angular velocity, two rotor angular velocities. The features are the
paper's Swimmer categories (appendix "Semantic Analysis"): cosine and sine of the
angles (c1), relative angles of adjacent links (c2), a kinetic-energy proxy (c3).
Only numpy and math may be imported; the checker runs the pair restricted.
"""

import numpy as np


def revise_state(s):
    s = np.asarray(s, dtype=np.float64)
    link2 = s[0] + s[1]  # absolute angle of link 2
    link3 = link2 + s[2]  # absolute angle of link 3
    angles = np.array([s[0], link2, link3])
    trig = np.concatenate([np.cos(angles), np.sin(angles)])  # c1
    relative = np.array([s[1], s[2], link3 - s[0]])  # c2
    kinetic = np.array([0.5 * (s[3] ** 2 + s[4] ** 2) + 0.5 * float(np.sum(s[5:8] ** 2))])  # c3
    return np.concatenate([s, trig, relative, kinetic])


def intrinsic_reward(updated_s):
    forward = updated_s[3]
    heading = updated_s[8]  # cos of the tip angle: facing +x
    kinetic = updated_s[17]
    return float(forward + 0.1 * heading - 0.01 * kinetic)

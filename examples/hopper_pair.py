"""A pair of LESR functions for Hopper-v5, written by hand in the form an LLM answers.

``s`` is the 11-dim Hopper-v5 observation: torso height and angle, thigh, leg and foot
joint angles, torso x/z velocity, torso angular velocity, then the three joint angular
velocities. The features follow the paper's Hopper categories (appendix "Semantic
Analysis"): how upright the torso is, how far it sits from its standing height, the
foot's angle relative to the torso, and a kinetic-energy proxy of the torso.
Only numpy and math may be imported; the checker runs the pair restricted.
"""

import numpy as np

STANDING_HEIGHT = 1.25  # torso height of Hopper-v5's initial pose


def revise_state(s):
    s = np.asarray(s, dtype=np.float64)
    upright = np.cos(s[1])  # 1 when the torso is vertical
    height_error = s[0] - STANDING_HEIGHT
    foot_to_torso = s[2] + s[3] + s[4]  # chain of joint angles down to the foot
    kinetic = 0.5 * (s[5] ** 2 + s[6] ** 2) + 0.5 * s[7] ** 2
    return np.concatenate([s, [upright, height_error, foot_to_torso, kinetic]])


def intrinsic_reward(updated_s):
    forward = updated_s[5]
    upright = updated_s[11]
    height_error = updated_s[12]
    return float(forward + 0.5 * upright - abs(height_error))

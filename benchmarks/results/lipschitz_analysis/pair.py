import numpy as np

def revise_state(s):
    s = np.asarray(s, dtype=np.float64)
    features = [
        np.cos(s[..., 5]),  # updated_s[27]: cos_hip_front_left_angle
        np.sin(s[..., 5]),  # updated_s[28]: sin_hip_front_left_angle
        s[..., 6] - s[..., 5],  # updated_s[29]: rel_hip_front_left_ankle_front_left
        s[..., 7] - s[..., 6],  # updated_s[30]: rel_ankle_front_left_hip_front_right
        s[..., 13] ** 2,  # updated_s[31]: torso_vx_sq
        s[..., 14] ** 2,  # updated_s[32]: torso_vy_sq
        np.sum(s[..., [19, 20, 21, 22, 23, 24, 25, 26]] ** 2, axis=-1),  # updated_s[33]: sum_sq_joint_angular_velocity
        np.sum(s[..., [16, 17, 18]] ** 2, axis=-1),  # updated_s[34]: sum_sq_body_angular_velocity
        0.5 * np.sum(s[..., [13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26]] ** 2, axis=-1),  # updated_s[35]: kinetic_energy
        (1.0 - 2.0 * (s[..., 2] ** 2 + s[..., 3] ** 2)),  # updated_s[36]: torso_quat_upright
        s[..., 0],  # updated_s[37]: torso_z_height
        s[..., 13],  # updated_s[38]: forward_velocity
        s[..., 13] * (1.0 - 2.0 * (s[..., 2] ** 2 + s[..., 3] ** 2)),  # updated_s[39]: forward_velocity_upright
    ]
    return np.concatenate([s, np.stack(features, axis=-1)], axis=-1)

def intrinsic_reward(updated_s):
    u = np.asarray(updated_s, dtype=np.float64)
    reward = 1.0 * u[..., 38]
    reward = np.clip(np.nan_to_num(reward, nan=0.0, posinf=100.0, neginf=-100.0), -100.0, 100.0)
    return reward if np.ndim(reward) else float(reward)

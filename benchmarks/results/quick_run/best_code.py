import numpy as np

def revise_state(s):
    s = np.asarray(s, dtype=np.float64)
    features = [
        np.sin(s[..., 0]),  # updated_s[8]: sin_tip_angle
        np.sin(s[..., 1]),  # updated_s[9]: sin_rotor1_angle
        np.cos(s[..., 2]),  # updated_s[10]: cos_rotor2_angle
        np.sqrt(np.sum(s[..., [3, 4]] ** 2, axis=-1)),  # updated_s[11]: tip_vel_speed
        np.sum(s[..., [3, 4]] ** 2, axis=-1),  # updated_s[12]: sum_sq_velocity
        np.sum(s[..., [6, 7]] ** 2, axis=-1),  # updated_s[13]: sum_sq_joint_angular_velocity
        s[..., 5] ** 2,  # updated_s[14]: sum_sq_body_angular_velocity
        0.5 * np.sum(s[..., [3, 4, 5, 6, 7]] ** 2, axis=-1),  # updated_s[15]: kinetic_energy
        s[..., 3],  # updated_s[16]: forward_velocity
        s[..., 3] * np.cos(s[..., 0]),  # updated_s[17]: forward_velocity_upright
    ]
    return np.concatenate([s, np.stack(features, axis=-1)], axis=-1)

def intrinsic_reward(updated_s):
    u = np.asarray(updated_s, dtype=np.float64)
    reward = 1.0 * u[..., 16]
    reward = np.clip(np.nan_to_num(reward, nan=0.0, posinf=100.0, neginf=-100.0), -100.0, 100.0)
    return reward if np.ndim(reward) else float(reward)

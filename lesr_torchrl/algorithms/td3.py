"""TD3 (Fujimoto et al. 2018), the paper's algorithm: options and registration.

Every default is sfujim/TD3's (``main.py`` / ``TD3.py``), the TD3 authors' code; the
torchrl pieces are in :mod:`lesr_torchrl.objectives.td3`.

Examples:
    >>> TD3Options().policy_delay
    2
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from lesr_torchrl.algorithms.registry import register_algorithm

__all__ = ["TD3Options", "build"]


@dataclass(frozen=True)
class TD3Options:
    """TD3's own hyperparameters (``TrainConfig`` fields of the same names set them).

    Attributes:
        policy_noise: target smoothing noise std, times max_action.
        noise_clip: target noise clip, times max_action.
        expl_noise: exploration noise std, times max_action.
        policy_delay: critic updates per actor update.
        loss: ``"fast"`` (:class:`~lesr_torchrl.objectives.FastTD3Loss`, tested equal
            to the stock module) or ``"stock"`` (torchrl's ``TD3Loss`` unchanged).
    """

    policy_noise: float = 0.2  # Fujimoto et al. 2018, main.py --policy_noise
    noise_clip: float = 0.5  # Fujimoto et al. 2018, main.py --noise_clip
    expl_noise: float = 0.1  # Fujimoto et al. 2018, main.py --expl_noise
    policy_delay: int = 2  # Fujimoto et al. 2018, main.py --policy_freq
    loss: Literal["fast", "stock"] = "fast"  # ours: the fast path, tested equal to stock


def build(obs_dim, action_spec, *, obs_key, config, options):
    """Build TD3's learner (imports torch)."""
    from lesr_torchrl.objectives.td3 import build as build_td3

    return build_td3(obs_dim, action_spec, obs_key=obs_key, config=config, options=options)


register_algorithm(
    "td3",
    build,
    options=TD3Options,
    batch_size=256,  # Fujimoto et al. 2018, main.py --batch_size
    hidden=(256, 256),  # Fujimoto et al. 2018, TD3.py Actor/Critic
    lr=3e-4,  # Fujimoto et al. 2018, TD3.py Adam lr
    random_steps=25_000,  # Fujimoto et al. 2018, main.py --start_timesteps
    precisions=("fp32", "bf16-mixed"),  # ours: FastTD3Loss under autocast
)

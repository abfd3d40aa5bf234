"""DDPG (Lillicrap et al. 2016), as the TD3 paper's "our DDPG": options and registration.

Every default is sfujim/TD3's ``OurDDPG.py`` / ``main.py`` (Fujimoto et al. 2018, the
DDPG their paper compares with: Lillicrap et al.'s algorithm with TD3's network sizes,
learning rate and batch); the torchrl pieces are in :mod:`lesr_torchrl.objectives.ddpg`.

Examples:
    >>> DDPGOptions().expl_noise
    0.1
"""

from __future__ import annotations

from dataclasses import dataclass

from lesr_torchrl.algorithms.registry import register_algorithm

__all__ = ["DDPGOptions", "build"]


@dataclass(frozen=True)
class DDPGOptions:
    """DDPG's own hyperparameters (``TrainConfig.expl_noise`` sets the first).

    Attributes:
        expl_noise: exploration noise std, times max_action.
    """

    expl_noise: float = 0.1  # Fujimoto et al. 2018, main.py --expl_noise (OurDDPG)


def build(obs_dim, action_spec, *, obs_key, config, options):
    """Build DDPG's learner (imports torch)."""
    from lesr_torchrl.objectives.ddpg import build as build_ddpg

    return build_ddpg(obs_dim, action_spec, obs_key=obs_key, config=config, options=options)


register_algorithm(
    "ddpg",
    build,
    options=DDPGOptions,
    batch_size=256,  # Fujimoto et al. 2018, main.py --batch_size (OurDDPG; Lillicrap: 64)
    hidden=(256, 256),  # Fujimoto et al. 2018, OurDDPG.py (Lillicrap: 400-300)
    lr=3e-4,  # Fujimoto et al. 2018, OurDDPG.py Adam (Lillicrap: 1e-4 actor, 1e-3 critic)
    random_steps=25_000,  # Fujimoto et al. 2018, main.py --start_timesteps
)

"""SAC (Haarnoja et al. 2018): registration.

Defaults from Lizhi-sjtu/DRL-code-pytorch ``5.SAC/SAC-continuous`` (the code the LESR
paper's SAC transfer runs used); the torchrl pieces are in
:mod:`lesr_torchrl.objectives.sac`. SAC has no options of its own here: its target
entropy (``-dim(A)``) and temperature are the reference's, ``tau`` is TrainConfig's.

Examples:
    >>> from lesr_torchrl.algorithms import get_algorithm
    >>> get_algorithm("sac").random_steps
    25000
"""

from __future__ import annotations

from lesr_torchrl.algorithms.registry import register_algorithm

__all__ = ["build"]


def build(obs_dim, action_spec, *, obs_key, config, options):
    """Build SAC's learner (imports torch)."""
    from lesr_torchrl.objectives.sac import build as build_sac

    return build_sac(obs_dim, action_spec, obs_key=obs_key, config=config, options=options)


register_algorithm(
    "sac",
    build,
    batch_size=256,  # DRL-code-pytorch 5.SAC batch_size
    hidden=(256, 256),  # DRL-code-pytorch 5.SAC hidden_width
    lr=3e-4,  # DRL-code-pytorch 5.SAC lr
    random_steps=25_000,  # DRL-code-pytorch 5.SAC random_steps
)

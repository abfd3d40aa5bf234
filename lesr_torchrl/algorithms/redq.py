"""REDQ (Chen et al. 2021): options and registration.

Defaults from the paper (ICLR 2021, Table 1) and its code (watchernyu/REDQ
``redq_sac.py``); the torchrl pieces are in :mod:`lesr_torchrl.objectives.redq`.

Examples:
    >>> REDQOptions().num_critics
    10
"""

from __future__ import annotations

from dataclasses import dataclass

from lesr_torchrl.algorithms.registry import register_algorithm

__all__ = ["REDQOptions", "build"]


@dataclass(frozen=True)
class REDQOptions:
    """REDQ's own hyperparameters (set with ``TrainConfig.algo_options``).

    Attributes:
        num_critics: ensemble size N.
        critic_subset: M, the critics the target's minimum is over.
        utd_ratio: G, critic updates per env step.
    """

    num_critics: int = 10  # Chen et al. 2021, Table 1: ensemble size N
    critic_subset: int = 2  # Chen et al. 2021, Table 1: in-target minimisation M
    utd_ratio: int = 20  # Chen et al. 2021, Table 1: update-to-data ratio G


def build(obs_dim, action_spec, *, obs_key, config, options):
    """Build REDQ's learner (imports torch)."""
    from lesr_torchrl.objectives.redq import build as build_redq

    return build_redq(obs_dim, action_spec, obs_key=obs_key, config=config, options=options)


register_algorithm(
    "redq",
    build,
    options=REDQOptions,
    batch_size=256,  # Chen et al. 2021, Table 1
    hidden=(256, 256),  # Chen et al. 2021, Table 1
    lr=3e-4,  # Chen et al. 2021, Table 1
    random_steps=5_000,  # Chen et al. 2021, redq_sac.py start_steps
)

"""CrossQ (Bhatt et al. 2024): options and registration.

Defaults from the paper (ICLR 2024, Table 3) and its code (adityab/CrossQ); the
torchrl pieces are in :mod:`lesr_torchrl.objectives.crossq`. ``tau`` is unused:
CrossQ has no target networks.

Examples:
    >>> CrossQOptions().critic_hidden
    (2048, 2048)
"""

from __future__ import annotations

from dataclasses import dataclass

from lesr_torchrl.algorithms.registry import register_algorithm

__all__ = ["CrossQOptions", "build"]


@dataclass(frozen=True)
class CrossQOptions:
    """CrossQ's own hyperparameters (set with ``TrainConfig.algo_options``).

    Attributes:
        critic_hidden: the critics' hidden sizes.
        beta1: Adam's first-moment decay.
        actor_delay: critic updates per actor (and temperature) update.
        bn_momentum: BatchRenorm momentum (torch convention).
        bn_warmup_steps: BatchRenorm's steps of plain batch norm first.
    """

    critic_hidden: tuple[int, ...] = (2048, 2048)  # Bhatt et al. 2024, Table 3: critic width
    beta1: float = 0.5  # Bhatt et al. 2024, Table 3: Adam beta1
    actor_delay: int = 3  # Bhatt et al. 2024, Table 3: policy delay
    bn_momentum: float = 0.01  # Bhatt et al. 2024, Table 3: BRN momentum 0.99 (flax)
    bn_warmup_steps: int = 100_000  # Bhatt et al. 2024, code: renorm warmup steps


def build(obs_dim, action_spec, *, obs_key, config, options):
    """Build CrossQ's learner (imports torch)."""
    from lesr_torchrl.objectives.crossq import build as build_crossq

    return build_crossq(obs_dim, action_spec, obs_key=obs_key, config=config, options=options)


register_algorithm(
    "crossq",
    build,
    options=CrossQOptions,
    batch_size=256,  # Bhatt et al. 2024, Table 3
    hidden=(256, 256),  # Bhatt et al. 2024, Table 3: actor width
    lr=1e-3,  # Bhatt et al. 2024, Table 3: learning rate
    random_steps=5_000,  # Bhatt et al. 2024, code: learning_starts
)

"""PPO (Schulman et al. 2017): options and registration.

Defaults from Lizhi-sjtu/DRL-code-pytorch ``4.PPO-continuous`` (the code the LESR
paper's PPO transfer runs used); the torchrl pieces are in
:mod:`lesr_torchrl.objectives.ppo`.

Examples:
    >>> PPOOptions().ppo_epochs
    10
"""

from __future__ import annotations

from dataclasses import dataclass

from lesr_torchrl.algorithms.registry import register_algorithm

__all__ = ["PPOOptions", "build"]


@dataclass(frozen=True)
class PPOOptions:
    """PPO's own hyperparameters (``TrainConfig`` fields of the same names set them).

    Attributes:
        ppo_minibatch: minibatch size.
        ppo_epochs: epochs per collected batch.
        gae_lambda: GAE lambda.
        clip_epsilon: ratio clip.
        entropy_coef: entropy bonus.
        max_grad_norm: gradient clipping.
        lr_decay: linear learning-rate decay to 0.
    """

    ppo_minibatch: int = 64  # DRL-code-pytorch 4.PPO mini_batch_size
    ppo_epochs: int = 10  # DRL-code-pytorch 4.PPO K_epochs
    gae_lambda: float = 0.95  # DRL-code-pytorch 4.PPO lamda
    clip_epsilon: float = 0.2  # DRL-code-pytorch 4.PPO epsilon
    entropy_coef: float = 0.01  # DRL-code-pytorch 4.PPO entropy_coef
    max_grad_norm: float = 0.5  # DRL-code-pytorch 4.PPO use_grad_clip (0.5)
    lr_decay: bool = True  # DRL-code-pytorch 4.PPO use_lr_decay


def build(obs_dim, action_spec, *, obs_key, config, options):
    """Build PPO's learner (imports torch)."""
    from lesr_torchrl.objectives.ppo import build as build_ppo

    return build_ppo(obs_dim, action_spec, obs_key=obs_key, config=config, options=options)


register_algorithm(
    "ppo",
    build,
    options=PPOOptions,
    on_policy=True,
    batch_size=2048,  # DRL-code-pytorch 4.PPO batch_size (transitions per update)
    hidden=(64, 64),  # DRL-code-pytorch 4.PPO hidden_width
    lr=3e-4,  # DRL-code-pytorch 4.PPO lr_a / lr_c
    random_steps=0,  # on policy: no random phase
)

"""SAC (Haarnoja et al., 2018) on torchrl's stock ``SACLoss`` and ``SoftUpdate``.

Defaults follow the SAC of Lizhi-sjtu/DRL-code-pytorch (``5.SAC/SAC-continuous``), the
code the paper used for its SAC transfer runs: hidden width 256 (two layers, ReLU),
Adam 3e-4 for actor, critics and temperature, batch 256, gamma 0.99, tau 0.005,
adaptive temperature with target entropy ``-dim(A)``, one update per env step,
twin critics with MSE. The tanh-squashed Gaussian is torchrl's ``TanhNormal``; its
scale goes through torchrl's default ``biased_softplus_1.0`` mapping (torchrl's
``sota-implementations/sac``) instead of the reference's clamped ``exp(log_std)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.modules import ProbabilisticActor
from torchrl.objectives import SACLoss, SoftUpdate

from lesr_torchrl.objectives._nets import (
    action_bounds,
    mlp,
    qvalue_module,
    tanh_normal_actor,
)
from lesr_torchrl.objectives.parts import Learner

__all__ = ["SACLearner", "SACParts", "build", "make_sac"]


@dataclass
class SACParts:
    """Everything one SAC run trains with.

    Attributes:
        actor: the stochastic policy (``ProbabilisticActor``); deterministic (the
            squashed mean) under ``ExplorationType.DETERMINISTIC``.
        loss: the stock ``SACLoss``.
        actor_optimizer: Adam over the actor.
        critic_optimizer: Adam over both critics.
        alpha_optimizer: Adam over ``log_alpha``.
        target_updater: ``SoftUpdate`` of the target critics, every update.
        obs_key: the key the networks read.
    """

    actor: ProbabilisticActor
    loss: SACLoss
    actor_optimizer: torch.optim.Optimizer
    critic_optimizer: torch.optim.Optimizer
    alpha_optimizer: torch.optim.Optimizer
    target_updater: SoftUpdate
    obs_key: str

    def update(self, batch: TensorDictBase) -> tuple[float, float]:
        """One SAC update: critics, actor, temperature, targets (the reference's order).

        Args:
            batch: sampled transitions.

        Returns:
            ``(critic_loss, actor_loss)``.
        """
        out = self.loss(batch)
        q_loss, a_loss, alpha_loss = out["loss_qvalue"], out["loss_actor"], out["loss_alpha"]
        for opt in (self.critic_optimizer, self.actor_optimizer, self.alpha_optimizer):
            opt.zero_grad(set_to_none=True)
        # the three losses touch disjoint parameter sets (the actor loss sees detached
        # critics, the alpha loss a detached log-prob), so one backward serves all
        (q_loss + a_loss + alpha_loss).backward()
        for opt in (self.critic_optimizer, self.actor_optimizer, self.alpha_optimizer):
            opt.step()
        self.target_updater.step()
        return q_loss.item(), a_loss.item()


def make_sac(
    obs_dim: int,
    action_spec,
    *,
    obs_key: str,
    hidden: tuple[int, ...] = (256, 256),
    lr: float = 3e-4,
    gamma: float = 0.99,
    tau: float = 0.005,
) -> SACParts:
    """Build SAC with the reference's defaults on torchrl's stock modules.

    Args:
        obs_dim: size of the network input.
        action_spec: the env's Bounded action spec.
        obs_key: the key the networks read.
        hidden: hidden sizes (Lizhi-sjtu SAC ``hidden_width`` 256, two layers).
        lr: Adam learning rate of actor, critics and temperature (reference: 3e-4).
        gamma: discount (reference: 0.99).
        tau: Polyak coefficient (reference: 0.005).

    Examples:
        >>> from torchrl.data import Bounded
        >>> parts = make_sac(5, Bounded(-1.0, 1.0, shape=(2,)), obs_key="observation")
        >>> float(parts.loss.target_entropy)
        -2.0
    """
    from torchrl.data import Bounded

    low, high = action_bounds(action_spec)
    action_dim = low.numel()
    actor = tanh_normal_actor(obs_dim, action_spec, obs_key=obs_key, hidden=hidden)
    qvalue = qvalue_module(mlp(obs_dim + action_dim, 1, hidden, nn.ReLU), obs_key=obs_key)
    loss = SACLoss(
        actor,
        qvalue,
        num_qvalue_nets=2,
        loss_function="l2",  # reference: F.mse_loss for each critic
        alpha_init=1.0,  # reference: log_alpha initialised at 0
        fixed_alpha=False,  # reference: adaptive_alpha=True
        target_entropy=-float(action_dim),  # reference: target_entropy = -action_dim
        action_spec=Bounded(low, high, shape=low.shape),
    )
    loss.make_value_estimator(gamma=gamma)
    trainable = lambda params: [p for p in params.values(True, True) if p.requires_grad]  # noqa: E731
    return SACParts(
        actor=actor,
        loss=loss,
        actor_optimizer=torch.optim.Adam(trainable(loss.actor_network_params), lr=lr),
        critic_optimizer=torch.optim.Adam(trainable(loss.qvalue_network_params), lr=lr),
        alpha_optimizer=torch.optim.Adam([loss.log_alpha], lr=lr),
        target_updater=SoftUpdate(loss, tau=tau),
        obs_key=obs_key,
    )


class SACLearner(Learner):
    """SAC behind the training loop's interface: its stochastic actor collects; every
    update trains critics, actor and temperature."""

    def learn(self, sample: Any, update: int) -> tuple[float, float, bool]:
        q, a = self.parts.update(sample)
        return q, a, True


def build(obs_dim: int, action_spec, *, obs_key: str, config, options) -> SACLearner:
    """The registry's builder of ``sac`` (see :mod:`lesr_torchrl.algorithms.sac`)."""
    parts = make_sac(
        obs_dim,
        action_spec,
        obs_key=obs_key,
        hidden=config.hidden,
        lr=config.lr,
        gamma=config.gamma,
        tau=config.tau,
    )
    return SACLearner(config.algo, parts, on_policy=False)

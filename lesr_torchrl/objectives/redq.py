"""REDQ (Chen et al. 2021) on torchrl's stock ``REDQLoss`` and ``SoftUpdate``.

REDQ is SAC with an ensemble of N critics whose target takes the minimum over a random
subset of M of them, and G critic updates per env step (update-to-data ratio). From
the paper (and its code, watchernyu/REDQ ``redq_sac.py``): N = 10, M = 2, G = 20, the
policy (and temperature) updated once per G critic updates, 256-256 networks, Adam
3e-4, batch 256, tau 0.005, 5000 random steps, adaptive temperature with target
entropy ``-dim(A)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.modules import ProbabilisticActor
from torchrl.objectives import REDQLoss, SoftUpdate

from lesr_torchrl.objectives._nets import (
    action_bounds,
    mlp,
    qvalue_module,
    tanh_normal_actor,
)
from lesr_torchrl.objectives.parts import Learner

__all__ = ["REDQLearner", "REDQParts", "build", "make_redq"]


@dataclass
class REDQParts:
    """Everything one REDQ run trains with.

    Attributes:
        actor: the stochastic policy; the squashed mean under
            ``ExplorationType.DETERMINISTIC``.
        loss: the stock ``REDQLoss``.
        actor_optimizer, critic_optimizer, alpha_optimizer: Adam.
        target_updater: ``SoftUpdate`` of the target critics, every critic update.
        utd_ratio: critic updates per env step (G).
        obs_key: the key the networks read.
    """

    actor: ProbabilisticActor
    loss: REDQLoss
    actor_optimizer: torch.optim.Optimizer
    critic_optimizer: torch.optim.Optimizer
    alpha_optimizer: torch.optim.Optimizer
    target_updater: SoftUpdate
    utd_ratio: int
    obs_key: str

    def update(self, batches: list[TensorDictBase]) -> tuple[float, float]:
        """One env step's updates: a critic update per batch (G of them), the actor and
        temperature with the last (``redq_sac.py``'s ``policy_update_delay`` = G).

        Returns:
            ``(mean critic loss, actor loss)``.
        """
        q_total = 0.0
        for i, batch in enumerate(batches):
            last = i == len(batches) - 1
            out = self.loss(batch)
            opts = [self.critic_optimizer]
            total = out["loss_qvalue"]
            if last:
                opts += [self.actor_optimizer, self.alpha_optimizer]
                # disjoint parameters: the actor loss sees detached critics
                total = total + out["loss_actor"] + out["loss_alpha"]
            for opt in opts:
                opt.zero_grad(set_to_none=True)
            total.backward()
            for opt in opts:
                opt.step()
            self.target_updater.step()
            q_total += out["loss_qvalue"].item()
        return q_total / len(batches), out["loss_actor"].item()


def make_redq(
    obs_dim: int,
    action_spec,
    *,
    obs_key: str,
    hidden: tuple[int, ...] = (256, 256),
    lr: float = 3e-4,
    gamma: float = 0.99,
    tau: float = 0.005,
    num_critics: int = 10,
    critic_subset: int = 2,
    utd_ratio: int = 20,
) -> REDQParts:
    """Build REDQ with the paper's hyperparameters on torchrl's stock modules.

    Args:
        obs_dim: size of the network input.
        action_spec: the env's Bounded action spec.
        obs_key: the key the networks read.
        hidden: hidden sizes (256-256).
        lr: Adam learning rate of actor, critics and temperature (3e-4).
        gamma: discount (0.99).
        tau: Polyak coefficient (0.005).
        num_critics: ensemble size N (10).
        critic_subset: M, the critics the target's minimum is over (2).
        utd_ratio: G, critic updates per env step (20).

    Examples:
        >>> from torchrl.data import Bounded
        >>> parts = make_redq(3, Bounded(-1.0, 1.0, (2,)), obs_key="obs", hidden=(8,))
        >>> parts.loss.num_qvalue_nets, parts.loss.sub_sample_len, parts.utd_ratio
        (10, 2, 20)
    """
    from torchrl.data import Bounded

    low, high = action_bounds(action_spec)
    action_dim = low.numel()
    actor = tanh_normal_actor(obs_dim, action_spec, obs_key=obs_key, hidden=hidden)
    qvalue = qvalue_module(mlp(obs_dim + action_dim, 1, hidden, nn.ReLU), obs_key=obs_key)
    loss = REDQLoss(
        actor,
        qvalue,
        num_qvalue_nets=num_critics,
        sub_sample_len=critic_subset,
        loss_function="l2",  # redq_sac.py: F.mse_loss
        alpha_init=1.0,  # redq_sac.py: log_alpha initialised at 0
        min_alpha=0.0,  # redq_sac.py: the temperature is not clamped
        max_alpha=float("inf"),
        fixed_alpha=False,  # redq_sac.py: auto_alpha=True
        target_entropy=-float(action_dim),  # redq_sac.py: target_entropy 'mbpo' = -dim(A)
        action_spec=Bounded(low, high, shape=low.shape),
    )
    loss.make_value_estimator(gamma=gamma)
    # the stock loss registers this buffer on first use: now, so that a fresh learner's
    # state has the keys of a trained one (checkpoints)
    _ = loss.target_entropy
    trainable = lambda params: [p for p in params.values(True, True) if p.requires_grad]  # noqa: E731
    return REDQParts(
        actor=actor,
        loss=loss,
        actor_optimizer=torch.optim.Adam(trainable(loss.actor_network_params), lr=lr),
        critic_optimizer=torch.optim.Adam(trainable(loss.qvalue_network_params), lr=lr),
        alpha_optimizer=torch.optim.Adam([loss.log_alpha], lr=lr),
        target_updater=SoftUpdate(loss, tau=tau),
        utd_ratio=utd_ratio,
        obs_key=obs_key,
    )


class REDQLearner(Learner):
    """REDQ behind the training loop's interface: each env step draws G minibatches."""

    def sampler(self, rb, batch_size: int):
        g = self.parts.utd_ratio
        return lambda: [rb.sample() for _ in range(g)]

    def learn(self, sample: Any, update: int) -> tuple[float, float, bool]:
        q, a = self.parts.update(sample)
        return q, a, True


def build(obs_dim: int, action_spec, *, obs_key: str, config, options) -> REDQLearner:
    """The registry's builder of ``redq`` (see :mod:`lesr_torchrl.algorithms.redq`)."""
    parts = make_redq(
        obs_dim,
        action_spec,
        obs_key=obs_key,
        hidden=config.hidden,
        lr=config.lr,
        gamma=config.gamma,
        tau=config.tau,
        num_critics=options.num_critics,
        critic_subset=options.critic_subset,
        utd_ratio=options.utd_ratio,
    )
    return REDQLearner(config.algo, parts, on_policy=False)

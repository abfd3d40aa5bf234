"""CrossQ (Bhatt et al. 2024) on torchrl's stock ``CrossQLoss``.

CrossQ is SAC without target networks: the critic sees ``(s, a)`` and ``(s', a')`` in
one batch-normalised forward pass (Batch Renormalization, torchrl's
``BatchRenorm1d``), so its statistics cover both. From the paper (and its code,
adityab/CrossQ): critics 2048-2048 wide with BatchRenorm (momentum 0.01), Adam 1e-3
with beta1 0.5, the actor (and temperature) updated every 3 critic updates, batch
256, 5000 random steps, adaptive temperature with target entropy ``-dim(A)``.
Deviation: the actor is a plain 256-256 ReLU network (the paper's has BatchRenorm
layers too, which need train/eval switching around each collected step).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.modules import BatchRenorm1d, ProbabilisticActor
from torchrl.objectives import CrossQLoss

from lesr_torchrl.objectives._nets import (
    action_bounds,
    qvalue_module,
    tanh_normal_actor,
)
from lesr_torchrl.objectives.parts import Learner

__all__ = ["CrossQLearner", "CrossQParts", "build", "make_crossq", "renorm_critic"]


@dataclass
class CrossQParts:
    """Everything one CrossQ run trains with.

    Attributes:
        actor: the stochastic policy; the squashed mean under
            ``ExplorationType.DETERMINISTIC``.
        loss: the stock ``CrossQLoss``.
        actor_optimizer, critic_optimizer, alpha_optimizer: Adam (beta1 0.5).
        policy_delay: critic updates per actor and temperature update.
        obs_key: the key the networks read.
    """

    actor: ProbabilisticActor
    loss: CrossQLoss
    actor_optimizer: torch.optim.Optimizer
    critic_optimizer: torch.optim.Optimizer
    alpha_optimizer: torch.optim.Optimizer
    policy_delay: int
    obs_key: str

    def update(self, batch: TensorDictBase, *, update_actor: bool) -> tuple[float, float]:
        """One update: the critics, then (every ``policy_delay``) actor and temperature.

        Returns:
            ``(critic_loss, actor_loss)`` (nan when the actor was not updated).
        """
        q_loss, _ = self.loss.qvalue_loss(batch)
        _step(self.critic_optimizer, q_loss)
        if not update_actor:
            return q_loss.item(), float("nan")
        a_loss, meta = self.loss.actor_loss(batch)
        alpha_loss = self.loss.alpha_loss(meta["log_prob"])
        for opt in (self.actor_optimizer, self.alpha_optimizer):
            opt.zero_grad(set_to_none=True)
        # disjoint parameters: the actor loss sees detached critics, the alpha loss a
        # detached log-prob
        (a_loss + alpha_loss).backward()
        self.actor_optimizer.step()
        self.alpha_optimizer.step()
        return q_loss.item(), a_loss.item()


def _step(optimizer: torch.optim.Optimizer, loss: torch.Tensor) -> None:
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()


class _Concat(nn.Module):
    """``net(cat(inputs, -1))``: the critic reads ``[obs, action]`` as one vector."""

    def __init__(self, net: nn.Module) -> None:
        super().__init__()
        self.net = net

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat(inputs, -1))


def renorm_critic(
    in_dim: int, hidden: tuple[int, ...], *, momentum: float, warmup_steps: int
) -> nn.Module:
    """CrossQ's critic: BatchRenorm on the (concatenated) input, then Linear /
    BatchRenorm / ReLU layers and a Linear head.

    Examples:
        >>> critic = renorm_critic(3, (8,), momentum=0.01, warmup_steps=10)
        >>> critic(torch.zeros(4, 2), torch.zeros(4, 1)).shape
        torch.Size([4, 1])
    """
    layers: list[nn.Module] = [BatchRenorm1d(in_dim, momentum=momentum, warmup_steps=warmup_steps)]
    width = in_dim
    for h in hidden:
        layers += [
            nn.Linear(width, h),
            BatchRenorm1d(h, momentum=momentum, warmup_steps=warmup_steps),
            nn.ReLU(),
        ]
        width = h
    layers.append(nn.Linear(width, 1))
    return _Concat(nn.Sequential(*layers))


def make_crossq(
    obs_dim: int,
    action_spec,
    *,
    obs_key: str,
    hidden: tuple[int, ...] = (256, 256),
    critic_hidden: tuple[int, ...] = (2048, 2048),
    lr: float = 1e-3,
    beta1: float = 0.5,
    gamma: float = 0.99,
    policy_delay: int = 3,
    bn_momentum: float = 0.01,
    bn_warmup_steps: int = 100_000,
) -> CrossQParts:
    """Build CrossQ with the paper's hyperparameters on torchrl's stock modules.

    Args:
        obs_dim: size of the network input.
        action_spec: the env's Bounded action spec.
        obs_key: the key the networks read.
        hidden: the actor's hidden sizes (256-256).
        critic_hidden: the critics' hidden sizes (2048-2048).
        lr: Adam learning rate of actor, critics, temperature (1e-3).
        beta1: Adam's beta1 (0.5).
        gamma: discount (0.99).
        policy_delay: critic updates per actor update (3).
        bn_momentum: BatchRenorm momentum (0.01, i.e. flax's 0.99).
        bn_warmup_steps: BatchRenorm's steps of plain batch norm first (100 000).

    Examples:
        >>> from torchrl.data import Bounded
        >>> parts = make_crossq(3, Bounded(-1.0, 1.0, (2,)), obs_key="obs", hidden=(8,),
        ...                     critic_hidden=(16,))
        >>> type(parts.loss).__name__, parts.policy_delay
        ('CrossQLoss', 3)
    """
    from torchrl.data import Bounded

    low, high = action_bounds(action_spec)
    action_dim = low.numel()
    actor = tanh_normal_actor(obs_dim, action_spec, obs_key=obs_key, hidden=hidden)
    critic = renorm_critic(
        obs_dim + action_dim, critic_hidden, momentum=bn_momentum, warmup_steps=bn_warmup_steps
    )
    qvalue = qvalue_module(critic, obs_key=obs_key)
    loss = CrossQLoss(
        actor,
        qvalue,
        num_qvalue_nets=2,
        loss_function="l2",
        alpha_init=1.0,
        fixed_alpha=False,
        target_entropy=-float(action_dim),
        action_spec=Bounded(low, high, shape=low.shape),
        # BatchRenorm updates its running statistics in place, which vmap refuses:
        # the critics run one after the other (torchrl's own switch for it)
        deactivate_vmap=True,
    )
    loss.make_value_estimator(gamma=gamma)
    trainable = lambda params: [p for p in params.values(True, True) if p.requires_grad]  # noqa: E731
    betas = (beta1, 0.999)
    return CrossQParts(
        actor=actor,
        loss=loss,
        actor_optimizer=torch.optim.Adam(trainable(loss.actor_network_params), lr=lr, betas=betas),
        critic_optimizer=torch.optim.Adam(
            trainable(loss.qvalue_network_params), lr=lr, betas=betas
        ),
        alpha_optimizer=torch.optim.Adam([loss.log_alpha], lr=lr, betas=betas),
        policy_delay=policy_delay,
        obs_key=obs_key,
    )


class CrossQLearner(Learner):
    """CrossQ behind the training loop's interface: its stochastic actor collects; the
    actor and temperature learn every ``policy_delay`` updates."""

    def learn(self, sample: Any, update: int) -> tuple[float, float, bool]:
        actor = update % self.parts.policy_delay == 0
        q, a = self.parts.update(sample, update_actor=actor)
        return q, a, actor


def build(obs_dim: int, action_spec, *, obs_key: str, config, options) -> CrossQLearner:
    """The registry's builder of ``crossq`` (see :mod:`lesr_torchrl.algorithms.crossq`)."""
    parts = make_crossq(
        obs_dim,
        action_spec,
        obs_key=obs_key,
        hidden=config.hidden,
        critic_hidden=tuple(options.critic_hidden),
        lr=config.lr,
        beta1=options.beta1,
        gamma=config.gamma,
        policy_delay=options.actor_delay,
        bn_momentum=options.bn_momentum,
        bn_warmup_steps=options.bn_warmup_steps,
    )
    return CrossQLearner(config.algo, parts, on_policy=False)

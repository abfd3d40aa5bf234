"""PPO (Schulman et al., 2017) on torchrl's stock ``ClipPPOLoss`` and ``GAE``.

Defaults follow Lizhi-sjtu/DRL-code-pytorch (``4.PPO-continuous``), the code the paper
used for its PPO transfer runs: 64-64 tanh networks with orthogonal init, Adam 3e-4
(eps 1e-5) for actor and critic, 2048 transitions per update, minibatches of 64, 10
epochs, gamma 0.99, GAE lambda 0.95, clip 0.2, entropy coefficient 0.01, advantage
normalisation, state normalisation, gradient clipping at 0.5, linear learning-rate
decay. The policy is the reference's Gaussian (tanh-bounded mean, state-independent
log-std); actions are clipped to the box before the env, the unclipped sample is
what the loss sees. Not taken: the reference's reward scaling.

State normalisation: :class:`RunningNorm` holds exact running mean/std (Welford, as
the reference's ``RunningMeanStd``) in front of actor and critic. It is updated
with each collected batch *after* that batch's epochs, so the log-probabilities
stored at collection and those the loss recomputes use the same statistics.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import AddStateIndependentNormalScale, TensorDictModule
from torch import nn
from torchrl.modules import IndependentNormal, ProbabilisticActor
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from lesr_torchrl.objectives._nets import DirectWriteModule, ScaledTanh, action_bounds, mlp
from lesr_torchrl.objectives.parts import Learner

__all__ = ["PPOLearner", "PPOParts", "RunningNorm", "build", "make_ppo"]

_log = logging.getLogger(__name__)


class RunningNorm(nn.Module):
    """``(x - mean) / (std + 1e-8)`` with exact running statistics (buffers).

    Args:
        dim: the input size.

    Examples:
        >>> norm = RunningNorm(2)
        >>> norm.update(torch.tensor([[0.0, 1.0], [2.0, 3.0]]))
        >>> norm(torch.tensor([[1.0, 2.0]]))
        tensor([[0., 0.]])
    """

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))
        self.register_buffer("mean", torch.zeros(dim, dtype=torch.float64))
        self.register_buffer("m2", torch.zeros(dim, dtype=torch.float64))

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        """Fold a batch ``[N, dim]`` into the statistics (Chan et al.'s parallel update)."""
        x = x.reshape(-1, self.mean.numel()).to(torch.float64)
        n = x.shape[0]
        if n == 0:
            return
        mean_b = x.mean(0)
        m2_b = ((x - mean_b) ** 2).sum(0)
        total = self.count + n
        delta = mean_b - self.mean
        self.mean += delta * n / total
        self.m2 += m2_b + delta**2 * self.count * n / total
        self.count.fill_(total)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.count < 2:
            return x
        std = (self.m2 / self.count).sqrt().to(x.dtype)
        return (x - self.mean.to(x.dtype)) / (std + 1e-8)


def _orthogonal_init(net: nn.Module, last_gain: float) -> None:
    """The reference's orthogonal init: gain 1 (0.01 for the policy mean), zero bias."""
    linears = [m for m in net.modules() if isinstance(m, nn.Linear)]
    for i, layer in enumerate(linears):
        nn.init.orthogonal_(layer.weight, gain=last_gain if i == len(linears) - 1 else 1.0)
        nn.init.zeros_(layer.bias)


@dataclass
class PPOParts:
    """Everything one PPO run trains with.

    Attributes:
        actor: the Gaussian policy (the mean under ``ExplorationType.DETERMINISTIC``).
        critic: the state-value network.
        norm: the shared state normaliser.
        loss: the stock ``ClipPPOLoss``.
        advantage: the stock ``GAE`` module.
        optimizer: Adam over actor and critic (separate parameters, one step).
        max_grad_norm: gradient clipping (reference: 0.5).
        epochs: passes over each batch (reference ``K_epochs`` 10).
        minibatch_size: reference ``mini_batch_size`` 64.
        obs_key: the key the networks read.
    """

    actor: ProbabilisticActor
    critic: TensorDictModule
    norm: RunningNorm
    loss: ClipPPOLoss
    advantage: GAE
    optimizer: torch.optim.Optimizer
    max_grad_norm: float
    epochs: int
    minibatch_size: int
    obs_key: str

    def update(self, batch: TensorDictBase, *, lr: float | None = None) -> tuple[float, float]:
        """Epochs of clipped-PPO minibatch updates on one collected batch.

        Args:
            batch: a collected batch with time as the last batch dim.
            lr: the learning rate for this batch (linear decay); ``None`` keeps it.

        Returns:
            ``(critic_loss, actor_objective_loss)`` of the last minibatch.
        """
        if lr is not None:
            for group in self.optimizer.param_groups:
                group["lr"] = lr
        with torch.no_grad():
            self.advantage(batch)
        flat = batch.reshape(-1)
        n = flat.shape[0]
        q_value = a_value = float("nan")
        for _ in range(self.epochs):
            perm = torch.randperm(n)
            for start in range(0, n, self.minibatch_size):
                mb = flat[perm[start : start + self.minibatch_size]]
                out = self.loss(mb)
                total = out["loss_objective"] + out["loss_critic"] + out["loss_entropy"]
                self.optimizer.zero_grad(set_to_none=True)
                total.backward()
                nn.utils.clip_grad_norm_(self.loss.parameters(), self.max_grad_norm)
                self.optimizer.step()
                q_value, a_value = out["loss_critic"].item(), out["loss_objective"].item()
                if not (torch.isfinite(total)):
                    return q_value, float("nan")
        self.norm.update(flat.get(self.obs_key))
        return q_value, a_value


def make_ppo(
    obs_dim: int,
    action_spec,
    *,
    obs_key: str,
    hidden: tuple[int, ...] = (64, 64),
    lr: float = 3e-4,
    gamma: float = 0.99,
    lmbda: float = 0.95,
    clip_epsilon: float = 0.2,
    entropy_coef: float = 0.01,
    epochs: int = 10,
    minibatch_size: int = 64,
    max_grad_norm: float = 0.5,
) -> PPOParts:
    """Build PPO with the reference's defaults on torchrl's stock modules.

    Args:
        obs_dim: size of the network input.
        action_spec: the env's Bounded action spec.
        obs_key: the key the networks read.
        hidden: hidden sizes, tanh (reference ``hidden_width`` 64, ``use_tanh``).
        lr: Adam learning rate of actor and critic (reference ``lr_a = lr_c = 3e-4``).
        gamma: discount (reference 0.99).
        lmbda: GAE lambda (reference ``lamda`` 0.95).
        clip_epsilon: ratio clip (reference ``epsilon`` 0.2).
        entropy_coef: entropy bonus (reference ``entropy_coef`` 0.01).
        epochs: reference ``K_epochs`` 10.
        minibatch_size: reference ``mini_batch_size`` 64.
        max_grad_norm: reference ``use_grad_clip`` at 0.5.

    Examples:
        >>> from torchrl.data import Bounded
        >>> parts = make_ppo(5, Bounded(-1.0, 1.0, shape=(2,)), obs_key="observation")
        >>> parts.epochs, parts.minibatch_size
        (10, 64)
    """
    from torchrl.data import Bounded

    low, high = action_bounds(action_spec)
    action_dim = low.numel()
    norm = RunningNorm(obs_dim)
    body = mlp(obs_dim, action_dim, hidden, nn.Tanh)
    _orthogonal_init(body, last_gain=0.01)
    actor_net = nn.Sequential(
        norm, body, ScaledTanh(low, high), AddStateIndependentNormalScale(action_dim)
    )
    actor = ProbabilisticActor(
        DirectWriteModule(actor_net, in_keys=[obs_key], out_keys=["loc", "scale"]),
        in_keys=["loc", "scale"],
        spec=Bounded(low, high, shape=low.shape),
        distribution_class=IndependentNormal,
        return_log_prob=True,
    )
    critic_body = mlp(obs_dim, 1, hidden, nn.Tanh)
    _orthogonal_init(critic_body, last_gain=1.0)
    critic = DirectWriteModule(
        nn.Sequential(norm, critic_body), in_keys=[obs_key], out_keys=["state_value"]
    )
    advantage = GAE(gamma=gamma, lmbda=lmbda, value_network=critic, average_gae=False)
    loss = ClipPPOLoss(
        actor,
        critic,
        clip_epsilon=clip_epsilon,
        entropy_coeff=entropy_coef,
        critic_coeff=1.0,
        loss_critic_type="l2",  # reference: F.mse_loss(v_s, v_target)
        normalize_advantage=True,  # reference: use_adv_norm
    )
    params = [p for p in loss.parameters() if p.requires_grad]
    return PPOParts(
        actor=actor,
        critic=critic,
        norm=norm,
        loss=loss,
        advantage=advantage,
        optimizer=torch.optim.Adam(params, lr=lr, eps=1e-5),  # reference: set_adam_eps
        max_grad_norm=max_grad_norm,
        epochs=epochs,
        minibatch_size=minibatch_size,
        obs_key=obs_key,
    )


@dataclass
class PPOLearner(Learner):
    """PPO behind the training loop's interface: learns on policy from each collected
    batch, with the reference's linear learning-rate decay; its Gaussian sample is
    clipped to the action box for the env only (the loss sees the sample).

    Attributes:
        lr: the initial learning rate.
        lr_decay: decay it linearly to 0 over the run (DRL-code-pytorch
            ``use_lr_decay``).
    """

    lr: float = 3e-4
    lr_decay: bool = True

    def learn_batch(self, batch, *, lr: float | None = None) -> tuple[float, float]:
        return self.parts.update(batch, lr=lr)

    def batch_lr(self, progress: float) -> float | None:
        return self.lr * max(0.0, 1.0 - progress) if self.lr_decay else None

    def env_transform(self, action_spec) -> Any | None:
        from torchrl.envs.transforms import ClipTransform

        low, high = action_bounds(action_spec)
        if not bool((low == low[0]).all() and (high == high[0]).all()):
            # ClipTransform takes scalar bounds only
            _log.warning("non-uniform action bounds: PPO actions go to the env unclipped")
            return None
        return ClipTransform(
            in_keys_inv=["action"], out_keys_inv=["action"], low=float(low[0]), high=float(high[0])
        )


def build(obs_dim: int, action_spec, *, obs_key: str, config, options) -> PPOLearner:
    """The registry's builder of ``ppo`` (see :mod:`lesr_torchrl.algorithms.ppo`)."""
    parts = make_ppo(
        obs_dim,
        action_spec,
        obs_key=obs_key,
        hidden=config.hidden,
        lr=config.lr,
        gamma=config.gamma,
        lmbda=options.gae_lambda,
        clip_epsilon=options.clip_epsilon,
        entropy_coef=options.entropy_coef,
        epochs=options.ppo_epochs,
        minibatch_size=options.ppo_minibatch,
        max_grad_norm=options.max_grad_norm,
    )
    return PPOLearner(config.algo, parts, on_policy=True, lr=config.lr, lr_decay=options.lr_decay)

"""DDPG (Lillicrap et al. 2016) on torchrl's stock ``DDPGLoss`` and ``SoftUpdate``.

The variant is the TD3 paper's "our DDPG" (Fujimoto et al. 2018, sfujim/TD3
``OurDDPG.py``): 256-256 ReLU networks, a tanh actor head, Adam 3e-4 for both, batch
256, tau 0.005, Gaussian exploration noise 0.1 x max_action, and per update the
critic, then the actor against the updated critic, then both targets. The stock
loss's ``loss_value`` and ``loss_actor`` are called as they are; ``tests/
test_objectives.py`` checks the update equals them on the same batch.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.modules import AdditiveGaussianModule
from torchrl.objectives import DDPGLoss, SoftUpdate

from lesr_torchrl.objectives._nets import DirectWriteModule, ScaledTanh, action_bounds, mlp
from lesr_torchrl.objectives.parts import Learner

__all__ = ["DDPGLearner", "DDPGParts", "build", "make_ddpg"]


@dataclass
class DDPGParts:
    """Everything one DDPG run trains with.

    Attributes:
        actor: the deterministic policy (evaluation).
        exploration_policy: ``actor`` followed by Gaussian noise (collection).
        qvalue: the critic.
        loss: the stock ``DDPGLoss`` (target actor and target critic).
        actor_optimizer: Adam over the actor.
        critic_optimizer: Adam over the critic.
        target_updater: ``SoftUpdate`` of both targets, every update.
        obs_key: the key the networks read.
    """

    actor: TensorDictModule
    exploration_policy: TensorDictSequential
    qvalue: TensorDictModule
    loss: DDPGLoss
    actor_optimizer: torch.optim.Optimizer
    critic_optimizer: torch.optim.Optimizer
    target_updater: SoftUpdate
    obs_key: str

    def update(self, batch: TensorDictBase) -> tuple[float, float]:
        """One update (``OurDDPG.train``): critic, actor, targets.

        Returns:
            ``(critic_loss, actor_loss)``.
        """
        q_loss, _ = self.loss.loss_value(batch)
        _step(self.critic_optimizer, q_loss)
        a_loss, _ = self.loss.loss_actor(batch)
        _step(self.actor_optimizer, a_loss)
        self.target_updater.step()
        return q_loss.item(), a_loss.item()


def _step(optimizer: torch.optim.Optimizer, loss: torch.Tensor) -> None:
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()


def make_ddpg(
    obs_dim: int,
    action_spec,
    *,
    obs_key: str,
    hidden: tuple[int, ...] = (256, 256),
    lr: float = 3e-4,
    gamma: float = 0.99,
    tau: float = 0.005,
    expl_noise: float = 0.1,
) -> DDPGParts:
    """Build "our DDPG" of the TD3 paper on torchrl's stock modules.

    Args:
        obs_dim: size of the network input.
        action_spec: the env's Bounded action spec.
        obs_key: the key the networks read.
        hidden: hidden sizes (OurDDPG.py: 256-256).
        lr: Adam learning rate of actor and critic (OurDDPG.py: 3e-4).
        gamma: discount (0.99).
        tau: Polyak coefficient (OurDDPG.py: 0.005).
        expl_noise: exploration noise std, times max_action (main.py: 0.1).

    Examples:
        >>> from torchrl.data import Bounded
        >>> parts = make_ddpg(3, Bounded(-1.0, 1.0, shape=(2,)), obs_key="obs", hidden=(8,))
        >>> type(parts.loss).__name__
        'DDPGLoss'
    """
    from torchrl.data import Bounded

    low, high = action_bounds(action_spec)
    action_dim = low.numel()
    max_action = float((high - low).max()) / 2
    actor = DirectWriteModule(
        nn.Sequential(mlp(obs_dim, action_dim, hidden, nn.ReLU), ScaledTanh(low, high)),
        in_keys=[obs_key],
        out_keys=["action"],
    )
    qvalue = DirectWriteModule(
        mlp(obs_dim + action_dim, 1, hidden, nn.ReLU),
        in_keys=[obs_key, "action"],
        out_keys=["state_action_value"],
    )
    noise = AdditiveGaussianModule(
        spec=Bounded(low, high, shape=low.shape),
        sigma_init=1.0,
        sigma_end=1.0,
        std=expl_noise * max_action,
        action_key="action",
    )
    loss = DDPGLoss(actor, qvalue, loss_function="l2", delay_actor=True, delay_value=True)
    loss.make_value_estimator(gamma=gamma)
    trainable = lambda params: [p for p in params.values(True, True) if p.requires_grad]  # noqa: E731
    return DDPGParts(
        actor=actor,
        exploration_policy=TensorDictSequential(actor, noise),
        qvalue=qvalue,
        loss=loss,
        actor_optimizer=torch.optim.Adam(trainable(loss.actor_network_params), lr=lr),
        critic_optimizer=torch.optim.Adam(trainable(loss.value_network_params), lr=lr),
        target_updater=SoftUpdate(loss, tau=tau),
        obs_key=obs_key,
    )


class DDPGLearner(Learner):
    """DDPG behind the training loop's interface: collects with its exploration noise,
    updates actor and critic every step."""

    @property
    def collect_policy(self) -> Any:
        return self.parts.exploration_policy

    def learn(self, sample: Any, update: int) -> tuple[float, float, bool]:
        q, a = self.parts.update(sample)
        return q, a, True


def build(obs_dim: int, action_spec, *, obs_key: str, config, options) -> DDPGLearner:
    """The registry's builder of ``ddpg`` (see :mod:`lesr_torchrl.algorithms.ddpg`)."""
    parts = make_ddpg(
        obs_dim,
        action_spec,
        obs_key=obs_key,
        hidden=config.hidden,
        lr=config.lr,
        gamma=config.gamma,
        tau=config.tau,
        expl_noise=options.expl_noise,
    )
    return DDPGLearner(config.algo, parts, on_policy=False)

"""One way to build and drive any of the three algorithms: :func:`make_parts`.

The training loop needs the same few things of TD3, SAC and PPO: the policy to collect
with, the deterministic one to evaluate, whether it learns off or on policy, how to
draw a minibatch from the replay buffer and how to learn from it, and any transform
the env needs for the algorithm. :class:`Learner` is that interface; each algorithm's
parts (:class:`~lesr_torchrl.objectives.TD3Parts`, ``SACParts``, ``PPOParts``) stay
what their builders return, wrapped here, so the loop has no per-algorithm branch.
"""

from __future__ import annotations

import copy
import dataclasses
import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import torch

from lesr_torchrl import _versions
from lesr_torchrl.objectives.ppo import PPOParts, make_ppo
from lesr_torchrl.objectives.sac import SACParts, make_sac
from lesr_torchrl.objectives.td3 import FastTD3Loss, TD3Parts, make_td3

__all__ = ["ALGOS", "Learner", "make_parts"]

_log = logging.getLogger(__name__)

ALGOS = ("td3", "sac", "ppo")


@dataclass
class Learner:
    """An algorithm's parts behind the interface the training loop uses.

    Attributes:
        algo: ``"td3"``, ``"sac"`` or ``"ppo"``.
        parts: what the algorithm's builder returned (networks, loss, optimizers).
        on_policy: PPO learns from each collected batch; TD3 and SAC from a buffer.
    """

    algo: Literal["td3", "sac", "ppo"]
    parts: TD3Parts | SACParts | PPOParts
    on_policy: bool

    @property
    def actor(self) -> Any:
        """The policy evaluations run (deterministic under
        ``ExplorationType.DETERMINISTIC``)."""
        return self.parts.actor

    @property
    def collect_policy(self) -> Any:
        """The policy the collector runs: TD3's actor with its exploration noise; SAC's
        and PPO's stochastic actor."""
        return self.parts.exploration_policy if self.algo == "td3" else self.parts.actor

    @property
    def obs_key(self) -> str:
        return self.parts.obs_key

    def sampler(self, rb, batch_size: int) -> Callable[[], Any]:
        """Draws one minibatch from ``rb``: plain tensors for TD3's fast loss (read from
        the buffer's storage directly, :class:`DirectSampler`), ``rb.sample()`` else."""
        fast = self.algo == "td3" and isinstance(self.parts.loss, FastTD3Loss)
        if fast and _versions.internals_tested():  # it reads the storage's private tensors
            return DirectSampler(rb, batch_size, self.parts.obs_key)
        return rb.sample

    def learn(self, sample: Any, update: int) -> tuple[float, float, bool]:
        """Update ``update`` (counted from 1) of an off-policy learner on ``sample``.

        Returns:
            ``(critic_loss, actor_loss, actor_updated)``; TD3 updates its actor every
            ``policy_delay`` updates (Fujimoto's ``total_it % policy_freq == 0``), SAC
            every time.
        """
        if self.algo == "sac":
            q, a = self.parts.update(sample)
            return q, a, True
        actor = update % self.parts.policy_delay == 0
        if isinstance(sample, tuple):
            q, a = self.parts.update_tensors(*sample, update_actor=actor)
        else:
            q, a = self.parts.update(sample, update_actor=actor)
        return q, a, actor

    def learn_batch(self, batch, *, lr: float | None = None) -> tuple[float, float]:
        """PPO's update on one collected batch (``lr``: this batch's learning rate)."""
        return self.parts.update(batch, lr=lr)

    def _stateful(self) -> dict[str, torch.nn.Module | torch.optim.Optimizer]:
        """The parts with a state: every module and optimizer, by field name."""
        values = {f.name: getattr(self.parts, f.name) for f in dataclasses.fields(self.parts)}
        return {
            name: value
            for name, value in values.items()
            if isinstance(value, torch.nn.Module | torch.optim.Optimizer)
        }

    def state_dict(self) -> dict[str, Any]:
        """Every network's and optimizer's state (targets, exploration noise, SAC's
        temperature, PPO's state normaliser included), by the parts' field names."""
        return {name: part.state_dict() for name, part in self._stateful().items()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict` output into these parts (in place: the optimizers
        keep updating the same parameters).

        Raises:
            ValueError: ``state`` is of other parts (another algorithm or network).
        """
        mine = self._stateful()
        if set(state) != set(mine):
            raise ValueError(
                f"the saved learner has parts {sorted(state)}, this {self.algo} learner "
                f"{sorted(mine)}"
            )
        for name, value in state.items():
            part = mine[name]
            if isinstance(part, torch.optim.Optimizer):
                # An optimizer adopts the state's tensors as they are: copied, so that
                # two learners loaded from one state do not share their moments.
                value = copy.deepcopy(value)
            try:
                part.load_state_dict(value)
            except (RuntimeError, ValueError, KeyError) as err:
                first = str(err).strip().splitlines()[0]
                raise ValueError(f"the saved {name} does not fit this learner: {first}") from None

    def critic_spectral_norm(self) -> float:
        """Spectral-norm bound of the (first) critic, from the weights the loss trained
        (TD3 / SAC: Q1 of the stacked twin critics; PPO: the state-value network); nan
        (logged) when it cannot be computed."""
        import traceback

        from lesr_torchrl.monitor import spectral_norm_bound

        loss = self.parts.loss
        if hasattr(loss, "qvalue_network_params"):
            module = copy.deepcopy(loss.qvalue_network)
            loss.qvalue_network_params.detach()[0].to_module(module)
        else:
            module = self.parts.critic
        try:
            return float(spectral_norm_bound(module))
        except Exception:
            _log.warning("no spectral norm bound:\n%s", traceback.format_exc())
            return float("nan")

    def env_transform(self, action_spec) -> Any | None:
        """A transform the env needs for this algorithm: PPO's Gaussian sample is
        clipped to the action box for the env only (the loss sees the sample)."""
        if self.algo != "ppo":
            return None
        from torchrl.envs.transforms import ClipTransform

        from lesr_torchrl.objectives._nets import action_bounds

        low, high = action_bounds(action_spec)
        if not bool((low == low[0]).all() and (high == high[0]).all()):
            # ClipTransform takes scalar bounds only
            _log.warning("non-uniform action bounds: PPO actions go to the env unclipped")
            return None
        return ClipTransform(
            in_keys_inv=["action"], out_keys_inv=["action"], low=float(low[0]), high=float(high[0])
        )


def make_parts(
    algo: str,
    obs_dim: int,
    action_spec,
    *,
    obs_key: str,
    hidden: tuple[int, ...],
    lr: float,
    gamma: float,
    tau: float = 0.005,
    policy_noise: float = 0.2,
    noise_clip: float = 0.5,
    expl_noise: float = 0.1,
    policy_delay: int = 2,
    loss: Literal["fast", "stock"] = "fast",
    gae_lambda: float = 0.95,
    clip_epsilon: float = 0.2,
    entropy_coef: float = 0.01,
    ppo_epochs: int = 10,
    ppo_minibatch: int = 64,
    max_grad_norm: float = 0.5,
) -> Learner:
    """The networks, loss and update of ``algo``, behind one interface.

    The keywords are :class:`~lesr_torchrl.train.TrainConfig`'s names; each algorithm
    reads its own (TD3: ``tau`` to ``loss``; PPO: ``gae_lambda`` to
    ``max_grad_norm``; SAC: ``tau``) and the builders give the references' defaults.

    Args:
        algo: ``"td3"``, ``"sac"`` or ``"ppo"``.
        obs_dim: the network input size.
        action_spec: the env's Bounded action spec.
        obs_key: the key the networks read.
        hidden: hidden layer sizes.
        lr: Adam learning rate of every network.
        gamma: discount.
        tau, policy_noise, noise_clip, expl_noise, policy_delay, loss: TD3's (``tau``
            SAC's too); see :func:`~lesr_torchrl.objectives.make_td3`.
        gae_lambda, clip_epsilon, entropy_coef, ppo_epochs, ppo_minibatch, max_grad_norm:
            PPO's; see :func:`~lesr_torchrl.objectives.make_ppo`.

    Examples:
        >>> from torchrl.data import Bounded
        >>> spec = Bounded(-1.0, 1.0, (2,))
        >>> learner = make_parts("sac", 3, spec, obs_key="obs", hidden=(8,), lr=3e-4, gamma=0.99)
        >>> learner.on_policy, learner.collect_policy is learner.actor
        (False, True)
    """
    if algo == "td3":
        parts = make_td3(
            obs_dim,
            action_spec,
            obs_key=obs_key,
            hidden=hidden,
            actor_lr=lr,
            critic_lr=lr,
            gamma=gamma,
            tau=tau,
            policy_noise=policy_noise,
            noise_clip=noise_clip,
            expl_noise=expl_noise,
            policy_delay=policy_delay,
            loss=loss,
        )
    elif algo == "sac":
        parts = make_sac(
            obs_dim, action_spec, obs_key=obs_key, hidden=hidden, lr=lr, gamma=gamma, tau=tau
        )
    elif algo == "ppo":
        parts = make_ppo(
            obs_dim,
            action_spec,
            obs_key=obs_key,
            hidden=hidden,
            lr=lr,
            gamma=gamma,
            lmbda=gae_lambda,
            clip_epsilon=clip_epsilon,
            entropy_coef=entropy_coef,
            epochs=ppo_epochs,
            minibatch_size=ppo_minibatch,
            max_grad_norm=max_grad_norm,
        )
    else:
        raise ValueError(f"unknown algo {algo!r}; use one of: {', '.join(ALGOS)}")
    return Learner(algo, parts, on_policy=algo == "ppo")


class DirectSampler:
    """Uniform sampling with replacement from a torchrl ``ReplayBuffer``'s storage,
    indexing its tensors directly (plain tensors for ``TD3Parts.update_tensors``).

    The buffer's own ``sample()`` draws the same distribution (``RandomSampler``:
    uniform, with replacement, as Fujimoto's ``np.random.randint``) through sampler and
    TensorDict machinery on every batch; this reads the storage's tensors once and
    indexes them. Used by TD3's fast loss; ``loss="stock"`` samples with
    ``ReplayBuffer.sample``.
    """

    def __init__(self, rb, batch_size: int, key: str):
        self.rb, self.batch_size, self.key = rb, batch_size, key
        self._tensors = None

    def __call__(self) -> tuple[torch.Tensor, ...]:
        """``(obs, action, reward, next_obs, terminated)`` of ``batch_size`` transitions."""
        if self._tensors is None:
            data = self.rb.storage._storage  # preallocated by the first extend
            k = self.key
            keys = [k, "action", ("next", "reward"), ("next", k), ("next", "terminated")]
            self._tensors = [data.get(key) for key in keys]
        idx = torch.randint(0, len(self.rb), (self.batch_size,))
        return tuple(t[idx] for t in self._tensors)

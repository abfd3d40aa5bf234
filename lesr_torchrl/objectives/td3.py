"""TD3 (Fujimoto et al., 2018) on torchrl's stock ``TD3Loss`` and ``SoftUpdate``.

:func:`make_td3` builds the networks of the reference implementation
(https://github.com/sfujim/TD3, ``TD3.py``), the stock loss, the two Adam optimizers
and the Polyak target updater. :class:`FastTD3Loss` is a thin subclass of the stock
``TD3Loss`` that computes the same losses on plain tensors: the stock module spends
much of an update on vmap, TensorDictModule call handling, parameter swapping and
``step_mdp`` (benchmarks/td3_throughput.py measures it), and its actor loss runs both
critics though only Q1 enters it. The
subclass shares the stock module's parameters, targets and RNG use, so the
optimizers and ``SoftUpdate`` work on it unchanged; ``tests/test_objectives.py``
checks that values and gradients equal the stock module's on the same batch.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import torch
import torch.nn.functional as F
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential, skip_existing
from torch import nn
from torchrl.envs.utils import ExplorationType, exploration_type
from torchrl.modules import AdditiveGaussianModule
from torchrl.objectives import SoftUpdate, TD3Loss

from lesr_torchrl import _versions
from lesr_torchrl.objectives._internals import soft_update_pairs
from lesr_torchrl.objectives._nets import DirectWriteModule, ScaledTanh, action_bounds, mlp
from lesr_torchrl.objectives.parts import DirectSampler, Learner

__all__ = [
    "FastExplorationPolicy",
    "FastGaussianNoise",
    "FastTD3Loss",
    "ForeachSoftUpdate",
    "TD3Learner",
    "TD3Parts",
    "build",
    "make_td3",
]


def _linear_keys(module: nn.Module) -> list[tuple[str, ...]]:
    """Parameter-dict key prefixes of the ``nn.Linear`` layers of ``module``, in order."""
    return [tuple(n.split(".")) for n, m in module.named_modules() if isinstance(m, nn.Linear)]


def _check_plain_mlp(module: nn.Module, *, tanh_head: bool) -> None:
    """The fast path knows one architecture: Linear/ReLU/.../Linear (+ ScaledTanh)."""
    seq = [
        m
        for m in module.modules()
        if isinstance(m, nn.Linear | nn.ReLU | ScaledTanh)
        or not list(m.children())  # any other leaf module is unknown here
    ]
    kinds = [type(m) for m in seq]
    expected_tail = [ScaledTanh] if tanh_head else []
    body = kinds[: len(kinds) - len(expected_tail)]
    ok = (
        kinds[len(body) :] == expected_tail
        and len(body) % 2 == 1
        and all(k is (nn.Linear if i % 2 == 0 else nn.ReLU) for i, k in enumerate(body))
    )
    if not ok:
        raise TypeError(
            "FastTD3Loss computes Linear/ReLU networks (and a ScaledTanh actor head) only, got "
            f"{[k.__name__ for k in kinds]}; build the networks with make_td3 or use "
            "loss='stock' for other architectures"
        )


class FastTD3Loss(TD3Loss):
    """The stock ``TD3Loss``, computed on plain tensors.

    Same constructor as ``TD3Loss``; the actor must be ``Linear``/``ReLU`` layers with
    a :class:`ScaledTanh` head and the critics ``Linear``/``ReLU`` layers reading
    ``[obs, action]`` (what :func:`make_td3` builds), with ``loss_function="l2"``.
    What it computes, exactly as the stock module does:

    - actor loss ``-mean(Q1(s, pi(s)))`` with the critic parameters detached;
    - critic loss ``sum_j mean((Q_j(s, a) - y)^2)`` with
      ``y = r + gamma * (1 - terminated) * min_j Q'_j(s', clip(pi'(s') + eps))`` and
      ``eps = clip(N(0, policy_noise), -noise_clip, noise_clip)`` drawn with
      ``torch.randn_like(action)`` like the stock module (same RNG stream).

    The two critics are evaluated together from the stock module's stacked
    parameters (``[2, out, in]``) with batched matmuls; the actor loss runs Q1 alone.
    ``actor_loss``/``value_loss`` accept a TensorDict like the stock ones;
    :meth:`actor_loss_from` and :meth:`value_loss_from` take plain tensors.

    Examples:
        >>> from torchrl.data import Bounded
        >>> parts = make_td3(3, Bounded(-1.0, 1.0, shape=(2,)), obs_key="observation", hidden=(8,))
        >>> obs = torch.zeros(4, 3)
        >>> parts.loss.actor_loss_from(obs).shape
        torch.Size([])
    """

    def __init__(self, actor_network, qvalue_network, **kwargs) -> None:
        if kwargs.get("loss_function", "smooth_l1") != "l2":
            raise ValueError("FastTD3Loss implements loss_function='l2' (Fujimoto's MSE) only")
        if kwargs.get("num_qvalue_nets", 2) != 2:
            raise ValueError("FastTD3Loss implements the twin critics of TD3 (num_qvalue_nets=2)")
        _check_plain_mlp(actor_network, tanh_head=True)
        _check_plain_mlp(qvalue_network, tanh_head=False)
        super().__init__(actor_network, qvalue_network, **kwargs)
        self._obs_key = actor_network.in_keys[0]
        if len(actor_network.in_keys) != 1 or list(qvalue_network.in_keys) != [
            self._obs_key,
            self.tensor_keys.action,
        ]:
            raise ValueError(
                "FastTD3Loss needs an actor reading one key and critics reading "
                f"[that key, action]; got {actor_network.in_keys} and {qvalue_network.in_keys}"
            )
        head = [m for m in actor_network.modules() if isinstance(m, ScaledTanh)][0]
        self._head_path = next(n for n, m in actor_network.named_modules() if m is head)
        self._actor_keys = _linear_keys(actor_network)
        self._q_keys = _linear_keys(qvalue_network)

    # bf16-mixed (TrainConfig.precision): the networks' forward passes under autocast in
    # this dtype; None: float32 throughout.
    autocast_dtype: torch.dtype | None = None

    def _amp(self, like: torch.Tensor):
        """The autocast region of a forward pass (none in float32)."""
        if self.autocast_dtype is None:
            return contextlib.nullcontext()
        return torch.autocast(like.device.type, dtype=self.autocast_dtype)

    # The parameter objects are those the optimizers and SoftUpdate update in place, so
    # the lists of them are built once (about 30 nested-key lookups per update otherwise);
    # moving the module (``_apply``: ``.to()``, ``.double()``...) rebuilds them.
    _param_cache: dict | None = None

    def _apply(self, *args, **kwargs):
        self._param_cache = None
        return super()._apply(*args, **kwargs)

    def _layers(self, params, keys) -> list[tuple[torch.Tensor, torch.Tensor]]:
        cache = self._param_cache if self._param_cache is not None else {}
        self._param_cache = cache
        hit = cache.get(id(params))
        if hit is None or hit[0] is not params:
            layers = [(params.get((*k, "weight")), params.get((*k, "bias"))) for k in keys]
            p = tuple(self._head_path.split("."))
            head = (
                (params.get((*p, "loc")), params.get((*p, "scale")))
                if keys is self._actor_keys
                else None
            )
            hit = cache[id(params)] = (params, layers, head)
        return hit[1]

    def _head(self, params) -> tuple[torch.Tensor, torch.Tensor]:
        self._layers(params, self._actor_keys)
        return self._param_cache[id(params)][2]

    @staticmethod
    def _actor_forward(obs, layers, loc, scale) -> torch.Tensor:
        x = obs
        for w, b in layers[:-1]:
            x = F.relu(F.linear(x, w, b))
        w, b = layers[-1]
        return torch.addcmul(loc, scale, torch.tanh(F.linear(x, w, b)))

    @staticmethod
    def _twin_forward(obs, action, layers) -> torch.Tensor:
        """Both critics at once: stacked weights ``[2, out, in]`` -> values ``[2, B]``."""
        x = torch.cat([obs, action], -1)
        w, b = layers[0]
        # first layer: one matmul against both critics' weights side by side
        n, out, inp = w.shape
        x = F.linear(x, w.reshape(n * out, inp), b.reshape(n * out))
        x = F.relu(x.reshape(*x.shape[:-1], n, out).transpose(0, 1))
        for w, b in layers[1:-1]:
            x = F.relu(torch.baddbmm(b.unsqueeze(1), x, w.transpose(1, 2)))
        w, b = layers[-1]
        return torch.baddbmm(b.unsqueeze(1), x, w.transpose(1, 2)).squeeze(-1)

    def actor_loss_from(self, obs: torch.Tensor) -> torch.Tensor:
        """Actor loss ``-mean(Q1(s, pi(s)))`` from a batch of observations ``[B, d]``.

        Args:
            obs: the policy input of the sampled transitions.
        """
        with self._amp(obs):
            actor = self._layers(self.actor_network_params, self._actor_keys)
            action = self._actor_forward(obs, actor, *self._head(self.actor_network_params))
            x = torch.cat([obs, action], -1)
            q = self._layers(self.qvalue_network_params, self._q_keys)
            for w, b in q[:-1]:
                x = F.relu(F.linear(x, w[0].detach(), b[0].detach()))
            w, b = q[-1]
            q1 = F.linear(x, w[0].detach(), b[0].detach())
        return -q1.float().mean()

    def value_loss_from(
        self,
        obs: torch.Tensor,
        action: torch.Tensor,
        reward: torch.Tensor,
        next_obs: torch.Tensor,
        terminated: torch.Tensor,
    ) -> torch.Tensor:
        """Twin-critic loss from plain tensors.

        Args:
            obs: ``[B, d]`` policy input at t.
            action: ``[B, a]`` action taken.
            reward: ``[B]`` or ``[B, 1]`` training reward.
            next_obs: ``[B, d]`` policy input at t+1.
            terminated: ``[B]`` or ``[B, 1]`` bool; truncation is not termination.
        """
        noise = (torch.randn_like(action) * self.policy_noise).clamp(
            -self.noise_clip, self.noise_clip
        )
        with torch.no_grad():
            with self._amp(obs):
                target_actor = self._layers(self.target_actor_network_params, self._actor_keys)
                next_action = self._actor_forward(
                    next_obs, target_actor, *self._head(self.target_actor_network_params)
                )
                next_action = (next_action + noise).clamp(self.min_action, self.max_action)
                target_q = self._layers(self.target_qvalue_network_params, self._q_keys)
                next_value = self._twin_forward(next_obs, next_action, target_q).min(0)[0]
            # the TD target in float32 (a no-op in fp32)
            next_value = next_value.float()
            not_terminated = (~terminated.reshape(-1)).to(next_value.dtype)
            target = reward.reshape(-1) + self.value_estimator.gamma * not_terminated * next_value
        with self._amp(obs):
            current = self._twin_forward(
                obs, action, self._layers(self.qvalue_network_params, self._q_keys)
            )
        return (current.float() - target).pow(2).mean(-1).sum()

    def actor_loss(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, dict]:
        return self.actor_loss_from(tensordict.get(self._obs_key)), {}

    def value_loss(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, dict]:
        next_td = tensordict.get("next")
        loss = self.value_loss_from(
            tensordict.get(self._obs_key),
            tensordict.get(self.tensor_keys.action),
            next_td.get(self.tensor_keys.reward),
            next_td.get(self._obs_key),
            next_td.get(self.tensor_keys.terminated),
        )
        return loss, {}

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        from tensordict import TensorDict

        loss_actor, _ = self.actor_loss(tensordict)
        loss_qvalue, _ = self.value_loss(tensordict)
        return TensorDict(loss_actor=loss_actor, loss_qvalue=loss_qvalue)


class FastGaussianNoise(AdditiveGaussianModule):
    """torchrl's ``AdditiveGaussianModule`` with the noise drawn and clamped on plain tensors.

    ``action + sigma * N(mean, std)``, clamped to the action box: what the stock
    ``_add_noise`` computes (``torch.normal(mean, std)``, then ``spec.project``), with
    the same draws from the same generator (``randn * std + mean``). The stock path
    runs ``Bounded.project`` (an ``is_in`` check before the clamp) and broadcasts
    ``mean``/``std`` on every env step; this one reads the bounds once. Exploration type handling, ``sigma`` annealing (``step()``) and the
    spec are the parent's. ``tests/test_objectives.py`` checks equality with the
    stock module.

    Examples:
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded
        >>> m = FastGaussianNoise(spec=Bounded(-1.0, 1.0, shape=(2,)), std=0.1)
        >>> m(TensorDict(action=torch.full((2,), 5.0))).get("action")
        tensor([1., 1.])
    """

    _bounds: tuple[torch.Tensor, torch.Tensor] | None = None

    def _add_noise(self, action: torch.Tensor) -> torch.Tensor:
        if not _versions.internals_tested():  # the parent's private hook changes
            return super()._add_noise(action)
        bounds = self._bounds
        if bounds is None:
            if self.spec is None:  # the parent's message
                return super()._add_noise(action)
            space = self.spec[self.action_key].space
            bounds = self._bounds = (space.low, space.high)
        noise = torch.randn_like(action).mul_(self.std).add_(self.mean)
        return torch.clamp(action + noise * self.sigma, *bounds)

    def noisy(self, action: torch.Tensor) -> torch.Tensor:
        """``action`` with the exploration noise added and clamped (what ``forward``
        writes under the exploration type ``RANDOM``), on a tensor."""
        return self._add_noise(action)


class FastExplorationPolicy(TensorDictSequential):
    """``TensorDictSequential(actor, noise)`` whose call runs on the tensors.

    The stock sequence, called once per env step by the collector, spends more on
    tensordict.nn's call handling (the dispatch and skip-existing wrappers of the
    sequence and of the actor, the key lookups and writes of each module) than on the
    actor's network. Called on a plain ``TensorDict`` alone, this one reads the actor's
    input, runs its network, adds :class:`FastGaussianNoise`'s noise when the exploration
    type is ``RANDOM`` (or unset), and writes the action: the same values, draws and
    entries. Any other call (keyword inputs, ``tensordict_out``, ``skip_existing``, an
    untested tensordict) is the stock sequence's. An actor of :func:`make_td3`'s
    architecture (``Linear``/``ReLU`` layers and a :class:`ScaledTanh` head) runs as the
    functional chain its modules compute (``F.linear``, ``torch.relu``, ``addcmul``: the
    same kernels without a module call per layer); any other actor is called. The
    parameters are read from the modules on every call, so weights loaded or copied into
    them are used at the next step.

    Args:
        actor: a ``TensorDictModule`` of one input key writing the action.
        noise: the :class:`FastGaussianNoise` on that action.

    Examples:
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded
        >>> actor = TensorDictModule(nn.Linear(3, 2), in_keys=["obs"], out_keys=["action"])
        >>> noise = FastGaussianNoise(spec=Bounded(-1.0, 1.0, shape=(2,)), std=0.1)
        >>> policy = FastExplorationPolicy(actor, noise)
        >>> policy(TensorDict(obs=torch.zeros(3)))["action"].shape
        torch.Size([2])
    """

    def __init__(self, actor: TensorDictModule, noise: FastGaussianNoise) -> None:
        if len(actor.in_keys) != 1 or list(actor.out_keys) != [noise.action_key]:
            raise ValueError(
                f"FastExplorationPolicy: the actor must read one key and write "
                f"{noise.action_key!r}, not {actor.in_keys} -> {actor.out_keys}"
            )
        super().__init__(actor, noise)
        try:  # the architecture make_td3 builds: computed as a chain of kernels
            _check_plain_mlp(actor.module, tanh_head=True)
            self._chain = (
                [m for m in actor.module.modules() if isinstance(m, nn.Linear)],
                next(m for m in actor.module.modules() if isinstance(m, ScaledTanh)),
            )
        except TypeError:
            self._chain = None

    def _act(self, actor: TensorDictModule, obs: torch.Tensor) -> torch.Tensor:
        if self._chain is None:
            return actor.module(obs)
        linears, head = self._chain
        x = obs
        for layer in linears[:-1]:
            x = torch.relu(F.linear(x, layer.weight, layer.bias))
        last = linears[-1]
        return torch.addcmul(head.loc, head.scale, torch.tanh(F.linear(x, last.weight, last.bias)))

    def forward(self, *args: Any, **kwargs: Any) -> TensorDictBase:
        if (
            len(args) != 1
            or kwargs
            or type(args[0]) is not TensorDict
            or skip_existing()
            or not _versions.internals_tested()
        ):
            return super().forward(*args, **kwargs)
        tensordict = args[0]
        actor, noise = self.module
        action = self._act(actor, tensordict.get(actor.in_keys[0]))
        mode = exploration_type()
        if mode is ExplorationType.RANDOM or mode is None:
            action = noise.noisy(action)
        tensordict.set(noise.action_key, action)
        return tensordict


class ForeachSoftUpdate(SoftUpdate):
    """torchrl's ``SoftUpdate`` with every target lerped in one ``torch._foreach_lerp_``.

    ``target <- target + tau * (source - target)`` for each parameter, exactly what
    the stock ``SoftUpdate.step`` computes parameter dict by parameter dict (which it
    runs on a torchrl other than the tested one: the pairs are read from its private
    parameter dicts, :func:`~lesr_torchrl.objectives._internals.soft_update_pairs`).

    Examples:
        >>> from torchrl.data import Bounded
        >>> parts = make_td3(3, Bounded(-1.0, 1.0, shape=(1,)), obs_key="observation", hidden=(4,))
        >>> isinstance(parts.target_updater, ForeachSoftUpdate)
        True
    """

    _pairs: tuple[list[torch.Tensor], list[torch.Tensor]] | None = None

    def step(self) -> None:
        if not self.initialized:
            raise RuntimeError("ForeachSoftUpdate must be initialized (init_()) before step()")
        if self._pairs is None:
            pairs = soft_update_pairs(self)
            if pairs is None:  # another torchrl: its own parameter dicts, its own step
                return super().step()
            self._pairs = pairs
        sources, targets = self._pairs
        torch._foreach_lerp_(targets, sources, 1 - self.eps)


@dataclass
class TD3Parts:
    """Everything one TD3 run trains with.

    Attributes:
        actor: the deterministic policy (evaluation), reads ``obs_key``, writes ``"action"``.
        exploration_policy: ``actor`` followed by Gaussian exploration noise (collection).
        qvalue: the critic network (one set of weights; the loss stacks two).
        loss: the stock ``TD3Loss`` or its :class:`FastTD3Loss` subclass.
        actor_optimizer: Adam over the actor parameters of ``loss``.
        critic_optimizer: Adam over both critics' parameters of ``loss``.
        target_updater: ``SoftUpdate`` (Polyak, ``tau``) of both target networks.
        policy_delay: actor and target updates happen every ``policy_delay`` critic updates.
        obs_key: the key the networks read.
    """

    actor: TensorDictModule
    exploration_policy: TensorDictSequential
    qvalue: TensorDictModule
    loss: TD3Loss
    actor_optimizer: torch.optim.Optimizer
    critic_optimizer: torch.optim.Optimizer
    target_updater: SoftUpdate
    policy_delay: int
    obs_key: str

    def update(self, batch: TensorDictBase, *, update_actor: bool) -> tuple[float, float]:
        """One TD3 update (Fujimoto's ``TD3.train``): critic, then every ``policy_delay``
        the actor and the targets. Returns ``(critic_loss, actor_loss)`` (nan when the
        actor was not updated).

        Args:
            batch: sampled transitions (``obs_key``, ``action``, ``("next", ...)``).
            update_actor: update the actor and the targets this time.
        """
        if isinstance(self.loss, FastTD3Loss):
            nxt = batch.get("next")
            return self.update_tensors(
                batch.get(self.obs_key),
                batch.get("action"),
                nxt.get("reward"),
                nxt.get(self.obs_key),
                nxt.get("terminated"),
                update_actor=update_actor,
            )
        q_loss, _ = self.loss.value_loss(batch)
        self._step(self.critic_optimizer, q_loss)
        a_value = float("nan")
        if update_actor:
            a_loss, _ = self.loss.actor_loss(batch)
            self._step(self.actor_optimizer, a_loss)
            self.target_updater.step()
            a_value = a_loss.item()
        return q_loss.item(), a_value

    def update_tensors(
        self,
        obs: torch.Tensor,
        action: torch.Tensor,
        reward: torch.Tensor,
        next_obs: torch.Tensor,
        terminated: torch.Tensor,
        *,
        update_actor: bool,
    ) -> tuple[float, float]:
        """:meth:`update` from plain tensors (needs ``loss="fast"``).

        Args:
            obs: ``[B, d]``; action: ``[B, a]``; reward: ``[B, 1]``; next_obs: ``[B, d]``;
                terminated: ``[B, 1]`` bool.
            update_actor: update the actor and the targets this time.
        """
        q_loss, a_loss = self.update_on_device(
            obs, action, reward, next_obs, terminated, update_actor=update_actor
        )
        return q_loss.item(), float("nan") if a_loss is None else a_loss.item()

    def update_on_device(
        self,
        obs: torch.Tensor,
        action: torch.Tensor,
        reward: torch.Tensor,
        next_obs: torch.Tensor,
        terminated: torch.Tensor,
        *,
        update_actor: bool,
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """:meth:`update_tensors` with the losses left where they are, as detached
        0-dim tensors (``None``: the actor was not updated): no host read, so an update
        on an accelerator does not wait for it."""
        loss = self.loss
        if not isinstance(loss, FastTD3Loss):
            raise TypeError("update_tensors needs the fast loss (make_td3(..., loss='fast'))")
        q_loss = loss.value_loss_from(obs, action, reward, next_obs, terminated)
        self._step(self.critic_optimizer, q_loss)
        a_loss = None
        if update_actor:
            a_loss = loss.actor_loss_from(obs)
            self._step(self.actor_optimizer, a_loss)
            self.target_updater.step()
            a_loss = a_loss.detach()
        return q_loss.detach(), a_loss

    @staticmethod
    def _step(optimizer: torch.optim.Optimizer, loss: torch.Tensor) -> None:
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()


def make_td3(
    obs_dim: int,
    action_spec,
    *,
    obs_key: str,
    hidden: tuple[int, ...] = (256, 256),
    actor_lr: float = 3e-4,
    critic_lr: float = 3e-4,
    gamma: float = 0.99,
    tau: float = 0.005,
    policy_noise: float = 0.2,
    noise_clip: float = 0.5,
    expl_noise: float = 0.1,
    policy_delay: int = 2,
    loss: Literal["fast", "stock"] = "fast",
) -> TD3Parts:
    """Build TD3 as in Fujimoto's reference implementation, on torchrl's stock modules.

    The defaults are the reference's (sfujim/TD3 ``main.py`` and ``TD3.py``); the noise
    scales, like the reference's, are multiplied by ``max_action`` (the half-width of
    the action box).

    Args:
        obs_dim: size of the network input read from ``obs_key``.
        action_spec: the env's Bounded action spec.
        obs_key: the key the actor and critics read (``policy_key(mode)``).
        hidden: hidden layer sizes of actor and critics (TD3.py: 256-256 ReLU).
        actor_lr: Adam learning rate of the actor (TD3.py: 3e-4).
        critic_lr: Adam learning rate of the critics (TD3.py: 3e-4).
        gamma: discount (main.py ``--discount`` 0.99).
        tau: Polyak coefficient of the target update (main.py ``--tau`` 0.005).
        policy_noise: std of the target policy smoothing noise (main.py 0.2).
        noise_clip: clip of the target policy noise (main.py 0.5).
        expl_noise: std of the Gaussian exploration noise (main.py 0.1).
        policy_delay: critic updates per actor update (main.py ``--policy_freq`` 2).
        loss: ``"fast"`` (:class:`FastTD3Loss`, same values) or ``"stock"`` (``TD3Loss``).

    Examples:
        >>> from torchrl.data import Bounded
        >>> parts = make_td3(17, Bounded(-1.0, 1.0, shape=(6,)), obs_key="observation")
        >>> type(parts.loss).__name__
        'FastTD3Loss'
    """
    if loss not in ("fast", "stock"):
        raise ValueError(f"loss must be 'fast' or 'stock', got {loss!r}")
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
    spec = (
        action_spec["action"]
        if "action" in getattr(action_spec, "keys", lambda: ())()
        else action_spec
    )
    # loss="stock" keeps every piece stock, the exploration module included
    noise_cls = FastGaussianNoise if loss == "fast" else AdditiveGaussianModule
    noise = noise_cls(
        spec=spec,
        sigma_init=1.0,
        sigma_end=1.0,
        std=expl_noise * max_action,
        action_key="action",
    )
    policy_cls = FastExplorationPolicy if loss == "fast" else TensorDictSequential
    exploration_policy = policy_cls(actor, noise)
    loss_cls = FastTD3Loss if loss == "fast" else TD3Loss
    loss_module = loss_cls(
        actor,
        qvalue,
        bounds=(low, high),
        num_qvalue_nets=2,
        policy_noise=policy_noise * max_action,
        noise_clip=noise_clip * max_action,
        loss_function="l2",  # TD3.py: F.mse_loss for each critic
        delay_actor=True,
        delay_qvalue=True,
    )
    loss_module.make_value_estimator(gamma=gamma)
    # the fast path also takes Adam's fused kernel and one foreach Polyak update: the
    # same arithmetic in fewer kernel calls (tests/test_objectives.py checks both)
    fused = {"fused": True} if loss == "fast" else {}
    actor_optimizer = torch.optim.Adam(
        _trainable(loss_module.actor_network_params), lr=actor_lr, **fused
    )
    critic_optimizer = torch.optim.Adam(
        _trainable(loss_module.qvalue_network_params), lr=critic_lr, **fused
    )
    updater_cls = ForeachSoftUpdate if loss == "fast" else SoftUpdate
    return TD3Parts(
        actor=actor,
        exploration_policy=exploration_policy,
        qvalue=qvalue,
        loss=loss_module,
        actor_optimizer=actor_optimizer,
        critic_optimizer=critic_optimizer,
        target_updater=updater_cls(loss_module, tau=tau),
        policy_delay=policy_delay,
        obs_key=obs_key,
    )


def _trainable(params) -> list[torch.Tensor]:
    """The parameters (not the buffers such as the tanh head's bounds) of a params dict."""
    return [p for p in params.values(True, True) if p.requires_grad]


class TD3Learner(Learner):
    """TD3 behind the training loop's interface: collects with the exploration noise,
    updates its actor every ``policy_delay`` updates (Fujimoto's ``total_it %
    policy_freq == 0``), samples plain tensors for its fast loss."""

    @property
    def collect_policy(self) -> Any:
        return self.parts.exploration_policy

    def sampler(self, rb, batch_size: int) -> Callable[[], Any]:
        """Plain tensors for the fast loss (read from the buffer's storage directly,
        :class:`~lesr_torchrl.objectives.parts.DirectSampler`), ``rb.sample()`` else."""
        fast = isinstance(self.parts.loss, FastTD3Loss)
        if fast and _versions.internals_tested():  # it reads the storage's private tensors
            return DirectSampler(rb, batch_size, self.parts.obs_key)
        return rb.sample

    def learn(self, sample: Any, update: int) -> tuple[Any, Any, bool]:
        actor = update % self.parts.policy_delay == 0
        if isinstance(sample, tuple):  # the fast path: losses stay on the device
            q, a = self.parts.update_on_device(*sample, update_actor=actor)
            return q, float("nan") if a is None else a, actor
        q, a = self.parts.update(sample, update_actor=actor)
        return q, a, actor

    def configure_precision(self) -> None:
        if self.precision == "fp32":
            return
        if not isinstance(self.parts.loss, FastTD3Loss):
            raise ValueError(f"precision {self.precision!r} needs loss='fast'")
        self.parts.loss.autocast_dtype = torch.bfloat16


def build(obs_dim: int, action_spec, *, obs_key: str, config, options) -> TD3Learner:
    """The registry's builder of ``td3`` (see :mod:`lesr_torchrl.algorithms.td3`)."""
    parts = make_td3(
        obs_dim,
        action_spec,
        obs_key=obs_key,
        hidden=config.hidden,
        actor_lr=config.lr,
        critic_lr=config.lr,
        gamma=config.gamma,
        tau=config.tau,
        policy_noise=options.policy_noise,
        noise_clip=options.noise_clip,
        expl_noise=options.expl_noise,
        policy_delay=options.policy_delay,
        loss=options.loss,
    )
    return TD3Learner(config.algo, parts, on_policy=False)

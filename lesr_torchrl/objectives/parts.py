"""The interface the training loop drives, for any registered algorithm: :class:`Learner`.

The training loop needs the same few things of every algorithm: the policy to collect
with, the deterministic one to evaluate, whether it learns off or on policy, how to
draw a minibatch from the replay buffer and how to learn from it, and any transform
the env needs for the algorithm. :class:`Learner` is that interface, with the common
answers; each algorithm's module (:mod:`lesr_torchrl.objectives.td3`, ``sac``, ``ppo``,
``ddpg``, ``crossq``, ``redq``) subclasses it where it differs, and the registry
(:mod:`lesr_torchrl.algorithms`) says which builder makes which, so the loop has no
per-algorithm branch. :func:`make_learner` builds one from a TrainConfig,
:func:`make_parts` from keywords.
"""

from __future__ import annotations

import copy
import dataclasses
import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch

__all__ = ["DirectSampler", "Learner", "make_learner", "make_parts"]

_log = logging.getLogger(__name__)


@dataclass
class Learner:
    """An algorithm's parts behind the interface the training loop uses.

    Subclasses override what their algorithm does differently; the defaults are an
    off-policy learner whose collecting policy is its actor and which samples with
    ``rb.sample()``.

    Attributes:
        algo: the registered name.
        parts: what the algorithm's builder returned (networks, loss, optimizers).
        on_policy: learns from each collected batch (PPO) instead of a buffer.
        device: where its tensors are (set by :func:`make_learner`).
        precision: ``TrainConfig.precision`` (set by :func:`make_learner`).
    """

    algo: str
    parts: Any
    on_policy: bool

    # Set by make_learner (class defaults: a learner built by hand is on the CPU in fp32).
    device = torch.device("cpu")
    precision = "fp32"
    _make_copy = None  # () -> the same learner built on the CPU (make_learner)

    def acting_policy(self):
        """The policies the env acts with (:class:`~lesr_torchrl.objectives.placement.
        ActingPolicy`): this learner's own on the CPU, a CPU copy refreshed by
        ``sync()`` when it trains on another device."""
        from lesr_torchrl.objectives.placement import ActingPolicy

        return ActingPolicy(self, self._make_copy)

    @property
    def actor(self) -> Any:
        """The policy evaluations run (deterministic under
        ``ExplorationType.DETERMINISTIC``)."""
        return self.parts.actor

    @property
    def collect_policy(self) -> Any:
        """The policy the collector runs (by default the actor: a stochastic one)."""
        return self.parts.actor

    @property
    def obs_key(self) -> str:
        return self.parts.obs_key

    def sampler(self, rb, batch_size: int) -> Callable[[], Any]:
        """Draws one minibatch from ``rb`` (by default ``rb.sample``)."""
        return rb.sample

    def learn(self, sample: Any, update: int) -> tuple[Any, Any, bool]:
        """Update ``update`` (counted from 1) of an off-policy learner on ``sample``.

        Returns:
            ``(critic_loss, actor_loss, actor_updated)``; each loss a float or a 0-dim
            tensor (left on the device: the loop reads a batch's losses in one transfer).
        """
        raise NotImplementedError(f"{self.algo} learns on policy: use learn_batch")

    def learn_batch(self, batch, *, lr: float | None = None) -> tuple[float, float]:
        """An on-policy update on one collected batch (``lr``: this batch's learning rate)."""
        raise NotImplementedError(f"{self.algo} learns off policy: use learn")

    def batch_lr(self, progress: float) -> float | None:
        """The learning rate of the on-policy batch that starts at ``progress`` (the
        share of the run's steps done); ``None``: unchanged."""
        return None

    def stateful(self) -> dict[str, torch.nn.Module | torch.optim.Optimizer]:
        """The parts with a state: every module and optimizer, by field name (what
        :meth:`state_dict` saves and ``TrainConfig.device`` places)."""
        values = {f.name: getattr(self.parts, f.name) for f in dataclasses.fields(self.parts)}
        return {
            name: value
            for name, value in values.items()
            if isinstance(value, torch.nn.Module | torch.optim.Optimizer)
        }

    def state_dict(self) -> dict[str, Any]:
        """Every network's and optimizer's state (targets, exploration noise, SAC's
        temperature, PPO's state normaliser included), by the parts' field names."""
        return {name: part.state_dict() for name, part in self.stateful().items()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict` output into these parts (in place: the optimizers
        keep updating the same parameters).

        Raises:
            ValueError: ``state`` is of other parts (another algorithm or network).
        """
        mine = self.stateful()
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
        (stacked critics: the first; PPO: the state-value network); nan (logged) when
        it cannot be computed."""
        import traceback

        from lesr_torchrl.monitor import spectral_norm_bound

        loss = self.parts.loss
        try:
            if hasattr(loss, "qvalue_network_params"):
                module = copy.deepcopy(loss.qvalue_network)
                loss.qvalue_network_params.detach()[0].to_module(module)
            elif hasattr(loss, "value_network_params"):  # DDPG's one critic
                module = copy.deepcopy(loss.value_network)
                loss.value_network_params.detach().to_module(module)
            else:
                module = self.parts.critic
            return float(spectral_norm_bound(module))
        except Exception:
            _log.warning("no spectral norm bound:\n%s", traceback.format_exc())
            return float("nan")

    def env_transform(self, action_spec) -> Any | None:
        """A transform the env needs for this algorithm (by default none)."""
        return None

    def configure_precision(self) -> None:
        """Apply :attr:`precision` to the parts (called by :func:`make_learner`); an
        algorithm registered with ``precisions=("fp32", "bf16-mixed")`` overrides it."""
        if self.precision != "fp32":
            raise ValueError(f"{self.algo} trains in fp32 only, not {self.precision!r}")


def make_learner(
    config, obs_dim: int, action_spec, *, obs_key: str, acting_copy: bool | None = None
) -> Learner:
    """The learner of ``config.algo`` (a resolved TrainConfig), built by its registry entry
    on ``config.device`` in ``config.precision``.

    On a device other than the CPU the builder runs under ``torch.device(device)`` with
    the action spec moved there, so every network, loss buffer, target and optimizer
    state is created on the device (nothing is moved after the optimizers hold their
    parameters); a tensor the builder still leaves elsewhere is refused, named. The
    builder runs a second time on the CPU, with the random generators forked, for the
    policy the env acts with (:meth:`Learner.acting_policy`).

    Args:
        config: a resolved :class:`~lesr_torchrl.train_config.TrainConfig`.
        obs_dim: the network input size.
        action_spec: the env's action spec (on the CPU).
        obs_key: the key the networks read.
        acting_copy: act with a CPU copy refreshed once per batch (``None``: when the
            learner is on another device than the CPU; ``True`` on the CPU too, where
            it acts as the learner itself would: the tests' check of the refresh).

    Raises:
        ValueError: the device is absent, or lacks bfloat16 for ``bf16-mixed``.
        TypeError: the builder returned something else than a :class:`Learner`, or
            left a tensor off the device.

    Examples:
        >>> from torchrl.data import Bounded
        >>> from lesr_torchrl.train_config import TrainConfig
        >>> cfg = TrainConfig(algo="sac", hidden=(8,), lr=3e-4)
        >>> learner = make_learner(cfg, 3, Bounded(-1.0, 1.0, (2,)), obs_key="obs")
        >>> learner.on_policy, learner.collect_policy is learner.actor
        (False, True)
    """
    from lesr_torchrl.devices import check_hardware
    from lesr_torchrl.objectives.placement import misplaced

    device = check_hardware(getattr(config, "device", "cpu"), getattr(config, "precision", "fp32"))
    if device.type == "cpu":
        learner = _build(config, obs_dim, action_spec, obs_key)
    else:
        if device.type == "cuda" and device.index is None:
            device = torch.device("cuda", torch.cuda.current_device())
        with torch.device(device):
            learner = _build(config, obs_dim, action_spec.to(device), obs_key)
    if acting_copy or (acting_copy is None and device.type != "cpu"):

        def make_copy() -> Learner:
            with torch.random.fork_rng(devices=[]):
                return _build(config, obs_dim, action_spec, obs_key)

        learner._make_copy = make_copy
    learner.device = device
    learner.precision = getattr(config, "precision", "fp32")
    learner.configure_precision()
    off = misplaced(learner, device)
    if off:
        raise TypeError(
            f"the builder of algo {config.algo!r} left {len(off)} tensor(s) off {device}: "
            f"{', '.join(off[:3])}; create them on the default device (the builder runs "
            "under torch.device(device)) or from the action spec it is given"
        )
    return learner


def _build(config, obs_dim: int, action_spec, obs_key: str) -> Learner:
    from lesr_torchrl.algorithms import get_algorithm

    alg = get_algorithm(config.algo)
    learner = alg.build(
        obs_dim, action_spec, obs_key=obs_key, config=config, options=alg.options_for(config)
    )
    if not isinstance(learner, Learner):
        raise TypeError(
            f"the builder of algo {config.algo!r} returned {type(learner).__name__}, "
            "not a lesr_torchrl.objectives.Learner"
        )
    return learner


def make_parts(
    algo: str,
    obs_dim: int,
    action_spec,
    *,
    obs_key: str,
    hidden: tuple[int, ...],
    lr: float,
    gamma: float,
    **hyperparameters: Any,
) -> Learner:
    """The networks, loss and update of ``algo``, behind one interface.

    Args:
        algo: a registered algorithm (``"td3"``, ``"sac"``, ``"ppo"``, ``"ddpg"``,
            ``"crossq"``, ``"redq"``, or one of yours).
        obs_dim: the network input size.
        action_spec: the env's Bounded action spec.
        obs_key: the key the networks read.
        hidden: hidden layer sizes.
        lr: Adam learning rate of every network.
        gamma: discount.
        **hyperparameters: any other :class:`~lesr_torchrl.train.TrainConfig` field
            (``tau``, ``policy_noise``, ``loss``, ``gae_lambda``, ...) or an option of
            the algorithm (set as ``algo_options``).

    Examples:
        >>> from torchrl.data import Bounded
        >>> spec = Bounded(-1.0, 1.0, (2,))
        >>> learner = make_parts("sac", 3, spec, obs_key="obs", hidden=(8,), lr=3e-4, gamma=0.99)
        >>> learner.on_policy, learner.collect_policy is learner.actor
        (False, True)
    """
    from lesr_torchrl.train_config import TrainConfig

    fields = {f.name for f in dataclasses.fields(TrainConfig)}
    given = {k: v for k, v in hyperparameters.items() if k in fields}
    options = {k: v for k, v in hyperparameters.items() if k not in fields}
    config = TrainConfig(
        algo=algo, hidden=tuple(hidden), lr=lr, gamma=gamma, algo_options=options, **given
    )
    return make_learner(config, obs_dim, action_spec, obs_key=obs_key)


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
            from lesr_torchrl.objectives._internals import storage_tensordict

            data = storage_tensordict(self.rb.storage)  # preallocated by the first extend
            if data is None:
                raise RuntimeError(
                    "DirectSampler reads the replay buffer's storage after its first "
                    "extend, on the tested torchrl only; sample with rb.sample() otherwise"
                )
            k = self.key
            keys = [k, "action", ("next", "reward"), ("next", k), ("next", "terminated")]
            self._tensors = [data.get(key) for key in keys]
        idx = torch.randint(0, len(self.rb), (self.batch_size,), device=self._tensors[0].device)
        return tuple(t[idx] for t in self._tensors)

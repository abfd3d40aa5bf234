"""Lipschitz constants of the reward with respect to the state: per dimension over
trajectories (the paper's feedback, Eq. 2-3), of a whole dataset (Definition 1), and the
spectral-norm bound of a critic. The monitor is a torchrl trainer hook: its
:meth:`~LipschitzMonitor.stats` are flat scalars any torchrl logger records. The
estimators it calls live in :mod:`lesr_torchrl.monitor._estimators` and are importable
from here.
"""

from __future__ import annotations

import logging
import math
import re
from collections.abc import Sequence
from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.trainers import TrainerHookBase

from lesr_torchrl.choices import LIPSCHITZ_MODES  # declared once
from lesr_torchrl.monitor._estimators import (
    DEFAULT_EPS,
    DEFAULT_TAU,
    dataset_lipschitz,
    discounted_returns,
    spectral_norm_bound,
    trajectory_lipschitz,
)

__all__ = [
    "DEFAULT_EPS",
    "DEFAULT_TAU",
    "LipschitzMonitor",
    "dataset_lipschitz",
    "discounted_returns",
    "spectral_norm_bound",
    "trajectory_lipschitz",
]

logger = logging.getLogger(__name__)

# Unfinished trajectories kept at most (live ones: one per sub-env of every worker).
_MAX_PENDING = 4096

# Names stats() writes under "lipschitz/" itself: no state key may take them.
_RESERVED = frozenset({"max", "mean", "n_trajectories", "spectral_norm"})
_UNSAFE = re.compile(r"[^A-Za-z0-9_.-]+")


def _label(name: Any) -> str:
    """A logger-safe name: a nested key joined by ``"."``, other characters as ``_``."""
    text = ".".join(map(str, name)) if isinstance(name, tuple) else str(name)
    return _UNSAFE.sub("_", text).strip("_")


class LipschitzMonitor(TrainerHookBase):
    """Per-dimension Lipschitz constants of the reward w.r.t. the joint state, on a collector.

    Attached with :meth:`attach` to torchrl's ``Collector``, ``MultiSyncCollector`` or
    ``MultiAsyncCollector``, registered on a torchrl ``Trainer`` with :meth:`register`
    (a ``TrainerHookBase``: it reads each collected batch and logs :meth:`stats` through
    the trainer's logger), or fed by hand with :meth:`update`; each collected batch is
    split into trajectories by episode boundaries (``done`` or ``truncated`` under
    ``"next"``, and changes of ``("collector", "traj_ids")`` when present). A
    trajectory cut by the end of a batch is kept and completed by the next batch that
    continues it: found by its trajectory id (unique across a multi-process
    collector's workers, so batches of several workers may arrive in any order), or by
    its sub-env row when the batch has no ids; only complete trajectories count. Batches of a collector with
    ``split_trajs=True`` (padded, ``("collector", "mask")``) are read row by row; there
    a trajectory counts only when it ends inside the batch. Each one gives
    ``C_T = trajectory_lipschitz(s_c, r)`` and the running value is soft-updated,
    ``C <- tau * C + (1 - tau) * C_T`` (the first trajectory initializes ``C``).

    The joint state ``s_c`` is the concatenation of ``state_keys`` read at the root of
    the batch (the state ``s_t`` in which the action was taken), paired with the
    reward of that transition (``("next", reward_key)``). Missing keys are skipped
    (the baseline has no ``"lesr_features"``).

    Modes:
        - ``"reward"``: the extrinsic reward (paper Eq. 2).
        - ``"return"``: the discounted return from each step (``gamma``), for sparse or
          discontinuous rewards (LESR(DR)).
        - ``"spectral"``: the product of the spectral norms of ``critic``'s weight
          matrices (LESR(SN)), computed when :meth:`summary` is called and reported
          under ``"spectral_norm"``; the per-dimension values are still tracked
          against the reward, for the report. The critic may be set later
          (``monitor.critic = q_net``).

    Args:
        state_keys: keys concatenated into ``s_c``, source state first.
        reward_key: the reward under ``"next"`` (default: the extrinsic part).
        mode: ``"reward"``, ``"return"`` or ``"spectral"``.
        gamma: discount for mode ``"return"``.
        tau: soft-update weight of the running value (:data:`DEFAULT_TAU`).
        eps: added to each gap (:data:`DEFAULT_EPS`).
        critic: the Q-network whose bound :meth:`summary` reports (any mode).
        names: names of the source dims (or of every dim); extra dims are named
            ``"feature_<i>"``. Default ``"s_<i>"``; pass ``[d.name for d in task.dims]``.

    Examples:
        >>> monitor = LipschitzMonitor(names=["x", "v"])
        >>> monitor.attach(collector)  # doctest: +SKIP
        >>> for batch in collector:  # doctest: +SKIP
        ...     ...
        >>> monitor.summary()["names"]  # doctest: +SKIP
        ['x', 'v', 'feature_0']
        >>> monitor.stats()["lipschitz/n_trajectories"]
        0.0
    """

    def __init__(
        self,
        state_keys: Sequence[str] = ("source_state", "lesr_features"),
        reward_key: str = "extrinsic_reward",
        *,
        mode: str = "reward",
        gamma: float = 0.99,
        tau: float = DEFAULT_TAU,
        eps: float = DEFAULT_EPS,
        critic: torch.nn.Module | None = None,
        names: Sequence[str] | None = None,
    ):
        if mode not in LIPSCHITZ_MODES:
            raise ValueError(f"mode must be one of {', '.join(LIPSCHITZ_MODES)}, got {mode!r}")
        if not 0.0 <= tau <= 1.0:
            raise ValueError(f"tau must be in [0, 1], got {tau}")
        reserved = [key for key in state_keys if _label(key) in _RESERVED]
        if reserved:
            raise ValueError(
                f"state key {reserved[0]!r} is a name stats() reserves "
                f"({', '.join(sorted(_RESERVED))}); rename that key in the env"
            )
        self.state_keys = tuple(state_keys)
        self.reward_key = reward_key
        self.mode = mode
        self.gamma = float(gamma)
        self.tau = float(tau)
        self.eps = float(eps)
        self.critic = critic
        self.names = None if names is None else list(names)
        self.values: torch.Tensor | None = None
        self.n_trajectories = 0
        self.source_dim = 0
        # Unfinished trajectories: ("traj", id) or ("row", sub-env row) -> their rows.
        self._pending: dict[tuple[str, int], dict[str, torch.Tensor]] = {}
        self._key_sizes: dict[str, int] = {}
        # The trainer's twin Q-networks when register() took them (mode "spectral").
        self._trainer_critic: tuple[torch.nn.Module, TensorDictBase] | None = None

    def attach(self, collector: Any) -> LipschitzMonitor:
        """Reads every batch the collector yields, in this process.

        A ``torchrl.collectors.Collector`` gets :meth:`update` as its
        ``post_collect_hook`` (an existing hook keeps running, before this one). A
        ``MultiSyncCollector`` or ``MultiAsyncCollector`` runs its hook in each worker
        process, where this monitor's values would never come back, so there the
        collector's iteration is wrapped instead: each batch is read in this process as
        it is yielded.

        Args:
            collector: a ``Collector``, ``MultiSyncCollector`` or ``MultiAsyncCollector``
                (an ``AsyncCollector`` is a one-worker ``MultiAsyncCollector``).

        Raises:
            TypeError: another kind of collector; call :meth:`update` on each batch.
            ValueError: the collector writes into a replay buffer and yields no batch.

        Examples:
            >>> from torchrl.collectors import Collector
            >>> from lesr_torchrl.transforms import make_env
            >>> env = make_env("Swimmer-v5", mode="baseline", seed=0)
            >>> collector = Collector(env, None, frames_per_batch=500, total_frames=2000)
            >>> monitor = LipschitzMonitor().attach(collector)
            >>> for batch in collector:
            ...     pass
            >>> monitor.summary()["n_trajectories"]  # Swimmer's episodes: 1000 steps
            2
        """
        from torchrl.collectors import Collector, MultiCollector

        if isinstance(collector, MultiCollector):
            if getattr(collector, "replay_buffer", None) is not None:
                raise ValueError(
                    "LipschitzMonitor.attach: this collector writes into its replay "
                    "buffer and yields no batch to read; collect without replay_buffer= "
                    "or call monitor.update(batch) on the batches you have"
                )
            iterator = collector.iterator

            def read_then_yield():
                for batch in iterator():
                    if batch is not None:
                        self.update(batch)
                    yield batch

            # BaseCollector.__iter__ calls self.iterator(): the instance attribute wins.
            collector.iterator = read_then_yield
            return self
        if not isinstance(collector, Collector):
            raise TypeError(
                f"LipschitzMonitor.attach works with torchrl's Collector, "
                f"MultiSyncCollector and MultiAsyncCollector, not "
                f"{type(collector).__name__}; call monitor.update(batch) on each batch"
            )
        previous = collector.post_collect_hook
        if previous is None:
            collector.post_collect_hook = self.update
        else:

            def hook(batch: TensorDictBase) -> None:
                previous(batch)
                self.update(batch)

            collector.post_collect_hook = hook
        return self

    def update(self, batch: TensorDictBase) -> int:
        """Adds the complete trajectories of one collected batch; returns how many.

        Args:
            batch: ``[T]`` or ``[*env_batch, T]`` (time last, as collectors give it).
        """
        states, rewards, ends, traj, mask = self._read(batch)
        added = 0
        for env in range(states.shape[0]):
            rows = (states[env], rewards[env], ends[env], traj[env])
            if mask is not None:  # split_trajs=True: padded rows, one trajectory each
                rows = tuple(value[mask[env]] for value in rows)
                if rows[0].shape[0] == 0:
                    continue
            added += self._consume(env, *rows)
        return added

    def _read(self, batch: TensorDictBase):
        parts = []
        for key in self.state_keys:
            value = batch.get(key, None)
            if value is None:
                continue
            self._key_sizes[key] = value.shape[-1]
            parts.append(value.to(torch.float64))
        if not parts:
            raise KeyError(
                f"LipschitzMonitor: none of {self.state_keys} is in the batch (keys: "
                f"{list(batch.keys())}); pass the state keys the env writes"
            )
        if not self.source_dim:
            self.source_dim = parts[0].shape[-1]
        states = torch.cat(parts, -1)
        lead = batch.batch_size
        rewards = batch.get(("next", self.reward_key)).to(torch.float64).reshape(*lead)
        ends = batch.get(("next", "done")).reshape(*lead).clone()
        truncated = batch.get(("next", "truncated"), None)
        if truncated is not None:
            ends |= truncated.reshape(*lead)
        traj = batch.get(("collector", "traj_ids"), None)
        traj = torch.full(lead, -1, dtype=torch.long) if traj is None else traj.reshape(*lead)
        mask = batch.get(("collector", "mask"), None)
        d = states.shape[-1]
        # Time is the last batch dim; every leading dim is a sub-env.
        return (
            states.reshape(-1, lead[-1], d),
            rewards.reshape(-1, lead[-1]),
            ends.reshape(-1, lead[-1]),
            traj.reshape(-1, lead[-1]),
            None if mask is None else mask.reshape(-1, lead[-1]),
        )

    def _consume(self, env, states, rewards, ends, traj) -> int:
        first = int(traj[0])
        pending = self._pending.pop(("traj", first) if first >= 0 else ("row", env), None)
        if pending is not None:
            states = torch.cat((pending["states"], states))
            rewards = torch.cat((pending["rewards"], rewards))
            ends = torch.cat((pending["ends"], ends))
            traj = torch.cat((pending["traj"], traj))
        # A trajectory ends at a done step, or where the trajectory id changes.
        cut = ends.clone()
        cut[:-1] |= (traj[1:] != traj[:-1]) & (traj[:-1] >= 0)
        stops = torch.nonzero(cut).reshape(-1).tolist()
        start, added = 0, 0
        for stop in stops:
            # An id change without done/truncated is a trajectory the collector cut.
            if ends[stop]:
                self._add(states[start : stop + 1], rewards[start : stop + 1])
                added += 1
            start = stop + 1
        if start < states.shape[0]:
            last = int(traj[-1])
            self._pending[("traj", last) if last >= 0 else ("row", env)] = {
                "states": states[start:],
                "rewards": rewards[start:],
                "ends": ends[start:],
                "traj": traj[start:],
            }
            # A trajectory the collector cut (a reset without done) never continues;
            # drop the oldest beyond a bound far above the live ones (one per sub-env).
            while len(self._pending) > _MAX_PENDING:
                del self._pending[next(iter(self._pending))]
        return added

    def _add(self, states: torch.Tensor, rewards: torch.Tensor) -> None:
        target = rewards if self.mode != "return" else discounted_returns(rewards, self.gamma)
        c_t = trajectory_lipschitz(states, target, eps=self.eps)
        if self.values is None or self.values.shape != c_t.shape:
            if self.values is not None:
                logger.warning("state size changed from %d to %d dims", len(self.values), len(c_t))
            self.values = c_t
        else:
            self.values = self.tau * self.values + (1.0 - self.tau) * c_t
        self.n_trajectories += 1

    def spectral_norm(self) -> float:
        """The critic's spectral-norm bound (``nan`` without a critic).

        The critic is ``critic`` when one was given, else the first Q-network of the
        trainer's loss that :meth:`register` took in mode ``"spectral"``.
        """
        if self.critic is not None:
            return spectral_norm_bound(self.critic)
        if self._trainer_critic is None:
            return float("nan")
        network, params = self._trainer_critic
        # The loss keeps the trained weights apart from the module, one set per Q-network.
        first = params[0] if params.batch_dims else params
        with first.to_module(network):
            return spectral_norm_bound(network)

    def _has_critic(self) -> bool:
        return self.critic is not None or self._trainer_critic is not None

    def dim_names(self) -> list[str]:
        """Names of the dims of ``s_c``: the source dims, then ``"feature_<i>"``."""
        total = 0 if self.values is None else int(self.values.shape[0])
        d = self.source_dim or total
        source = list(self.names[:d]) if self.names else []
        source += [f"s_{i}" for i in range(len(source), d)]
        if self.names and len(self.names) == total:
            return list(self.names)
        return source + [f"feature_{i}" for i in range(total - d)]

    def summary(self) -> dict[str, Any]:
        """The plain summary the feedback prompt reads.

        Returns:
            The dict ``{"values", "names", "source_dim", "mode", "n_trajectories",
            "spectral_norm", "tau", "eps", "gamma"}`` (``values`` and ``names`` lists
            of the constants and their dims' names); ``values`` is empty before the
            first complete trajectory; ``spectral_norm`` is ``nan`` without a critic.
        """
        values = [] if self.values is None else [float(v) for v in self.values]
        return {
            "values": values,
            "names": self.dim_names() if values else [],
            "source_dim": self.source_dim,
            "mode": self.mode,
            "n_trajectories": self.n_trajectories,
            "spectral_norm": self.spectral_norm(),
            "tau": self.tau,
            "eps": self.eps,
            "gamma": self.gamma,
        }

    def stats(self) -> dict[str, float]:
        """The constants as flat scalars, named for a logger (``logger.log_metrics``).

        One value per dimension of ``s_c``, ``"lipschitz/<state key>/<dim>"``: the
        source dims by their names (``names``) or their index, the other keys' dims by
        their index within the key (``"lipschitz/lesr_features/0"``); per state key the
        largest and the mean constant, ``"lipschitz/max/<state key>"`` and
        ``"lipschitz/mean/<state key>"``; ``"lipschitz/n_trajectories"``; and, when the
        monitor has a critic, its bound ``"lipschitz/spectral_norm"``. Names hold only
        letters, digits, ``_``, ``.`` and ``-`` between the slashes (CSV files,
        TensorBoard tags and wandb keys alike). Before the first complete trajectory
        only the count (and the bound) is there.

        Returns:
            ``{name: float}``, the same numbers as :meth:`summary`, dimension for
            dimension in the order of ``summary()["values"]``.

        Examples:
            >>> from tensordict import TensorDict
            >>> monitor = LipschitzMonitor(names=["x", "v"], eps=0.0)
            >>> batch = TensorDict(
            ...     {
            ...         "source_state": torch.tensor([[0.0, 0.0], [1.0, 2.0], [3.0, 3.0]]),
            ...         "lesr_features": torch.tensor([[0.0], [1.0], [2.0]]),
            ...         "next": {
            ...             "extrinsic_reward": torch.tensor([[0.0], [2.0], [3.0]]),
            ...             "done": torch.tensor([[False], [False], [True]]),
            ...         },
            ...     },
            ...     batch_size=[3],
            ... )
            >>> monitor.update(batch)
            1
            >>> monitor.stats()
            {'lipschitz/n_trajectories': 1.0, 'lipschitz/source_state/x': 2.0, 'lipschitz/source_state/v': 1.0, 'lipschitz/max/source_state': 2.0, 'lipschitz/mean/source_state': 1.5, 'lipschitz/lesr_features/0': 2.0, 'lipschitz/max/lesr_features': 2.0, 'lipschitz/mean/lesr_features': 2.0}
        """
        out = {"lipschitz/n_trajectories": float(self.n_trajectories)}
        if self.values is not None:
            values = [float(v) for v in self.values]
            start = 0
            for key, labels in self._dim_labels(len(values)):
                part = values[start : start + len(labels)]
                start += len(labels)
                for label, value in zip(labels, part, strict=True):
                    out[f"lipschitz/{key}/{label}"] = value
                out[f"lipschitz/max/{key}"] = max(part)
                out[f"lipschitz/mean/{key}"] = math.fsum(part) / len(part)
        if self._has_critic():
            out["lipschitz/spectral_norm"] = self.spectral_norm()
        return out

    def _dim_labels(self, total: int) -> list[tuple[str, list[str]]]:
        """Each state key's label and its dims' labels, in the order of ``s_c``."""
        sizes = [(k, self._key_sizes[k]) for k in self.state_keys if k in self._key_sizes]
        if sum(n for _, n in sizes) != total:  # restored from a state dict without sizes
            d = min(self.source_dim or total, total)
            sizes = [(self.state_keys[0], d)]
            if total > d:
                sizes.append(
                    (self.state_keys[1] if len(self.state_keys) > 1 else "rest", total - d)
                )
        names = self.names or []
        out, start = [], 0
        for index, (key, size) in enumerate(sizes):
            if len(names) == total:  # every dim named
                given = names[start : start + size]
            elif index == 0:  # the source dims
                given = names[:size]
            else:
                given = []
            labels: list[str] = []
            for j in range(size):
                label = _label(given[j]) if j < len(given) else ""
                if not label or label in labels:
                    label = str(j) if not label else f"{label}_{j}"
                labels.append(label)
            out.append((_label(key), labels))
            start += size
        return out

    def __call__(self, batch: TensorDictBase) -> None:
        self.update(batch)

    def _log_stats(self, batch: TensorDictBase | None = None) -> dict[str, float]:
        return self.stats()

    def register(self, trainer: Any, name: str = "lipschitz_monitor") -> None:
        """Registers the monitor on a torchrl ``Trainer``, as torchrl's own hooks do.

        The monitor reads every collected batch (``"batch_process"``, before the
        trainer's replay buffer sees it) and returns :meth:`stats` after the
        optimization steps (``"post_steps_log"``), which the trainer logs through its
        logger (every ``log_interval`` frames, at the trainer's frame count). It is
        also a trainer module under ``name``: the trainer's ``state_dict`` and
        checkpoints hold its :meth:`state_dict`. In mode ``"spectral"`` without a
        ``critic``, the first Q-network of the trainer's loss (``qvalue_network``, as
        TD3 and SAC have) is the critic whose bound is logged. A trainer that collects
        asynchronously passes no batch to its hooks: feed the monitor from the
        collector there (:meth:`attach`).

        Args:
            trainer: a ``torchrl.trainers.Trainer`` (``TD3Trainer``, ``SACTrainer``...).
            name: the module name in the trainer.

        Examples:
            >>> monitor = LipschitzMonitor(names=[d.name for d in task.dims])  # doctest: +SKIP
            >>> monitor.register(trainer)  # doctest: +SKIP
            >>> trainer.train()  # the logger's files hold lipschitz/...  # doctest: +SKIP
        """
        if self.mode == "spectral" and self.critic is None:
            loss = getattr(trainer, "loss_module", None)
            network = getattr(loss, "qvalue_network", None)
            params = getattr(loss, "qvalue_network_params", None)
            if isinstance(network, torch.nn.Module) and isinstance(params, TensorDictBase):
                self._trainer_critic = (network, params)
        trainer.register_module(name, self)
        trainer.register_op("batch_process", self)
        trainer.register_op("post_steps_log", self._log_stats)

    def state_dict(self) -> dict[str, Any]:
        """Running values and counters (trajectories still in progress are not kept)."""
        return {
            "values": None if self.values is None else self.values.clone(),
            "n_trajectories": self.n_trajectories,
            "source_dim": self.source_dim,
            "key_sizes": dict(self._key_sizes),
            "mode": self.mode,
            "tau": self.tau,
            "eps": self.eps,
            "gamma": self.gamma,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restores :meth:`state_dict` output.

        Args:
            state: a dict from :meth:`state_dict`.
        """
        if state.get("mode", self.mode) != self.mode:
            raise ValueError(
                f"state is for mode {state['mode']!r} but this monitor is {self.mode!r}"
            )
        values = state.get("values")
        self.values = None if values is None else torch.as_tensor(values, dtype=torch.float64)
        self.n_trajectories = int(state.get("n_trajectories", 0))
        self.source_dim = int(state.get("source_dim", 0))
        self._key_sizes = dict(state.get("key_sizes", {}))
        self.tau = float(state.get("tau", self.tau))
        self.eps = float(state.get("eps", self.eps))
        self.gamma = float(state.get("gamma", self.gamma))
        self._pending = {}

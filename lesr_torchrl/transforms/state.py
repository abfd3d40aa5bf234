"""Observation transforms: the source state ``s`` and the LLM features ``F(s)[d:]``."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs.transforms import Transform

from lesr_torchrl.transforms._functions import FunctionCaller

__all__ = ["SourceState", "StateRepresentation", "missing_observation", "on_states"]


def on_states(
    tensordict: TensorDictBase, keys: Sequence[str], call: Callable[[TensorDictBase], object]
) -> TensorDictBase:
    """Runs ``call`` on each state of a shallow copy of a transition tensordict: the
    root (``s_t``) and ``"next"`` (``s_t+1``), each when it has ``keys``; a tensordict
    holding neither is handed to ``call`` as it is (so its error names the missing key).
    Returns the copy; ``tensordict`` itself is not changed.

    What a transform's ``forward`` does here: in a replay buffer or a module, the state
    it revises is at both levels of a transition. The copy because a full replay buffer
    hands its storage itself to its transform on ``rb[:]`` (torchrl 0.14): written in
    place, the stored raw observation would be deleted and the stored reward replaced
    by the training reward.
    """
    tensordict = tensordict.clone(recurse=False)
    done = False
    for td in (tensordict, tensordict.get("next", None)):
        if td is not None and all(key in td.keys() for key in keys):
            call(td)
            done = True
    if not done:
        call(tensordict)
    return tensordict


class SourceState(Transform):
    """Writes the task's source state ``s`` (float32) under one key.

    A plain Box observation is cast to float32 (MuJoCo observations are float64). A dict
    observation (Gym-Robotics) is flattened by concatenating the parts in order, each
    part a key of the observation and optional indices into it (by default the tasks
    use ``observation`` then ``desired_goal``), so every later piece sees one vector.

    Args:
        parts: ``()`` for a plain observation read from ``in_key``; else a sequence of
            ``(key, indices)`` pairs, ``indices`` ``None`` for the whole entry.
        in_key: the plain observation key (ignored when ``parts`` is given).
        out_key: where the source state is written.
        del_keys: remove the consumed observation keys (they would otherwise be
            carried, in float64, into every collected batch and replay buffer).

    Examples:
        >>> from torchrl.envs import GymEnv, TransformedEnv
        >>> env = TransformedEnv(GymEnv("Swimmer-v5"), SourceState())
        >>> td = env.reset()
        >>> td["source_state"].shape, td["source_state"].dtype
        (torch.Size([8]), torch.float32)
        >>> "observation" in td.keys()
        False
    """

    def __init__(
        self,
        parts: Sequence[tuple[str, Sequence[int] | None]] = (),
        *,
        in_key: str = "observation",
        out_key: str = "source_state",
        del_keys: bool = True,
    ):
        self.parts = tuple(
            (str(key), None if idx is None else tuple(int(i) for i in idx)) for key, idx in parts
        )
        in_keys = [key for key, _ in self.parts] if self.parts else [in_key]
        super().__init__(in_keys=list(dict.fromkeys(in_keys)), out_keys=[out_key])
        self.del_keys = del_keys
        self._index = [
            None if idx is None else torch.tensor(idx, dtype=torch.long) for _, idx in self.parts
        ]

    def _source(self, td: TensorDictBase) -> torch.Tensor:
        if not self.parts:
            return _observation(td, self.in_keys[0]).to(torch.float32)
        values = []
        for (key, _), index in zip(self.parts, self._index, strict=True):
            value = _observation(td, key)
            if index is not None:
                value = value.index_select(-1, index.to(value.device))
            values.append(value.to(torch.float32))
        return torch.cat(values, dim=-1)

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        next_tensordict.set(self.out_keys[0], self._source(next_tensordict))
        if self.del_keys:
            for key in self.in_keys:
                del next_tensordict[key]
        return next_tensordict

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """The source state of a tensordict: of the root and of ``"next"``, each where
        it has the observation (a transition in a replay buffer has both), in a shallow
        copy (see :func:`on_states`)."""
        return on_states(tensordict, self.in_keys, self._call)

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        # Transform._reset does not call _call: the reset observation needs it too.
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        specs = []
        if not self.parts:
            specs.append((observation_spec[self.in_keys[0]], None))
        else:
            for (key, idx), _ in zip(self.parts, self._index, strict=True):
                if key not in observation_spec.keys():
                    raise KeyError(
                        f"SourceState: the observation has no entry {key!r} (it has "
                        f"{list(observation_spec.keys())}); fix the task's obs_parts."
                    )
                specs.append((observation_spec[key], idx))
        observation_spec[self.out_keys[0]] = _cat_specs(specs, observation_spec.shape)
        if self.del_keys:
            for key in self.in_keys:
                del observation_spec[key]
        return observation_spec


def missing_observation(td: TensorDictBase, key: str) -> KeyError:
    """The one-line error for a tensordict without the observation the chain reads."""
    have = ", ".join(sorted(str(k) for k in td.keys())) or "no entry"
    return KeyError(
        f"no {key!r} (the task's raw observation) in the tensordict (it has {have}); the "
        f"LESR chain reads the base env's observation: in a replay buffer, store the "
        f"transitions of make_base_env(task), not those of the LESR env"
    )


def _observation(td: TensorDictBase, key: str) -> torch.Tensor:
    value = td.get(key, None)
    if value is None:
        raise missing_observation(td, key)
    return value


def _cat_specs(specs, batch_shape: torch.Size):
    """The float32 spec of the concatenation: Bounded only when every part is."""
    lows, highs, bounded = [], [], True
    device = specs[0][0].device
    for spec, idx in specs:
        n = spec.shape[-1] if idx is None else len(idx)
        if isinstance(spec, Bounded):
            low, high = spec.space.low, spec.space.high
            if idx is not None:
                low, high = low[..., list(idx)], high[..., list(idx)]
            lows.append(low.to(torch.float32))
            highs.append(high.to(torch.float32))
        else:
            bounded = False
            lows.append(torch.zeros(*batch_shape, n))
    n_total = sum(low.shape[-1] for low in lows)
    shape = (*batch_shape, n_total)
    if bounded and all(torch.isfinite(low).all() for low in lows + highs):
        return Bounded(
            low=torch.cat(lows, -1), high=torch.cat(highs, -1), shape=shape, dtype=torch.float32
        ).to(device)
    return Unbounded(shape=shape, dtype=torch.float32, device=device)


class StateRepresentation(Transform):
    """Writes the candidate's extra features ``F(s)[d:]`` and the joint state (float32).

    ``revise_state(s)`` returns ``s`` followed by the extra features; this transform
    keeps the extras under ``out_key`` and writes the joint state ``s_c = (s, F(s)[d:])``
    (the source state first) under ``joint_key``, the key the policy and critic read.
    The join happens in this pass rather than in a following ``CatTensors``: a transform
    pass costs about as much per step as the join itself. With ``revise_state=None``
    (the baseline) no features are written and ``joint_key`` holds a copy of ``s``.
    The function sees the state as a float64 numpy array. With ``batched`` it is called
    once on the whole ``[B, d]`` batch of a batched env, else once per row.

    At training time a non-finite feature is replaced by 0 and counted per feature
    (:meth:`nonfinite_counts`); an exception raised by ``revise_state`` becomes a
    :class:`~lesr_torchrl.transforms.CandidateFunctionError` naming the state.

    Args:
        revise_state: the candidate's ``revise_state``, or ``None`` (baseline).
        source_dim: d, the length of the source state.
        n_features: n, the number of extra features (``len(revise_state(s)) - d``).
        batched: the function accepts a 2-D batch of states (checked by the checker).
        in_key: the source-state key.
        out_key: where the features are written.
        joint_key: where the joint state is written (``None``: not written).
        call_limit_s: per-call time limit of the function (``None``: none).

    Examples:
        >>> import numpy as np
        >>> from tensordict import TensorDict
        >>> t = StateRepresentation(
        ...     lambda s: np.concatenate([s, [np.sum(s**2)]]), source_dim=2, n_features=1
        ... )
        >>> td = t(TensorDict(source_state=torch.tensor([1.0, 2.0])))
        >>> td["lesr_features"], td["joint_state"]
        (tensor([5.]), tensor([1., 2., 5.]))
    """

    def __init__(
        self,
        revise_state: Callable[[np.ndarray], np.ndarray] | None,
        *,
        source_dim: int,
        n_features: int,
        batched: bool = False,
        in_key: str = "source_state",
        out_key: str = "lesr_features",
        joint_key: str | None = "joint_state",
        call_limit_s: float | None = None,
    ):
        out_keys = ([] if revise_state is None else [out_key]) + ([joint_key] if joint_key else [])
        super().__init__(in_keys=[in_key], out_keys=out_keys)
        self.source_dim = int(source_dim)
        self.n_features = 0 if revise_state is None else int(n_features)
        self.features_key = None if revise_state is None else out_key
        self.joint_key = joint_key
        self._caller = (
            None
            if revise_state is None
            else FunctionCaller(
                revise_state,
                "revise_state",
                batched=batched,
                out_dim=self.source_dim + self.n_features,
                call_limit_s=call_limit_s,
            )
        )

    @property
    def batched(self) -> bool:
        return self._caller is not None and self._caller.batched

    def features(self, source_state: torch.Tensor) -> torch.Tensor:
        """``F(s)[d:]`` for a ``[*batch, d]`` tensor, float32, on the input's device."""
        return self._joint(source_state)[..., self.source_dim :]

    def _joint(self, source_state: torch.Tensor) -> torch.Tensor:
        # numpy in, numpy out: on one state each torch op costs as much as the
        # candidate's function itself.
        s32 = source_state.detach().cpu().numpy()
        if s32.shape[-1] != self.source_dim:
            raise ValueError(
                f"StateRepresentation: the source state has {s32.shape[-1]} dims but the "
                f"functions were validated for {self.source_dim}; check the task."
            )
        out = self._caller(s32.astype(np.float64))
        joint = np.concatenate((s32, out[..., self.source_dim :].astype(np.float32)), -1)
        joint = torch.from_numpy(joint)
        if source_state.device.type != "cpu":
            joint = joint.to(source_state.device)
        return joint

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        source = next_tensordict.get(self.in_keys[0])
        if self._caller is None:
            if self.joint_key:
                next_tensordict.set(self.joint_key, source.clone())
            return next_tensordict
        joint = self._joint(source)
        next_tensordict.set(self.features_key, joint[..., self.source_dim :])
        if self.joint_key:
            next_tensordict.set(self.joint_key, joint)
        return next_tensordict

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """The features of a tensordict's states: root and ``"next"``, each where it
        has the source state."""
        return on_states(tensordict, self.in_keys, self._call)

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        source = observation_spec[self.in_keys[0]]
        lead = source.shape[:-1]
        if self.features_key is not None:
            observation_spec[self.features_key] = Unbounded(
                shape=(*lead, self.n_features), dtype=torch.float32, device=source.device
            )
        if self.joint_key:
            observation_spec[self.joint_key] = Unbounded(
                shape=(*lead, self.source_dim + self.n_features),
                dtype=torch.float32,
                device=source.device,
            )
        return observation_spec

    def nonfinite_counts(self) -> dict[str, int]:
        """Non-finite values replaced by 0, per feature (``"feature_<i>"``), nonzero only."""
        if self._caller is None:
            return {}
        counts = self._caller.counts[self.source_dim :]
        return {f"feature_{i}": int(c) for i, c in enumerate(counts) if c}

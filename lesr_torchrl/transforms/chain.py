"""The whole LESR chain in one transform pass, and the ``Compose`` that carries it.

:class:`LesrTransform` does, per step, what ``Compose(SourceState, StateRepresentation,
IntrinsicReward)`` does, with the same keys, values, specs and errors, in one pass:
on a small env the cost of a transform chain is bookkeeping (a transform call, a
``TensorDict`` lookup, a torch op on a ``[1]`` tensor each cost as much as the
arithmetic), so the pass reads each input once, computes in numpy on
views of the env's tensors and writes every output with one unvalidated
``TensorDict`` assignment. The small transforms stay available and composable; this
one is built from them and takes their configuration.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.data import Composite
from torchrl.envs.transforms import Transform

from lesr_torchrl.transforms._internals import (
    FlatRebuildCompose,
    fast_deleter,
    fast_getter,
    fast_setter,
    has_no_inverse,
    step_chain,
)
from lesr_torchrl.transforms.reward import IntrinsicReward, reward_shaped
from lesr_torchrl.transforms.state import (
    SourceState,
    StateRepresentation,
    missing_observation,
    on_states,
)

__all__ = ["LesrCompose", "LesrTransform"]


def _numpy(value: torch.Tensor) -> np.ndarray:
    """A numpy view of a CPU tensor (a copy for other devices or tensors with grad)."""
    try:
        return value.numpy()
    except (TypeError, RuntimeError):
        return value.detach().cpu().numpy()


class LesrTransform(Transform):
    """Source state, features, joint state, intrinsic and training reward, episode sums.

    Equivalent to ``Compose(source, representation, reward)`` (same keys, values,
    specs, non-finite counts and :class:`~lesr_torchrl.transforms.CandidateFunctionError`),
    in one transform pass. It reads its configuration from the three transforms, which
    must be chained (``representation`` reads ``source``'s key, ``reward`` reads
    ``representation``'s joint state).

    Args:
        source: how the source state is flattened (:class:`SourceState`).
        representation: the features and the joint state (:class:`StateRepresentation`).
        reward: the intrinsic and training reward and the episode sums
            (:class:`IntrinsicReward`).

    Examples:
        >>> import numpy as np
        >>> from torchrl.envs import GymEnv, TransformedEnv
        >>> t = LesrTransform(
        ...     SourceState(),
        ...     StateRepresentation(
        ...         lambda s: np.concatenate([s, [s @ s]]), source_dim=8, n_features=1
        ...     ),
        ...     IntrinsicReward(lambda u: -u[-1], intrinsic_weight=0.1),
        ... )
        >>> td = TransformedEnv(GymEnv("Swimmer-v5"), t).rollout(3)
        >>> td["joint_state"].shape, td["next", "intrinsic_reward"].shape
        (torch.Size([3, 9]), torch.Size([3, 1]))
    """

    def __init__(
        self, source: SourceState, representation: StateRepresentation, reward: IntrinsicReward
    ):
        if representation.in_keys[0] != source.out_keys[0]:
            raise ValueError(
                f"LesrTransform: the representation reads {representation.in_keys[0]!r} "
                f"but the source state is written to {source.out_keys[0]!r}; use Compose."
            )
        if reward._caller is not None and reward._in_key != representation.joint_key:
            raise ValueError(
                f"LesrTransform: the intrinsic reward reads {reward._in_key!r}, not the "
                f"joint state {representation.joint_key!r}; use Compose."
            )
        out_keys = [*source.out_keys, *representation.out_keys, *reward.out_keys]
        super().__init__(in_keys=list(source.in_keys), out_keys=out_keys)
        self.source = source
        self.representation = representation
        self.reward = reward
        # Plain attributes read in the hot path (nn.Module attribute lookup is slow).
        self._parts = [
            (key, None if idx is None else np.asarray(idx, dtype=np.intp))
            for key, idx in source.parts
        ]
        self._obs_keys = tuple(source.in_keys)
        self._del_keys = source.del_keys
        self._source_key = source.out_keys[0]
        self._d = representation.source_dim
        self._n = representation.n_features
        self._revise_state = representation._caller
        self._features_key = representation.features_key
        self._joint_key = representation.joint_key
        self._intrinsic_reward = reward._caller
        self._state_key = reward.state_key
        self._intrinsic_weight = reward.intrinsic_weight
        self._extrinsic_weight = reward.extrinsic_weight
        self._reward_key = reward.reward_key
        self._reward_keys = (reward.extrinsic_key, reward.intrinsic_key, reward.reward_key)
        self._episode_keys = reward.episode_keys

    # -- the pass --------------------------------------------------------------------
    def _source_np(self, td: TensorDictBase) -> tuple[np.ndarray, torch.device]:
        """The float32 source state (a fresh array) and the observation's device;
        removes the consumed keys."""
        get = fast_getter(td)
        if not self._parts:
            value = get(self._obs_keys[0], None)
            if value is None:
                raise missing_observation(td, self._obs_keys[0])
            src = _numpy(value).astype(np.float32)
        else:
            values = []
            for key, index in self._parts:
                value = td.get(key, None)
                if value is None:
                    raise missing_observation(td, key)
                part = _numpy(value)
                values.append(part if index is None else part[..., index])
            # Concatenating before the cast gives the same float32 values.
            src = np.concatenate(values, axis=-1).astype(np.float32)
        if self._del_keys:
            delete = fast_deleter(td)
            for key in self._obs_keys:
                delete(key)
        return src, value.device

    def _observe(self, td: TensorDictBase, set_) -> None:
        src, device = self._source_np(td)
        d = self._d
        if self._revise_state is not None and src.shape[-1] != d:
            raise ValueError(
                f"StateRepresentation: the source state has {src.shape[-1]} dims but the "
                f"functions were validated for {d}; check the task."
            )
        on_cpu = device.type == "cpu"
        source = torch.from_numpy(src)
        set_(self._source_key, source if on_cpu else source.to(device))
        if self._revise_state is None:
            buf = src.copy()
            if self._joint_key:
                joint = torch.from_numpy(buf)
                set_(self._joint_key, joint if on_cpu else joint.to(device))
        else:
            out = self._revise_state(src.astype(np.float64))
            buf = np.empty((*src.shape[:-1], d + self._n), dtype=np.float32)
            buf[..., :d] = src
            buf[..., d:] = out[..., d:]
            joint = torch.from_numpy(buf)
            if not on_cpu:
                joint = joint.to(device)
            set_(self._features_key, joint.narrow(-1, d, self._n))
            if self._joint_key:
                set_(self._joint_key, joint)
        if self._intrinsic_reward is not None:
            # r_i of this state, kept with it until the step that leaves it.
            r_i = self._intrinsic_reward(buf.astype(np.float64))
            r_i = torch.from_numpy(np.asarray(r_i, dtype=np.float32).reshape((*src.shape[:-1], 1)))
            set_(self._state_key, r_i if on_cpu else r_i.to(device))

    def _rewards(
        self, tensordict: TensorDictBase, next_td: TensorDictBase, set_, sums: bool = True
    ) -> None:
        reward_t = next_td.get(self._reward_key)
        get = fast_getter(tensordict)
        reward = _numpy(reward_t)
        shape = reward.shape
        episode_keys = self._episode_keys if sums else ()
        out = np.empty((3 + len(episode_keys), *shape), dtype=np.float32)
        # A copy: the training reward replaces the env's under its key.
        out[0] = reward
        ext, r_i = out[0], out[1]
        if self._intrinsic_reward is None:
            r_i[...] = 0.0
        else:
            state_r_i = get(self._state_key, None)
            if state_r_i is None:
                raise KeyError(
                    f"IntrinsicReward: the input tensordict has no {self._state_key!r} (the "
                    f"intrinsic reward of the state the action was taken in); step with the "
                    f"tensordict returned by reset() or by the previous step."
                )
            r_i[...] = _numpy(state_r_i).reshape(shape)
        if self._extrinsic_weight == 1.0:
            out[2] = ext + self._intrinsic_weight * r_i
        else:
            out[2] = self._extrinsic_weight * ext + self._intrinsic_weight * r_i
        for k, (key, value) in enumerate(zip(episode_keys, (ext, r_i), strict=False)):
            previous = get(key, None)
            if previous is None:
                out[3 + k] = value
            else:
                out[3 + k] = _numpy(previous) + value
        values = torch.from_numpy(out)
        device = reward_t.device
        if device.type != "cpu":
            values = values.to(device)
        values = values.unbind(0)
        for key, value in zip(self._reward_keys, values, strict=False):
            set_(key, value)
        for key, value in zip(episode_keys, values[3:], strict=True):
            set_(key, value)

    # -- Transform API ---------------------------------------------------------------
    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        self._observe(next_tensordict, fast_setter(next_tensordict))
        return next_tensordict

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        set_ = fast_setter(next_tensordict)
        self._observe(next_tensordict, set_)
        self._rewards(tensordict, next_tensordict, set_)
        return next_tensordict

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Applies the chain to a transition tensordict (a replay buffer's sample, a
        module's input): the states of the root (``s_t``) and of ``"next"``
        (``s_t+1``), each where it holds the observation, then the rewards of
        ``"next"`` (no episode sums: a sampled transition does not carry its episode),
        in a shallow copy of ``tensordict`` (see :func:`~lesr_torchrl.transforms.state.on_states`)."""
        tensordict = on_states(tensordict, self._obs_keys, lambda td: self._observe(td, td.set))
        next_td = tensordict.get("next", None)
        if next_td is not None and self._reward_key in next_td.keys():
            self._rewards(tensordict, next_td, next_td.set, sums=False)
        return tensordict

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        self._observe(tensordict_reset, fast_setter(tensordict_reset))
        return self.reward.reset_sums(tensordict, tensordict_reset, owner=self)

    # -- specs (never through self.parent: see reward_shaped) -------------------------
    def transform_output_spec(self, output_spec: Composite) -> Composite:
        output_spec = output_spec.clone()
        rewards = output_spec["full_reward_spec"]
        batch = output_spec.shape
        observation_spec = self.source.transform_observation_spec(
            output_spec["full_observation_spec"]
        )
        observation_spec = self.representation.transform_observation_spec(observation_spec)
        like = reward_shaped(self, self._reward_key, batch, rewards[self._reward_key], batch)
        observation_spec.update(self.reward._state_specs(batch, like))
        output_spec["full_observation_spec"] = observation_spec
        output_spec["full_reward_spec"] = self.reward.transform_reward_spec(rewards)
        return output_spec

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        observation_spec = self.source.transform_observation_spec(observation_spec)
        observation_spec = self.representation.transform_observation_spec(observation_spec)
        batch = observation_spec.shape
        like = reward_shaped(self, self._reward_key, batch)
        observation_spec.update(self.reward._state_specs(batch, like))
        return observation_spec

    def transform_reward_spec(self, reward_spec: Composite) -> Composite:
        return self.reward.transform_reward_spec(reward_spec)

    def transform_input_spec(self, input_spec: Composite) -> Composite:
        # As IntrinsicReward: r_i of the state and the sums are state.
        state_spec = input_spec.get("full_state_spec", None)
        if state_spec is None:
            state_spec = Composite(shape=input_spec.shape, device=input_spec.device)
        batch = input_spec.shape
        state_spec.update(
            self.reward._state_specs(batch, reward_shaped(self, self._reward_key, batch))
        )
        input_spec["full_state_spec"] = state_spec
        return input_spec

    def nonfinite_counts(self) -> dict[str, int]:
        """Non-finite features and intrinsic rewards replaced by 0 (nonzero counts only)."""
        return {**self.representation.nonfinite_counts(), **self.reward.nonfinite_counts()}


class LesrCompose(FlatRebuildCompose):
    """A ``Compose`` that hands the step input to the env uncopied when no inverse runs.

    ``TransformedEnv`` passes each step's input through ``transform.inv``, which makes
    a shallow copy of the whole tensordict (nested ``"next"`` included) so that
    inverse transforms do not write into the caller's data. When no transform of the
    chain has an inverse (the LESR chain has none) and the input carries no partial-step
    mask, nothing would be written, so the copy is skipped. Transforms appended later
    (e.g. an action ``ClipTransform``) bring the copy back.
    """

    _no_inverse: bool | None = None

    def _check_no_inverse(self) -> bool:
        no_inverse = all(has_no_inverse(t) for t in self.transforms)
        self.__dict__["_no_inverse"] = no_inverse
        return no_inverse

    def inv(self, *args: Any, **kwargs: Any) -> Any:
        """``Compose.inv``; the input itself when there is no inverse to run (see above)."""
        if not kwargs and len(args) == 1 and isinstance(args[0], TensorDictBase):
            no_inverse = self.__dict__.get("_no_inverse")
            if no_inverse is None:
                no_inverse = self._check_no_inverse()
            if no_inverse and args[0].get("_step", None) is None:
                return args[0]
        return super().inv(*args, **kwargs)

    def append(self, transform: Any) -> None:
        """``Compose.append``; the next ``inv`` checks the chain for inverses again."""
        self.__dict__["_no_inverse"] = None
        super().append(transform)

    def insert(self, index: int, transform: Any) -> None:
        """``Compose.insert``; the next ``inv`` checks the chain for inverses again."""
        self.__dict__["_no_inverse"] = None
        super().insert(index, transform)

    def empty_cache(self) -> None:
        self.__dict__["_no_inverse"] = None
        super().empty_cache()

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        return step_chain(self, tensordict, next_tensordict)

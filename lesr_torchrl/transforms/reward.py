"""The intrinsic reward ``r_i = G(F(s_t))`` and the training reward ``r + w * r_i``."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.data import Composite, TensorSpec, Unbounded
from torchrl.envs.transforms import Transform

from lesr_torchrl.transforms._functions import FunctionCaller
from lesr_torchrl.transforms._internals import container_of

__all__ = ["STATE_INTRINSIC_KEY", "IntrinsicReward", "reward_shaped"]

# Where the chain keeps r_i of the state a tensordict holds (the reward of the
# transition that starts there), computed when the state is observed.
STATE_INTRINSIC_KEY = "state_intrinsic_reward"


def _to_torch(value: np.ndarray, device: torch.device) -> torch.Tensor:
    out = torch.from_numpy(np.ascontiguousarray(value, dtype=np.float32))
    return out if device.type == "cpu" else out.to(device)


def reward_shaped(
    transform: Transform,
    reward_key: str,
    batch_shape: torch.Size,
    reward_spec: TensorSpec | None = None,
    reward_batch: torch.Size | None = None,
) -> Unbounded:
    """An unbounded float32 spec shaped like the env's reward (as torchrl's
    ``RNDTransform`` declares its intrinsic reward), for a ``batch_shape`` env.

    ``reward_spec`` (with the batch shape ``reward_batch`` of the spec it came from) is
    the reward at the transform's place in the chain when the caller has it (an output
    spec does); otherwise it is read from the env holding the transform (its base
    env's reward: the transforms of the chain keep the reward's shape). A transform on
    no env assumes torchrl's ``[*batch, 1]``.

    Not ``transform.parent``: for a transform first in a ``Compose`` nested first in
    another, torchrl's rebuild of the parent fails (``IndexError``, torchrl 0.14).
    """
    if reward_spec is None:
        env = container_of(transform)
        if env is not None:
            base = getattr(env, "base_env", env)
            reward_spec = base.full_reward_spec[reward_key]
            reward_batch = base.batch_size
    if reward_spec is None:
        tail, device = (1,), None
    else:
        tail, device = tuple(reward_spec.shape[len(reward_batch) :]), reward_spec.device
    return Unbounded(shape=(*batch_shape, *tail), dtype=torch.float32, device=device)


class IntrinsicReward(Transform):
    """Adds the candidate's intrinsic reward to the env reward.

    For a transition ``(s_t, a_t, s_t+1)`` the intrinsic reward is computed on the state
    the action was taken in, as in the paper: ``r_i = intrinsic_reward(F(s_t))``, where
    ``F(s_t)`` is the joint state ``(s_t, F(s_t)[d:])``. It is computed when ``s_t`` is
    observed (on reset, and on the step that reached it) from the joint state as the
    chain wrote it, and kept with the state under ``state_key`` (an observation and a
    state entry, like ``RewardSum``'s sums): what later transforms do to the joint
    state (``CatFrames``, ``ObservationNorm`` in place, a rename) does not change what
    the candidate's function sees. Writes, under ``"next"``:

    - ``extrinsic_key``: the env's reward ``r`` (float32);
    - ``intrinsic_key``: ``r_i`` (float32; 0 when there is no function), declared in
      the reward spec as torchrl's ``RNDTransform`` declares its
      ``("next", "intrinsic_reward")``: unbounded float32, shaped like the reward;
    - ``reward_key``: the training reward ``extrinsic_weight * r + intrinsic_weight * r_i``
      (the mix ``RNDTransform``'s recipe does in its loop, done here).

    In an env it also keeps the episode sums of the two parts (``episode_keys``) with
    :class:`~torchrl.envs.RewardSum` semantics: reset to 0 on reset, per sub-env on a
    partial reset. Without an env (``forward``: a replay buffer's transform, a module)
    it reads a transition tensordict, root ``s_t`` and ``"next"`` ``s_t+1``, writes
    ``state_key`` at both levels and the three rewards; the episode sums are not
    written there (a sampled transition does not carry its episode).

    Non-finite ``r_i`` become 0 and are counted (:meth:`nonfinite_counts`); an exception
    raised by the function becomes a :class:`~lesr_torchrl.transforms.CandidateFunctionError`.

    Args:
        intrinsic_reward: the candidate's ``intrinsic_reward``, or ``None`` (``r_i = 0``,
            for the baseline: same reward keys, same code path, no ``state_key``).
        intrinsic_weight: ``w`` (paper: 0.02 MuJoCo, 0.2 Gym-Robotics).
        extrinsic_weight: coefficient of ``r`` in the training reward (1, or 0 to train
            on the intrinsic reward alone).
        batched: the function accepts a 2-D batch of joint states.
        in_key: the joint-state key ``F(s)`` is read from.
        reward_key: the env reward key, overwritten with the training reward.
        extrinsic_key: where ``r`` is kept.
        intrinsic_key: where ``r_i`` is written.
        state_key: where ``r_i`` of the observed state is kept until the next step.
        episode_keys: where the episode sums of ``r`` and ``r_i`` are kept (``None``:
            no sums).
        reward_bound: ``|r_i|`` beyond it is clamped to it and counted (the checker's
            ``REWARD_BOUND``, 100, when built by :func:`lesr_transforms`); ``None``:
            float32's range only.
        call_limit_s: per-call time limit of the function (``None``: none).

    Examples:
        >>> from tensordict import TensorDict
        >>> t = IntrinsicReward(lambda u: -u[-1], intrinsic_weight=0.5)
        >>> td = TensorDict(
        ...     joint_state=torch.tensor([1.0, 4.0]),
        ...     next=TensorDict(joint_state=torch.tensor([1.0, 2.0]), reward=torch.ones(1)),
        ... )
        >>> td = t(td)
        >>> td["next", "intrinsic_reward"], td["next", "reward"]
        (tensor([-4.]), tensor([-1.]))
        >>> td["next", "state_intrinsic_reward"]
        tensor([-2.])
    """

    def __init__(
        self,
        intrinsic_reward: Callable[[np.ndarray], float] | None,
        *,
        intrinsic_weight: float,
        extrinsic_weight: float = 1.0,
        batched: bool = False,
        in_key: str = "joint_state",
        reward_key: str = "reward",
        extrinsic_key: str = "extrinsic_reward",
        intrinsic_key: str = "intrinsic_reward",
        state_key: str = STATE_INTRINSIC_KEY,
        episode_keys: tuple[str, str] | None = (
            "episode_extrinsic_reward",
            "episode_intrinsic_reward",
        ),
        reward_bound: float | None = None,
        call_limit_s: float | None = None,
    ):
        has_fn = intrinsic_reward is not None
        self.episode_keys = tuple(episode_keys) if episode_keys else ()
        super().__init__(
            in_keys=[in_key] if has_fn else [],
            out_keys=[
                reward_key,
                extrinsic_key,
                intrinsic_key,
                *([state_key] if has_fn else []),
                *self.episode_keys,
            ],
        )
        self.intrinsic_weight = float(intrinsic_weight)
        self.extrinsic_weight = float(extrinsic_weight)
        self.reward_key = reward_key
        self.extrinsic_key = extrinsic_key
        self.intrinsic_key = intrinsic_key
        self.state_key = state_key if has_fn else None
        self._in_key = in_key
        self._caller = (
            FunctionCaller(
                intrinsic_reward,
                "intrinsic_reward",
                batched=batched,
                out_dim=None,
                bound=reward_bound,
                call_limit_s=call_limit_s,
            )
            if has_fn
            else None
        )

    def intrinsic(self, joint_state: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
        """``r_i`` for a ``[*batch, d + n]`` joint state, shaped and placed like ``like``."""
        return _to_torch(self._intrinsic(joint_state, tuple(like.shape)), like.device)

    def _intrinsic(self, joint_state: torch.Tensor, shape: tuple[int, ...]) -> np.ndarray:
        if self._caller is None:
            return np.zeros(shape, dtype=np.float32)
        x = joint_state.detach().cpu().numpy().astype(np.float64)
        return self._caller(x).astype(np.float32).reshape(shape)

    def _observe(self, td: TensorDictBase) -> TensorDictBase:
        """Writes ``r_i`` of the state ``td`` holds under ``state_key``."""
        if self._caller is None:
            return td
        joint = td.get(self._in_key, None)
        if joint is None:
            raise KeyError(
                f"IntrinsicReward: no {self._in_key!r} to compute the intrinsic reward "
                f"from; put it after the transforms that write the joint state"
            )
        shape = (*joint.shape[:-1], 1)
        td.set(self.state_key, _to_torch(self._intrinsic(joint, shape), joint.device))
        return td

    def _state_intrinsic(self, tensordict: TensorDictBase, shape: tuple[int, ...]) -> np.ndarray:
        """``r_i`` of the state the action was taken in (``tensordict``'s)."""
        if self._caller is None:
            return np.zeros(shape, dtype=np.float32)
        value = tensordict.get(self.state_key, None)
        if value is None:
            raise KeyError(
                f"IntrinsicReward: the input tensordict has no {self.state_key!r} (the "
                f"intrinsic reward of the state the action was taken in); step with the "
                f"tensordict returned by reset() or by the previous step."
            )
        return value.detach().cpu().numpy().astype(np.float32).reshape(shape)

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self._observe(next_tensordict)

    def _rewards(
        self, tensordict: TensorDictBase, next_tensordict: TensorDictBase, sums: bool
    ) -> TensorDictBase:
        # Arithmetic in numpy: on one env's [1]-shaped rewards each torch op costs more.
        reward_t = next_tensordict.get(self.reward_key)
        device = reward_t.device
        # A copy: the env's reward tensor may be a buffer the env reuses next step.
        reward = reward_t.detach().cpu().numpy().astype(np.float32)
        r_i = self._state_intrinsic(tensordict, reward.shape)
        if self.extrinsic_weight == 1.0:
            training = reward + self.intrinsic_weight * r_i
        else:
            training = self.extrinsic_weight * reward + self.intrinsic_weight * r_i
        next_tensordict.set(self.extrinsic_key, _to_torch(reward, device))
        next_tensordict.set(self.intrinsic_key, _to_torch(r_i, device))
        next_tensordict.set(self.reward_key, _to_torch(training, device))
        if sums:
            for key, value in zip(self.episode_keys, (reward, r_i), strict=False):
                previous = tensordict.get(key, None)
                if previous is not None:
                    value = previous.detach().cpu().numpy() + value
                next_tensordict.set(key, _to_torch(value, device))
        return next_tensordict

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        self._observe(next_tensordict)
        return self._rewards(tensordict, next_tensordict, sums=True)

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        self._observe(tensordict_reset)
        return self.reset_sums(tensordict, tensordict_reset)

    def reset_sums(
        self,
        tensordict: TensorDictBase,
        tensordict_reset: TensorDictBase,
        owner: Transform | None = None,
    ) -> TensorDictBase:
        """Starts the episode sums of the sub-envs that reset (all without ``"_reset"``);
        ``owner``: the transform on the env, when this one is a part of it."""
        if not self.episode_keys:
            return tensordict_reset
        reset = tensordict.get("_reset", None)
        zeros = None
        for key in self.episode_keys:
            previous = tensordict.get(key, None)
            if previous is None or reset is None:
                if zeros is None:
                    spec = reward_shaped(
                        owner or self, self.reward_key, tensordict_reset.batch_size
                    )
                    zeros = torch.zeros(
                        spec.shape, dtype=torch.float32, device=tensordict_reset.device
                    )
                value = zeros.clone()
            else:
                # Partial reset: only the sub-envs that reset start a new sum.
                value = torch.where(reset.reshape(previous.shape), 0.0, previous)
            tensordict_reset.set(key, value)
        return tensordict_reset

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Applies the transform to a transition tensordict (root ``s_t``, ``"next"``
        ``s_t+1`` and ``r``): ``state_key`` at both levels, then the three rewards, in a
        shallow copy (the input is not changed; see
        :func:`~lesr_torchrl.transforms.state.on_states`)."""
        tensordict = tensordict.clone(recurse=False)
        if self._caller is not None and self._in_key in tensordict.keys():
            self._observe(tensordict)
        next_tensordict = tensordict.get("next")
        if self._caller is not None and self._in_key in next_tensordict.keys():
            self._observe(next_tensordict)
        self._rewards(tensordict, next_tensordict, sums=False)
        return tensordict

    # -- specs -----------------------------------------------------------------------
    def _state_specs(self, batch_shape: torch.Size, like_reward: TensorSpec) -> dict:
        """The entries this transform keeps with the state: ``r_i`` of the state
        (``[*batch, 1]``) and the episode sums (shaped like the reward)."""
        specs = {key: like_reward.clone() for key in self.episode_keys}
        if self.state_key:
            specs[self.state_key] = Unbounded(
                shape=(*batch_shape, 1), dtype=torch.float32, device=like_reward.device
            )
        return specs

    def transform_output_spec(self, output_spec: Composite) -> Composite:
        output_spec = output_spec.clone()
        rewards = output_spec["full_reward_spec"]
        batch = output_spec.shape
        like = reward_shaped(self, self.reward_key, batch, rewards[self.reward_key], rewards.shape)
        output_spec["full_observation_spec"].update(self._state_specs(batch, like))
        output_spec["full_reward_spec"] = self.transform_reward_spec(rewards)
        return output_spec

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        batch = observation_spec.shape
        like = reward_shaped(self, self.reward_key, batch)
        observation_spec.update(self._state_specs(batch, like))
        return observation_spec

    def transform_reward_spec(self, reward_spec: Composite) -> Composite:
        base = reward_spec[self.reward_key]
        spec = Unbounded(shape=base.shape, dtype=torch.float32, device=base.device)
        reward_spec[self.reward_key] = spec
        reward_spec[self.extrinsic_key] = spec.clone()
        reward_spec[self.intrinsic_key] = spec.clone()
        return reward_spec

    def transform_input_spec(self, input_spec: Composite) -> Composite:
        state_spec = input_spec.get("full_state_spec", None)
        if state_spec is None:
            state_spec = Composite(shape=input_spec.shape, device=input_spec.device)
        batch = input_spec.shape
        like = reward_shaped(self, self.reward_key, batch)
        state_spec.update(self._state_specs(batch, like))
        input_spec["full_state_spec"] = state_spec
        return input_spec

    def nonfinite_counts(self) -> dict[str, int]:
        """Non-finite intrinsic rewards replaced by 0 (``"intrinsic_reward"``) and rewards
        beyond ``reward_bound`` clamped to it (``"intrinsic_reward_clamped"``), nonzero only."""
        if self._caller is None:
            return {}
        counts = {
            "intrinsic_reward": int(self._caller.counts[0]),
            "intrinsic_reward_clamped": int(self._caller.clamped[0]),
        }
        return {k: v for k, v in counts.items() if v}

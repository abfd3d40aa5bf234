"""The intrinsic reward ``r_i = G(F(s_t))`` and the training reward ``r + w * r_i``."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.data import Composite, Unbounded
from torchrl.envs.transforms import Transform

from lesr_torchrl.transforms._functions import FunctionCaller

__all__ = ["IntrinsicReward"]


def _to_torch(value: np.ndarray, device: torch.device) -> torch.Tensor:
    out = torch.from_numpy(np.ascontiguousarray(value, dtype=np.float32))
    return out if device.type == "cpu" else out.to(device)


class IntrinsicReward(Transform):
    """Adds the candidate's intrinsic reward to the env reward.

    For a transition ``(s_t, a_t, s_t+1)`` the intrinsic reward is computed on the state
    the action was taken in, as in the paper: ``r_i = intrinsic_reward(F(s_t))``, where
    ``F(s_t)`` is the joint state ``(s_t, F(s_t)[d:])`` read from the *input* (time t)
    tensordict. Writes, under ``"next"``:

    - ``extrinsic_key``: the env's reward ``r`` (float32);
    - ``intrinsic_key``: ``r_i`` (float32; 0 when there is no function);
    - ``reward_key``: the training reward ``extrinsic_weight * r + intrinsic_weight * r_i``.

    It also keeps the episode sums of the two parts (``episode_keys``) with
    :class:`~torchrl.envs.RewardSum` semantics: reset to 0 on reset, per sub-env on a
    partial reset (done here rather than by a following ``RewardSum``: one transform
    pass less per step).

    ``in_key`` and the sums are declared in the state spec (as ``RewardSum`` does for
    its sums), so batched envs pass them to the workers that hold this transform.
    Non-finite ``r_i`` become 0 and are counted (:meth:`nonfinite_counts`); an exception
    raised by the function becomes a :class:`~lesr_torchrl.transforms.CandidateFunctionError`.

    Args:
        intrinsic_reward: the candidate's ``intrinsic_reward``, or ``None`` (``r_i = 0``,
            for the baseline: same keys, same code path).
        intrinsic_weight: ``w`` (paper: 0.02 MuJoCo, 0.2 Gym-Robotics).
        extrinsic_weight: coefficient of ``r`` in the training reward (1, or 0 to train
            on the intrinsic reward alone).
        batched: the function accepts a 2-D batch of joint states.
        in_key: the joint-state key ``F(s)`` is read from.
        reward_key: the env reward key, overwritten with the training reward.
        extrinsic_key: where ``r`` is kept.
        intrinsic_key: where ``r_i`` is written.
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
        ...     joint_state=torch.tensor([1.0, 4.0]), next=TensorDict(reward=torch.ones(1))
        ... )
        >>> td = t(td)
        >>> td["next", "intrinsic_reward"], td["next", "reward"]
        (tensor([-4.]), tensor([-1.]))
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
        episode_keys: tuple[str, str] | None = (
            "episode_extrinsic_reward",
            "episode_intrinsic_reward",
        ),
        reward_bound: float | None = None,
        call_limit_s: float | None = None,
    ):
        in_keys = [in_key] if intrinsic_reward is not None else []
        self.episode_keys = tuple(episode_keys) if episode_keys else ()
        super().__init__(
            in_keys=in_keys,
            out_keys=[reward_key, extrinsic_key, intrinsic_key, *self.episode_keys],
        )
        self.intrinsic_weight = float(intrinsic_weight)
        self.extrinsic_weight = float(extrinsic_weight)
        self.reward_key = reward_key
        self.extrinsic_key = extrinsic_key
        self.intrinsic_key = intrinsic_key
        self._in_key = in_key
        self._caller = (
            None
            if intrinsic_reward is None
            else FunctionCaller(
                intrinsic_reward,
                "intrinsic_reward",
                batched=batched,
                out_dim=None,
                bound=reward_bound,
                call_limit_s=call_limit_s,
            )
        )

    def intrinsic(self, joint_state: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
        """``r_i`` for a ``[*batch, d + n]`` joint state, shaped and placed like ``like``."""
        return _to_torch(self._intrinsic(joint_state, tuple(like.shape)), like.device)

    def _intrinsic(self, joint_state: torch.Tensor | None, shape: tuple[int, ...]) -> np.ndarray:
        if self._caller is None:
            return np.zeros(shape, dtype=np.float32)
        if joint_state is None:
            raise KeyError(
                f"IntrinsicReward: the input tensordict has no {self._in_key!r} (the state "
                f"the action was taken in); step with the tensordict returned by reset() "
                f"or by the previous step."
            )
        x = joint_state.detach().cpu().numpy().astype(np.float64)
        return self._caller(x).astype(np.float32).reshape(shape)

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        # Arithmetic in numpy: on one env's [1]-shaped rewards each torch op costs more.
        reward_t = next_tensordict.get(self.reward_key)
        device = reward_t.device
        # A copy: the env's reward tensor may be a buffer the env reuses next step.
        reward = reward_t.detach().cpu().numpy().astype(np.float32)
        joint = tensordict.get(self._in_key, None) if self._caller is not None else None
        r_i = self._intrinsic(joint, reward.shape)
        if self.extrinsic_weight == 1.0:
            training = reward + self.intrinsic_weight * r_i
        else:
            training = self.extrinsic_weight * reward + self.intrinsic_weight * r_i
        next_tensordict.set(self.extrinsic_key, _to_torch(reward, device))
        next_tensordict.set(self.intrinsic_key, _to_torch(r_i, device))
        next_tensordict.set(self.reward_key, _to_torch(training, device))
        for key, value in zip(self.episode_keys, (reward, r_i), strict=False):
            previous = tensordict.get(key, None)
            if previous is not None:
                value = previous.detach().cpu().numpy() + value
            next_tensordict.set(key, _to_torch(value, device))
        return next_tensordict

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        if not self.episode_keys:
            return tensordict_reset
        reset = tensordict.get("_reset", None)
        for key in self.episode_keys:
            previous = tensordict.get(key, None)
            if previous is None or reset is None:
                value = torch.zeros(
                    (*tensordict_reset.batch_size, 1),
                    dtype=torch.float32,
                    device=tensordict_reset.device,
                )
            else:
                # Partial reset: only the sub-envs that reset start a new sum.
                value = torch.where(reset.reshape(previous.shape), 0.0, previous)
            tensordict_reset.set(key, value)
        return tensordict_reset

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Applies the transform to a transition tensordict (root = s_t, ``"next"`` = r)."""
        self._step(tensordict, tensordict.get("next"))
        return tensordict

    def transform_reward_spec(self, reward_spec: Composite) -> Composite:
        base = reward_spec[self.reward_key]
        spec = Unbounded(shape=base.shape, dtype=torch.float32, device=base.device)
        reward_spec[self.reward_key] = spec
        reward_spec[self.extrinsic_key] = spec.clone()
        reward_spec[self.intrinsic_key] = spec.clone()
        return reward_spec

    def _episode_spec(self) -> Composite:
        base = self.parent.full_reward_spec[self.reward_key]
        spec = Unbounded(shape=base.shape, dtype=torch.float32, device=base.device)
        return Composite(
            {key: spec.clone() for key in self.episode_keys},
            shape=self.parent.batch_size,
            device=base.device,
        )

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        if self.episode_keys:
            observation_spec.update(self._episode_spec())
        return observation_spec

    def transform_input_spec(self, input_spec: Composite) -> Composite:
        state_spec = input_spec.get("full_state_spec", None)
        if state_spec is None:
            state_spec = Composite(shape=input_spec.shape, device=input_spec.device)
        if self._caller is not None:
            state_spec[self._in_key] = self.parent.full_observation_spec[self._in_key].clone()
        if self.episode_keys:
            state_spec.update(self._episode_spec())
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

"""The one place the fast paths touch torchrl and tensordict internals.

A profile of one env step of a MuJoCo task (Swimmer-v5) puts torchrl's generic
``GymWrapper._step`` (action through the spec, observation, reward and done through
their specs, a ``TensorDict`` built and moved to its device) at about twice the cost of
the gymnasium step it wraps. :class:`LeanGymWrapper` does the same for the case every
registered task is (gymnasium >= 1, one continuous action, no frame skip, tensor
observations) with the values built directly, and is tested equal to the stock
``GymWrapper._step`` on every task; any other case runs the stock step.

The private names used here are those of the tested versions (:data:`TESTED`); on any
other version :func:`internals_tested` is false and the callers take the stock paths.
"""

from __future__ import annotations

import logging
from typing import Any

import torch
import torchrl
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Unbounded
from torchrl.envs import GymWrapper

__all__ = ["TESTED", "LeanGymWrapper", "internals_tested", "resolve_fused", "versions"]

_log = logging.getLogger(__name__)

# (torchrl, tensordict) major.minor the fast paths were written and tested against.
TESTED = (("0", "14"), ("0", "14"))


def versions() -> tuple[str, str]:
    """The installed torchrl and tensordict versions."""
    import tensordict

    return torchrl.__version__, tensordict.__version__


def _major_minor(version: str) -> tuple[str, ...]:
    return tuple(version.split("+")[0].split(".")[:2])


def internals_tested() -> bool:
    """Whether the installed torchrl and tensordict are the versions the fast paths
    were tested on (same major.minor as :data:`TESTED`)."""
    tr, td = versions()
    return (_major_minor(tr), _major_minor(td)) == TESTED


def resolve_fused(fused: bool | None) -> bool:
    """Whether to build the fused chain: ``None`` picks it on the tested versions and
    torchrl's stock transforms elsewhere (logged once); ``True`` on an untested version
    is an error naming both ways out.

    Examples:
        >>> resolve_fused(False)
        False
    """
    if fused is not None and not fused:
        return False
    if internals_tested():
        return True
    tr, td = versions()
    tested = "torchrl {}.{} and tensordict {}.{}".format(*TESTED[0], *TESTED[1])
    if fused:
        raise RuntimeError(
            f"the fused LESR chain was written for {tested}, not the installed torchrl {tr} / "
            f"tensordict {td}: pass fused=False (torchrl's stock transforms) or install "
            "the tested versions (constraints.txt)"
        )
    if not _warned:
        _warned.append(True)
        _log.warning(
            "torchrl %s / tensordict %s are not the tested %s: the LESR env uses "
            "torchrl's stock transforms (fused=False)",
            tr,
            td,
            tested,
        )
    return False


_warned: list[bool] = []


class LeanGymWrapper(GymWrapper):
    """``GymWrapper`` whose step builds its output directly when that is exact.

    The same keys, values, dtypes and shapes as ``GymWrapper._step`` (tested on every
    registered task): the action as a numpy view, the observation entries as tensors of
    their spec's dtype, ``reward`` float32 ``[1]`` and ``done``/``terminated``/
    ``truncated`` bool ``[1]``, then the info readers. Envs it does not cover (old gym,
    frame skip, several or discrete actions, non-tensor observations, an untested
    torchrl) take the stock step.

    Examples:
        >>> import gymnasium as gym
        >>> env = LeanGymWrapper(gym.make("Swimmer-v5"), device="cpu")
        >>> _ = env.set_seed(0)
        >>> env.rollout(3)["next", "observation"].shape
        torch.Size([3, 8])
    """

    def _lean_plan(self) -> Any:
        plan = self.__dict__.get("_lean")
        if plan is None:
            plan = self._build_plan()
            self.__dict__["_lean"] = plan
        return plan

    def _build_plan(self) -> Any:
        import gymnasium
        from torchrl.data.tensor_specs import _CHECK_SPEC_ENCODE

        if not internals_tested() or int(gymnasium.__version__.split(".")[0]) < 1:
            return False
        if _CHECK_SPEC_ENCODE:  # the stock step then checks every value against its spec
            return False
        if self.wrapper_frame_skip != 1 or self._is_batched or len(self.action_keys) != 1:
            return False
        action_spec = self.full_action_spec[self.action_key]
        if not _continuous(action_spec):
            return False
        reward_spec = self.full_reward_spec[self.reward_key]
        if not _continuous(reward_spec) or tuple(reward_spec.shape) != (1,):
            return False
        if set(self.full_done_spec.keys()) != {"done", "terminated", "truncated"}:
            return False
        info_keys = set()
        for reader in self.info_dict_reader:
            info_keys |= set(reader.info_spec.keys(True, True))
        obs = []
        for key, spec in self.full_observation_spec.items():
            if key in info_keys:
                continue
            if not _continuous(spec) or not isinstance(key, str):
                return False
            obs.append((key, spec.dtype, tuple(spec.shape)))
        if not obs:
            return False
        return (self.action_key, reward_spec.dtype, obs)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        if self._lean_plan() is False:
            return super()._step(tensordict)
        values, info = self.step_values(tensordict.get(self.action_key))
        out = TensorDict._new_unsafe(values, batch_size=tensordict.batch_size, device=self.device)
        return self._with_info(out, info)

    def step_values(self, action: torch.Tensor) -> tuple[dict[str, torch.Tensor], Any]:
        """One step of the wrapped env: ``({key: tensor}, info)``, the entries
        ``GymWrapper._step`` writes before its info readers (only when
        :meth:`lean` is true)."""
        _, reward_dtype, obs_plan = self._lean_plan()
        obs, reward, terminated, truncated, info = self._env.step(action.detach().cpu().numpy())
        out: dict[str, torch.Tensor] = {}
        if isinstance(obs, dict):
            for key, dtype, shape in obs_plan:
                out[key] = _as_tensor(obs[key], dtype, shape)
        else:
            key, dtype, shape = obs_plan[0]
            out[key] = _as_tensor(obs, dtype, shape)
        out[self.reward_key] = torch.tensor([float(reward)], dtype=reward_dtype)
        terminated, truncated = bool(terminated), bool(truncated)
        out["truncated"] = torch.tensor([truncated])
        out["done"] = torch.tensor([terminated or truncated])
        out["terminated"] = torch.tensor([terminated])
        return out, info

    def lean(self) -> bool:
        """Whether this env's steps take the lean path."""
        return self._lean_plan() is not False

    def with_info(self, values: dict[str, torch.Tensor], info: Any) -> dict[str, torch.Tensor]:
        """``values`` with what the info readers write (success, ...) added."""
        if not self.info_dict_reader or info is None:
            return values
        td = self._with_info(
            TensorDict._new_unsafe(values, batch_size=[], device=self.device), info
        )
        return dict(td.items())

    def _with_info(self, tensordict_out: TensorDictBase, info: Any) -> TensorDictBase:
        if self.info_dict_reader and info is not None:
            for reader in self.info_dict_reader:
                result = reader(info, tensordict_out)
                if result is not None:
                    tensordict_out = result
        return tensordict_out


def _continuous(spec: Any) -> bool:
    return isinstance(spec, Bounded | Unbounded) and spec.domain == "continuous"


def _as_tensor(value: Any, dtype: torch.dtype, shape: tuple[int, ...]) -> torch.Tensor:
    """What a tensor spec's ``encode`` makes of a gymnasium observation entry."""
    if hasattr(value, "strides") and not all(s > 0 for s in value.strides):
        value = value.copy()  # torch cannot view negative or zero strides
    tensor = torch.as_tensor(value, dtype=dtype)
    return tensor if tuple(tensor.shape) == shape else tensor.reshape(shape)

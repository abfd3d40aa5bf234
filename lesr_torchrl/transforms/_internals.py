"""The one place the env side touches torchrl and tensordict internals (the
objectives' own are in :mod:`lesr_torchrl.objectives._internals`).

A profile of one env step of a MuJoCo task (Swimmer-v5) puts torchrl's generic
``GymWrapper._step`` (action through the spec, observation, reward and done through
their specs, a ``TensorDict`` built and moved to its device) at about twice the cost of
the gymnasium step it wraps. :class:`LeanGymWrapper` does the same for the case every
registered task is (gymnasium >= 1, one continuous action, no frame skip, tensor
observations) with the values built directly, and is tested equal to the stock
``GymWrapper._step`` on every task; any other case runs the stock step.

The rest is what the fused chain reads: unvalidated ``TensorDict`` accessors
(:func:`fast_setter`, :func:`fast_getter`, :func:`fast_deleter`), the inverse check
of ``LesrCompose``, :class:`LesrEnv` (a ``TransformedEnv`` whose step keeps its spec
lookups between steps) and :func:`step_base`. The private names used here are those
of the tested versions (:data:`TESTED`); on any other version :func:`internals_tested`
is false and :func:`resolve_fused` picks torchrl's stock pieces.

Every other module reads a private torchrl / tensordict name through a named accessor
here, each tested on the tested versions to return the object it names:
:func:`container_of` (``Transform._container``), :func:`gym_env_of`
(``GymWrapper._env``), :func:`sub_envs` (``SerialEnv._envs``), :func:`step_chain`
(``Compose._step`` over its transforms) and :class:`FlatRebuildCompose`
(``Compose._rebuild_up_to``). ``tests/test_fence.py`` scans the package for a private
name read anywhere else.
"""

from __future__ import annotations

import logging
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase, is_non_tensor, is_tensor_collection
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs import EnvBase, GymWrapper, SerialEnv, TransformedEnv
from torchrl.envs.batched_envs import BatchedEnvBase
from torchrl.envs.transforms import Compose, Transform

from lesr_torchrl import _versions
from lesr_torchrl._versions import TESTED, internals_tested, versions

__all__ = [
    "TESTED",
    "FlatRebuildCompose",
    "LeanGymWrapper",
    "LesrEnv",
    "container_of",
    "collector_buffer",
    "collector_carrier",
    "collector_frames",
    "collector_is_plain",
    "collector_policy_output_keys",
    "fast_deleter",
    "fast_getter",
    "fast_setter",
    "gym_env_of",
    "has_no_inverse",
    "internals_tested",
    "rebuild_parent",
    "resolve_fused",
    "set_collector_carrier",
    "step_base",
    "step_chain",
    "sub_envs",
    "versions",
]

_log = logging.getLogger(__name__)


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
    if _versions.internals_tested():
        return True
    tr, td = _versions.versions()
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


def fast_setter(td: TensorDictBase):
    """``td``'s fastest correct ``set`` of a string key to a tensor.

    On an unlocked plain ``TensorDict`` that is a store into its entry dict, what
    ``TensorDict.set`` ends with after validating the value: the callers write values
    built with the tensordict's batch shape (from its own entries) and device, so the
    validation would pass.
    """
    if type(td) is TensorDict and not td.is_locked:
        return td._tensordict.__setitem__
    return td.set


def fast_deleter(td: TensorDictBase):
    """``td``'s fastest correct ``del_`` of a string key (see :func:`fast_setter`)."""
    if type(td) is TensorDict and not td.is_locked:
        return td._tensordict.__delitem__
    return td.del_


def fast_getter(td: TensorDictBase):
    """``td``'s fastest correct ``get`` of a string key (``get(key, default)``)."""
    return td._get_str if type(td) is TensorDict else td.get


def has_no_inverse(transform: Transform) -> bool:
    """Whether ``transform`` writes nothing on the way in (the default ``_inv_call``
    and no inverse keys)."""
    return type(transform)._inv_call is Transform._inv_call and not transform.in_keys_inv


def step_base(env: EnvBase, tensordict: TensorDictBase) -> TensorDictBase:
    """One step of a base env as ``EnvBase.step`` runs it before its post-processing:
    ``_step``, then the done entries completed (``done`` from ``terminated`` /
    ``truncated`` and back)."""
    out = env._step(tensordict)
    env._complete_done(env.full_done_spec, out)
    return out


def container_of(transform: Transform) -> EnvBase | None:
    """The env holding ``transform`` (through the ``Compose`` objects around it), or
    ``None`` for a transform put in nothing: ``Transform.container``, asked only when
    the transform has a container (``Transform._container``; the public property alone
    on another version). A transform in a ``Compose`` that is on no env raises
    torchrl's ``ValueError``, as ``Transform.container`` does."""
    if not _versions.internals_tested():
        try:
            return transform.container
        except AttributeError:
            return None
    return transform.container if transform.__dict__.get("_container") is not None else None


def gym_env_of(env: EnvBase) -> Any:
    """The gymnasium env a ``GymWrapper`` / ``GymEnv`` steps (``GymWrapper._env``, which
    torchrl has no public name for), or ``None`` for an env that wraps none."""
    return getattr(env, "_env", None)


def sub_envs(env: SerialEnv) -> list[EnvBase]:
    """The sub-envs of a ``SerialEnv`` (``SerialEnv._envs``, no public name either),
    empty before the env starts them."""
    return getattr(env, "_envs", None) or []


def step_chain(
    compose: Compose, tensordict: TensorDictBase, next_tensordict: TensorDictBase
) -> TensorDictBase:
    """``Compose._step``: each transform's ``_step`` in turn, read from the module dict
    (``compose.transforms`` is an ``nn.Module`` attribute lookup per step); the stock
    ``Compose._step`` on another version."""
    if not _versions.internals_tested():
        return Compose._step(compose, tensordict, next_tensordict)
    for t in compose._modules["transforms"]:
        next_tensordict = t._step(tensordict, next_tensordict)
    return next_tensordict


def collector_is_plain(collector: Any) -> bool:
    """Whether a torchrl ``Collector``'s rollout is only its loop: one device for the
    env, the policy and the stored data (no cast, no device cleared), the policy it
    calls the one it was given (``Collector._wrapped_policy``), not compiled, no replay
    buffer, trajectory ids, interruptor, reset at each batch, ``compact_obs``
    (``Collector._compact_next_keys``) or ``set_truncated``; false on an untested
    version (the stock rollout then runs)."""
    if not _versions.internals_tested():
        return False
    env = collector.env
    devices = {collector.storing_device, collector.policy_device, collector.env_device}
    return (
        len(devices) == 1
        and env.device in devices
        and not collector._cast_to_policy_device
        and not collector._cast_to_env_device
        and not collector._carrier_has_no_device
        and collector._wrapped_policy is collector.policy
        and not (collector.compiled_policy or collector.cudagraphed_policy)
        and collector.replay_buffer is None
        and not collector.track_traj_ids
        and collector.interruptor is None
        and not collector.reset_at_each_iter
        and not collector._compact_next_keys
        and not collector.set_truncated
        and not collector.split_trajs
    )


def collector_carrier(collector: Any) -> TensorDictBase:
    """The tensordict a ``Collector`` carries from one step to the next, the next
    policy input (``Collector._carrier``)."""
    return collector._carrier


def set_collector_carrier(collector: Any, carrier: TensorDictBase) -> None:
    """Sets what :func:`collector_carrier` reads."""
    collector._carrier = carrier


def collector_buffer(collector: Any) -> TensorDictBase | None:
    """The preallocated batch a ``Collector`` stacks each rollout into
    (``Collector._final_rollout``), or ``None`` when it stacks into a new tensordict
    (``Collector._use_buffers`` false: an env of dynamic specs)."""
    return collector._final_rollout if collector._use_buffers else None


def collector_frames(collector: Any) -> int:
    """The frames a ``Collector`` has yielded so far (``Collector._frames``), which
    its random phase (``init_random_frames``) is measured against."""
    return collector._frames


def collector_policy_output_keys(collector: Any) -> Any:
    """The keys a ``Collector`` copies from a policy's output into its carrier when the
    policy returns another tensordict (``Collector._policy_output_keys``)."""
    return collector._policy_output_keys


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

        if not _versions.internals_tested() or int(gymnasium.__version__.split(".")[0]) < 1:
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


_ENV_COMPLETE_DONE = EnvBase._complete_done.__func__


class LesrEnv(TransformedEnv):
    """A ``TransformedEnv`` with a leaner step: the same results, less bookkeeping.

    Per step ``TransformedEnv`` looks up specs it could keep: the expected shape of
    every reward key (three with the LESR chain) through the output spec, and the base
    env's done keys through its spec items. Here both are read once per spec object
    (a new spec, e.g. after ``append_transform``, is read again) and the checks run on
    the cached shapes. A step whose input carries a partial-step mask or a preset
    ``"next"``, an env with ``run_type_checks``, and done specs with nested entries take
    the ``TransformedEnv`` path unchanged.
    """

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        if (
            type(tensordict) is not TensorDict
            or tensordict._get_str("_step", None) is not None
            or tensordict._get_str("next", None) is not None
        ):
            return super()._step(tensordict)
        modules = self._modules
        transform, base = modules["_transform"], modules["base_env"]
        tensordict_in = transform.inv(tensordict)
        next_tensordict = base._step(self._base_input(base, tensordict_in))
        self._complete_base_done(base, next_tensordict)
        return transform._step(tensordict_in, next_tensordict)

    def step_and_maybe_reset(
        self, tensordict: TensorDictBase
    ) -> tuple[TensorDictBase, TensorDictBase]:
        """``EnvBase.step_and_maybe_reset``: the step, ``step_mdp``'s next input, a reset
        where the episode ended. ``step_mdp`` is the env's own (its key trees), run as a
        flat copy of entries when every key it names is a string; a step whose input is
        not a plain ``TensorDict`` on the env's device, or an env whose trees nest,
        takes the stock path."""
        plan = self._mdp_plan()
        if (
            plan is None
            or type(tensordict) is not TensorDict
            or tensordict.device != self.device
            or tensordict._td_dim_names is not None
            or self.__dict__.get("_compiled_step_and_maybe_reset") is not None
            or self.__dict__.get("_torchrl_native_autoreset", False)
        ):
            return super().step_and_maybe_reset(tensordict)
        root = tensordict._tensordict
        if "_step" in root or "next" in root:  # a partial step or a preset "next"
            tensordict = self.step(tensordict)
        else:  # EnvBase.step without those two cases
            self._assert_tensordict_shape(tensordict)
            tensordict.set("next", self._step_proc_data(self._step(tensordict)))
        excluded, from_root, from_next = plan
        # _StepMDP with keep_other: the root's entries but the excluded ones, then the
        # carried ones from the root and from "next" (non-tensors cloned, nested copied)
        next_td = root.get("next")
        if type(next_td) is not TensorDict:
            tensordict_ = self._step_mdp(tensordict)
        else:
            entries = {k: _mdp_value(v) for k, v in root.items() if k not in excluded}
            for keys, source in ((from_root, root), (from_next, next_td._tensordict)):
                for key in keys:
                    value = source.get(key)
                    if value is not None:
                        entries[key] = _mdp_value(value, clone_non_tensor=True)
            tensordict_ = TensorDict._new_unsafe(
                entries, batch_size=tensordict.batch_size, device=tensordict.device
            )
        tensordict, tensordict_ = self._post_step_mdp_hooks(tensordict, tensordict_)
        return tensordict, self.maybe_reset(tensordict_)

    def _mdp_plan(self) -> tuple[frozenset, tuple, tuple] | None:
        """``(keys left out of the root, keys taken from the root, keys taken from
        "next")`` of the env's ``step_mdp``, read once per output spec; ``None`` where
        the flat copy does not apply."""
        output_spec = self.output_spec
        plan = self.__dict__.get("_lesr_mdp_plan")
        if plan is None or plan[0] is not output_spec:
            plan = (output_spec, _flat_mdp_plan(self))
            self.__dict__["_lesr_mdp_plan"] = plan
        return plan[1]

    def _base_input(self, base: EnvBase, tensordict: TensorDictBase) -> TensorDictBase:
        """The step input the base env reads: for a batched env, only its input keys.

        A batched env splits its input into one tensordict per sub-env, entry by
        entry; the chain's own entries (source, features, joint state, sums) would
        make that several times dearer and the sub-envs do not read them.
        """
        if not isinstance(base, BatchedEnvBase):
            return tensordict
        input_spec = base.input_spec
        plan = self.__dict__.get("_lesr_input_plan")
        if plan is None or plan[0] is not input_spec:
            keys = [
                *base.full_action_spec.keys(True, True),
                *base.full_state_spec.keys(True, True),
            ]
            plan = (input_spec, keys)
            self.__dict__["_lesr_input_plan"] = plan
        return tensordict.select(*plan[1], strict=False)

    def _complete_base_done(self, base: EnvBase, data: TensorDictBase) -> None:
        done_spec = base.full_done_spec
        plan = self.__dict__.get("_lesr_done_plan")
        if plan is None or plan[0] is not done_spec:
            plan = (done_spec, _done_plan(base, done_spec))
            self.__dict__["_lesr_done_plan"] = plan
        keys = plan[1]
        if keys is None or type(data) is not TensorDict:
            base._complete_done(done_spec, data)
            return
        ndim = done_spec.ndim
        lead = tuple(data.batch_size[:-ndim] if ndim else data.batch_size)
        for key, shape in keys:
            value = data._get_str(key, None)
            if value is None:
                # A missing done entry: torchrl's completion (done <-> terminated).
                base._complete_done(done_spec, data)
                return
            full = (*lead, *shape) if lead else shape
            if value.shape != full:
                data.set(key, value.reshape(full))

    def rand_action(self, tensordict: TensorDictBase | None = None) -> TensorDictBase:
        """``EnvBase.rand_action``, the random phase's action: for a single action entry
        the same draw of its spec's ``rand`` written straight into ``tensordict``
        (``Composite.rand`` builds a ``TensorDict`` through ``from_dict`` on every call,
        which costs more than the env step it feeds)."""
        if tensordict is None or not self.batch_locked:
            return super().rand_action(tensordict)
        spec = self.input_spec["full_action_spec"]
        plan = self.__dict__.get("_lesr_rand_plan")
        if plan is None or plan[0] is not spec:
            keys = list(spec.keys())
            leaf = spec[keys[0]] if len(keys) == 1 else None
            lean = leaf is not None and not isinstance(leaf, Composite) and isinstance(keys[0], str)
            plan = (spec, keys[0] if lean else None, leaf if lean else None)
            self.__dict__["_lesr_rand_plan"] = plan
        _, key, leaf = plan
        if key is None or tensordict.batch_size != self.batch_size:
            return super().rand_action(tensordict)
        fast_setter(tensordict)(key, leaf.rand(torch.Size([])))
        return tensordict

    @property
    def device(self) -> torch.device | None:
        # Read once per output spec (the rollout asks every step); a transform that
        # moves the env (appended or inserted) empties the spec cache.
        spec = self.__dict__.get("_output_spec")
        cached = self.__dict__.get("_lesr_device")
        if spec is not None and cached is not None and cached[0] is spec:
            return cached[1]
        device = TransformedEnv.device.fget(self)
        if spec is not None:
            self.__dict__["_lesr_device"] = (spec, device)
        return device

    def _post_step_mdp_hooks(
        self, tensordict: TensorDictBase, tensordict_: TensorDictBase
    ) -> tuple[TensorDictBase, TensorDictBase]:
        modules = self._modules
        transform, base = modules["_transform"], modules["base_env"]
        if not _default_post_step_hooks(transform):
            tensordict, tensordict_ = transform._post_step_mdp_hooks(tensordict, tensordict_)
        if base is not None and base._post_step_mdp_hooks is not None:
            tensordict, tensordict_ = base._post_step_mdp_hooks(tensordict, tensordict_)
        return tensordict, tensordict_

    def _spec_plan(self) -> tuple[Composite, torch.Size, list]:
        """``(output spec, batch size, [(reward key, shape)])``, read once per spec."""
        output_spec = self.output_spec
        plan = self.__dict__.get("_lesr_reward_plan")
        if plan is None or plan[0] is not output_spec:
            reward_spec = output_spec["full_reward_spec"]
            shapes = []
            for key in self.reward_keys:
                shape = tuple(reward_spec[key].shape)
                # EnvBase does not check a reward of variable (or empty) shape.
                shapes.append((key, shape, all(s > 0 for s in shape)))
            plan = (output_spec, self.batch_size, shapes)
            self.__dict__["_lesr_reward_plan"] = plan
        return plan

    def _assert_tensordict_shape(self, tensordict: TensorDictBase) -> None:
        batch_size = self._spec_plan()[1]
        if (
            self._modules["base_env"].batch_locked or batch_size != ()
        ) and tensordict.batch_size != batch_size:
            raise RuntimeError(
                f"Expected a tensordict with shape==env.batch_size, "
                f"got {tensordict.batch_size} and {batch_size}"
            )

    def _step_proc_data(self, next_tensordict_out: TensorDictBase) -> TensorDictBase:
        if self._modules["base_env"].run_type_checks:
            return super()._step_proc_data(next_tensordict_out)
        _, batch_size, shapes = self._spec_plan()
        dims = len(batch_size)
        batch = next_tensordict_out.batch_size
        lead = tuple(batch[:-dims] if dims else batch)
        lead_checked = all(s > 0 for s in lead)
        plain = type(next_tensordict_out) is TensorDict
        for key, shape, checked in shapes:
            if not (checked and lead_checked):
                continue
            expected = (*lead, *shape) if lead else shape
            if plain and isinstance(key, str):
                reward = next_tensordict_out._get_str(key, None)
                if reward is None:
                    reward = next_tensordict_out.get(key)  # the KeyError naming the key
            else:
                reward = next_tensordict_out.get(key)
            if reward.shape != expected:
                next_tensordict_out.set(key, reward.view(expected))
        # TransformedEnv._complete_done is a no-op: the base env's is done in _step.
        return next_tensordict_out


_DEFAULT_POST_STEP_HOOKS = Transform._post_step_mdp_hooks


def _default_post_step_hooks(transform: Transform) -> bool:
    """Whether ``transform`` (and, for a ``Compose``, each of its transforms) keeps
    the no-op post-step-mdp hook, so that calling it can be skipped."""
    if isinstance(transform, Compose):
        return all(
            type(t)._post_step_mdp_hooks is _DEFAULT_POST_STEP_HOOKS
            for t in transform._modules["transforms"]
        )
    return type(transform)._post_step_mdp_hooks is _DEFAULT_POST_STEP_HOOKS


def _mdp_value(value: Any, clone_non_tensor: bool = False) -> Any:
    """An entry as ``_StepMDP`` puts it in the next input: a tensor as is, a nested
    tensordict as a shallow copy, a non-tensor cloned when taken by key."""
    if isinstance(value, torch.Tensor):
        return value
    if clone_non_tensor and is_non_tensor(value):
        return value.clone()
    return value.copy() if is_tensor_collection(value) else value


def _flat_mdp_plan(env: EnvBase) -> tuple[frozenset, tuple, tuple] | None:
    """The key sets of ``env``'s own ``_StepMDP`` (keep_other, rewards left out, done
    and action kept: ``step_and_maybe_reset``'s) when every key is a string at the top
    level; ``None`` on an untested version or for nested keys."""
    if not _versions.internals_tested():
        return None
    mdp = env._step_mdp
    if not (mdp.keep_other and mdp._allow_absent_keys):
        return None
    trees = (mdp.exclude_from_root, mdp.keys_from_root, mdp.keys_from_next)
    if any(value is not None for tree in trees for value in tree.values()):
        return None
    excluded, from_root, from_next = (tuple(tree) for tree in trees)
    return frozenset(excluded), from_root, from_next


def _done_plan(base: EnvBase, done_spec: Composite) -> list[tuple[str, tuple[int, ...]]] | None:
    """``(key, shape)`` of each done entry when the fast completion applies, else None."""
    if type(base)._complete_done.__func__ is not _ENV_COMPLETE_DONE:
        return None
    plan = []
    for key, spec in done_spec.items():
        if not isinstance(key, str) or isinstance(spec, Composite):
            return None
        plan.append((key, tuple(spec.shape)))
    return plan


def rebuild_parent(compose: Compose, final_transform: Transform) -> tuple[Any, Any]:
    """What ``Compose._rebuild_up_to`` returns (the env a transform of ``compose``
    sees: the env holding the chain with every transform before it), built flat.

    torchrl 0.14's own rebuild fails for a ``Compose`` nested two deep or more when
    nothing precedes it at some level (``IndexError`` from an empty ``Compose``), so
    a ``RewardSum`` of the stock chain inside the user's ``Compose`` inside another
    could not find its reward spec. Here the transforms before ``final_transform``
    are gathered through the enclosing ``Compose`` objects (a sequence of transforms
    is the same chain however it is nested) and cloned onto the base env, as torchrl
    clones them.
    """
    env = compose.container
    if env is None:
        return None, None
    before: list[Transform] = []
    child: Transform = final_transform
    holder: Any = compose
    while isinstance(holder, Compose):
        transforms = list(holder.transforms)
        before[:0] = transforms[: transforms.index(child)]
        child, ref = holder, holder.__dict__.get("_container")
        holder = ref() if ref is not None else None
    out = TransformedEnv(env.base_env, auto_unwrap=False)
    for transform in _leaves(before):
        transform = transform.clone()
        transform.reset_parent()
        out.append_transform(transform)
    return out, out.transform


class FlatRebuildCompose(Compose):
    """A ``Compose`` whose transforms find their parent env where torchrl's rebuild
    fails: ``Compose._rebuild_up_to`` is :func:`rebuild_parent` on the tested versions,
    torchrl's own elsewhere. The base of both task chains (fused and stock), so that a
    ``RewardSum`` inside them finds its reward spec however deep they are nested."""

    def _rebuild_up_to(self, final_transform: Transform) -> Any:
        if _versions.internals_tested():
            return rebuild_parent(self, final_transform)
        return super()._rebuild_up_to(final_transform)


def _leaves(transforms: list[Transform]) -> list[Transform]:
    out: list[Transform] = []
    for t in transforms:
        out.extend(_leaves(list(t.transforms)) if isinstance(t, Compose) else [t])
    return out

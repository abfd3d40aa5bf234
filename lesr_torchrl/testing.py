"""torchrl's transform test contract as helpers to call from your own tests.

torchrl tests each of its transforms against one contract (the ``TransformBase`` class
of its test suite): the transformed env passes ``check_env_specs`` alone, inside a
``SerialEnv`` / ``ParallelEnv`` and on top of one; the transform works without an env,
inside a ``Compose``, before a module, in a replay buffer; its inverse does what it
says. :class:`TransformContract` runs those eleven checks on any transform and env
you hand it, with one addition that makes them exact: every offline use (no env,
``Compose``, module, replay buffer) is compared value for value with what the
transform writes in the env for the same transitions. :func:`check_pair` runs the
contract on a task's LESR chain for your pair of functions, fused and stock.

Examples:
    >>> import numpy as np
    >>> from torchrl.testing.mocking_classes import ContinuousActionVecMockEnv
    >>> from lesr_torchrl.transforms import SourceState, StateRepresentation
    >>> from torchrl.envs import Compose
    >>> contract = TransformContract(
    ...     ContinuousActionVecMockEnv,
    ...     lambda: Compose(
    ...         SourceState(),
    ...         StateRepresentation(
    ...             lambda s: np.concatenate([s, [s @ s]]), source_dim=7, n_features=1
    ...         ),
    ...     ),
    ... )
    >>> contract.single_trans_env_check()["joint_state"].shape
    torch.Size([5, 8])
    >>> contract.transform_rb()  # the buffer's samples equal the env's transitions
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.data import LazyTensorStorage, ReplayBuffer, TensorDictReplayBuffer
from torchrl.envs import (
    Compose,
    EnvBase,
    ParallelEnv,
    SerialEnv,
    StepCounter,
    Transform,
    TransformedEnv,
)
from torchrl.envs.utils import check_env_specs

__all__ = ["CONTRACT", "ContractError", "TransformContract", "check_pair"]

# The eleven methods of torchrl's TransformBase, in its order.
CONTRACT = (
    "single_trans_env_check",
    "serial_trans_env_check",
    "parallel_trans_env_check",
    "trans_serial_env_check",
    "trans_parallel_env_check",
    "transform_no_env",
    "transform_compose",
    "transform_env",
    "transform_model",
    "transform_rb",
    "transform_inverse",
)


class ContractError(AssertionError):
    """A check of the contract failed; the message names the check and the key."""


def _default_start_method() -> str:
    # As torchrl's own tests (maybe_fork_ParallelEnv): fork where the platform has it.
    return "fork" if sys.platform.startswith("linux") else "spawn"


@dataclass
class TransformContract:
    """torchrl's eleven transform checks for the transform ``make_transform`` builds,
    on the env ``make_env`` builds.

    Each check builds what it needs afresh (a transform can belong to one env only).
    The offline checks replay the actions of a seeded rollout of the transformed env
    on the bare env (``make_env()`` alone), apply the transform to those raw
    transitions and compare every entry with the transformed env's; keys the
    transform writes only in an env (a running sum over an episode) are listed in
    ``env_only_keys`` and must then be absent offline.

    Args:
        make_env: builds the env the transform goes on (a fresh one per call).
        make_transform: builds the transform (a fresh one per call).
        steps: rollout length of each check.
        num_envs: sub-envs of the batched checks.
        seed: the envs' seed (and the actions' generator's).
        env_only_keys: keys written in an env and not offline.
        mp_start_method: ``ParallelEnv``'s start method (default: ``fork`` on Linux, as
            torchrl's tests; ``spawn`` elsewhere).
        atol: tolerance of the value comparisons (0: bit for bit).
    """

    make_env: Callable[[], EnvBase]
    make_transform: Callable[[], Transform]
    steps: int = 5
    num_envs: int = 2
    seed: int = 0
    env_only_keys: Sequence[str | tuple[str, ...]] = ()
    mp_start_method: str | None = None
    atol: float = 0.0

    def __post_init__(self) -> None:
        # A transform belongs to one env, so each check builds its own: the contract
        # takes what builds them, not a built env or transform.
        for name, value, kind in (
            ("make_env", self.make_env, EnvBase),
            ("make_transform", self.make_transform, Transform),
        ):
            if isinstance(value, kind) or not callable(value):
                raise TypeError(
                    f"{name} must build a fresh {kind.__name__} on each call (a function or "
                    f"class, e.g. lambda: ...), not {type(value).__name__}"
                )
        for name in ("steps", "num_envs"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"{name} must be an int >= 1, got {value!r}")

    # -- the env checks ------------------------------------------------------------
    def _transformed(self) -> TransformedEnv:
        return TransformedEnv(self.make_env(), self.make_transform())

    def _check_env(self, env: EnvBase, name: str) -> TensorDictBase:
        """``check_env_specs``, a reset that carries every observation entry with its
        spec's shape (a reset that skips the transform shows here), and a rollout."""
        try:
            env.set_seed(self.seed)
            reset = env.reset()
            for key, spec in env.full_observation_spec.items(True, True):
                value = reset.get(key, None)
                if value is None:
                    raise ContractError(f"{name}: reset() wrote no {key!r} (it is in the spec)")
                if value.shape != spec.shape:
                    raise ContractError(
                        f"{name}: reset() wrote {key!r} of shape {tuple(value.shape)}, the "
                        f"spec says {tuple(spec.shape)}"
                    )
            try:
                check_env_specs(env, seed=None)
            except Exception as err:
                raise ContractError(
                    f"{name}: check_env_specs failed: {type(err).__name__}: {err}"
                ) from err
            rollout = env.rollout(self.steps)
            if rollout.shape[-1] < 1:
                raise ContractError(f"{name}: the rollout has no step")
            return rollout
        finally:
            if not env.is_closed:
                env.close()

    def single_trans_env_check(self) -> TensorDictBase:
        """``TransformedEnv(env, transform)`` passes ``check_env_specs``; its rollout."""
        return self._check_env(self._transformed(), "single_trans_env_check")

    def serial_trans_env_check(self) -> TensorDictBase:
        """``SerialEnv(N, lambda: TransformedEnv(env, transform))`` passes."""
        env = SerialEnv(self.num_envs, self._transformed)
        return self._check_env(env, "serial_trans_env_check")

    def parallel_trans_env_check(self) -> TensorDictBase:
        """``ParallelEnv(N, lambda: TransformedEnv(env, transform))`` passes."""
        env = ParallelEnv(self.num_envs, self._transformed, mp_start_method=self._start())
        return self._check_env(env, "parallel_trans_env_check")

    def trans_serial_env_check(self) -> TensorDictBase:
        """``TransformedEnv(SerialEnv(N, env), transform)`` passes."""
        env = TransformedEnv(SerialEnv(self.num_envs, self.make_env), self.make_transform())
        return self._check_env(env, "trans_serial_env_check")

    def trans_parallel_env_check(self) -> TensorDictBase:
        """``TransformedEnv(ParallelEnv(N, env), transform)`` passes."""
        base = ParallelEnv(self.num_envs, self.make_env, mp_start_method=self._start())
        env = TransformedEnv(base, self.make_transform())
        return self._check_env(env, "trans_parallel_env_check")

    def _start(self) -> str:
        return self.mp_start_method or _default_start_method()

    def transform_env(self) -> TensorDictBase:
        """On the env, reset and step each checked on their own: the reset writes the
        transform's entries, a step writes them under ``"next"``, and a rollout's
        first state is the reset's."""
        env = self._transformed()
        try:
            env.set_seed(self.seed)
            reset = env.reset()
            written = _written(self._raw_reset(), reset)
            if not written:
                raise ContractError("transform_env: reset() wrote nothing the bare env lacks")
            step = env.step(env.rand_action(reset.clone()))
            missing = [k for k in written if k not in step["next"].keys(True, True)]
            if missing:
                raise ContractError(f"transform_env: a step wrote no {missing} under 'next'")
            return step
        finally:
            env.close()

    def _raw_reset(self) -> TensorDictBase:
        env = self.make_env()
        try:
            env.set_seed(self.seed)
            return env.reset()
        finally:
            env.close()

    # -- the offline checks ----------------------------------------------------------
    def transitions(self) -> tuple[TensorDictBase, TensorDictBase]:
        """``(raw, online)``: the same seeded transitions from the bare env and from
        the transformed env (the actions drawn once and replayed on both)."""
        env = self._transformed()
        try:
            with torch.random.fork_rng():
                torch.manual_seed(self.seed)
                actions = [env.full_action_spec.rand() for _ in range(self.steps)]
                online = self._replay(env, actions)
        finally:
            env.close()
        base = self.make_env()
        try:
            with torch.random.fork_rng():
                raw = self._replay(base, actions[: online.shape[-1]])
        finally:
            base.close()
        return raw, online

    def _replay(self, env: EnvBase, actions: list[TensorDictBase]) -> TensorDictBase:
        """A seeded rollout of ``env`` taking ``actions`` (the global generator seeded
        too, for envs that draw from it)."""
        replay = iter(actions)
        torch.manual_seed(self.seed)
        env.set_seed(self.seed)
        return env.rollout(len(actions), lambda td: td.update(next(replay)))

    def _compare(self, name: str, offline: TensorDictBase, online: TensorDictBase) -> None:
        env_only = {_key(k) for k in self.env_only_keys}
        env_only |= {("next", *k) for k in env_only}
        want = {_key(k) for k in online.keys(True, True)} - env_only
        have = {_key(k) for k in offline.keys(True, True)}
        if have != want:
            raise ContractError(
                f"{name}: offline the keys differ from the env's: missing "
                f"{sorted(want - have)}, extra {sorted(have - want)}"
            )
        for key in sorted(want):
            a, b = offline.get(key), online.get(key)
            if a.shape != b.shape or a.dtype != b.dtype:
                raise ContractError(
                    f"{name}: {key!r} is {a.dtype} {tuple(a.shape)} offline, {b.dtype} "
                    f"{tuple(b.shape)} in the env"
                )
            if a.is_floating_point():
                ok = torch.allclose(a, b, atol=self.atol, rtol=0.0, equal_nan=True)
            else:
                ok = torch.equal(a, b)
            if not ok:
                raise ContractError(f"{name}: {key!r} differs offline from the env's value")

    def transform_no_env(self) -> None:
        """``transform(raw transitions)`` equals the env's transitions."""
        raw, online = self.transitions()
        self._compare("transform_no_env", self.make_transform()(raw), online)

    def transform_compose(self) -> None:
        """Inside a ``Compose`` offline (equal to the env's), and in an env nested in a
        ``Compose`` with a stock neighbour on either side."""
        raw, online = self.transitions()
        self._compare("transform_compose", Compose(self.make_transform())(raw), online)
        for name, chain in (
            ("first", lambda: Compose(Compose(self.make_transform()), StepCounter())),
            ("last", lambda: Compose(StepCounter(), Compose(self.make_transform()))),
        ):
            env = TransformedEnv(self.make_env(), chain())
            self._check_env(env, f"transform_compose ({name} in a Compose)")

    def transform_model(self) -> None:
        """Before a module (``nn.Sequential(transform, nn.Identity())``)."""
        raw, online = self.transitions()
        model = nn.Sequential(self.make_transform(), nn.Identity())
        self._compare("transform_model", model(raw), online)

    def transform_rb(self) -> None:
        """As a replay buffer's transform (``ReplayBuffer`` and
        ``TensorDictReplayBuffer``): raw transitions stored, their reading and a random
        sample equal to the env's transitions."""
        raw, online = self.transitions()
        n = raw.shape[-1]
        for rb_cls in (ReplayBuffer, TensorDictReplayBuffer):
            rb = rb_cls(storage=LazyTensorStorage(n), transform=self.make_transform())
            rb.extend(raw.clone())
            # TensorDictReplayBuffer writes its own "index" entry: not the transform's.
            read = rb[:].exclude("index")
            self._compare(f"transform_rb ({rb_cls.__name__}[:])", read, online)
            sample, info = rb.sample(max(1, n // 2), return_info=True)
            index = torch.as_tensor(info["index"]).reshape(-1)
            sample = sample.exclude("index")
            self._compare(f"transform_rb ({rb_cls.__name__}.sample)", sample, online[index])
            again = rb[:].exclude("index")  # the stored raw transitions are intact
            self._compare(f"transform_rb ({rb_cls.__name__}, read twice)", again, online)

    def transform_inverse(self) -> None:
        """A transform without an inverse leaves what goes in untouched (``inv`` is the
        identity: the base env gets the action as given); one with an inverse writes
        its ``out_keys_inv``."""
        raw, _ = self.transitions()
        t = self.make_transform()
        before = raw.clone()
        out = t.inv(raw.clone())
        keys_inv = [_key(k) for k in getattr(t, "out_keys_inv", ())]
        if not keys_inv:
            self._compare("transform_inverse", out, before)
            return
        missing = [k for k in keys_inv if k not in {_key(x) for x in out.keys(True, True)}]
        if missing:
            raise ContractError(f"transform_inverse: inv wrote no {missing}")

    def check_all(self) -> list[str]:
        """Runs the eleven checks; the names of those that passed (all, or it raises)."""
        for name in CONTRACT:
            getattr(self, name)()
        return list(CONTRACT)


def _key(key: str | tuple[str, ...]) -> tuple[str, ...]:
    return (key,) if isinstance(key, str) else tuple(key)


def _written(raw: TensorDictBase, transformed: TensorDictBase) -> list[tuple[str, ...]]:
    """The entries ``transformed`` has that ``raw`` lacks, or holds other values in."""
    out = []
    for key in transformed.keys(True, True):
        value = raw.get(key, None)
        if value is None or value.shape != transformed.get(key).shape:
            out.append(_key(key))
        elif not torch.equal(value, transformed.get(key)):
            out.append(_key(key))
    return out


def check_pair(
    task,
    code,
    *,
    modes: Sequence[str] = ("lesr",),
    fused: Sequence[bool] = (True, False),
    checks: Sequence[str] = CONTRACT,
    steps: int = 5,
) -> dict[tuple[str, bool], list[str]]:
    """The transform contract on a task's LESR chain for a pair of functions.

    Checks the pair first (``check_code``: a rejected pair raises
    :class:`ContractError` with the checker's reason), then runs ``checks`` of
    :class:`TransformContract` on ``lesr_transforms(task, pair, mode=m, fused=f)`` and
    the task's base env for every mode and chain, the episode sums as the env-only
    keys.

    Args:
        task: a task or its id.
        code: the pair's source text, or a ``CheckedCode``.
        modes: the modes to check (see ``lesr_torchrl.transforms.MODES``).
        fused: the chains to check (the fused one, torchrl's stock composition).
        checks: which of :data:`CONTRACT` to run.
        steps: rollout length.

    Returns:
        ``{(mode, fused): [checks passed]}``.

    Examples:
        >>> from pathlib import Path
        >>> code = Path("examples/swimmer_pair.py").read_text()
        >>> check_pair("Swimmer-v5", code, checks=["transform_rb"])
        {('lesr', True): ['transform_rb'], ('lesr', False): ['transform_rb']}
    """
    from lesr_torchrl.codegen import check_code
    from lesr_torchrl.codegen.types import CheckedCode
    from lesr_torchrl.tasks import get_task
    from lesr_torchrl.transforms import lesr_transforms, make_base_env

    task = get_task(task) if isinstance(task, str) else task
    if not isinstance(code, CheckedCode):
        verdict = check_code(code, task)
        if not verdict.accepted:
            raise ContractError(f"the pair is rejected by the checker: {verdict.reason}")
        code = verdict.checked
    unknown = [c for c in checks if c not in CONTRACT]
    if unknown:
        raise ValueError(f"unknown checks {unknown}; choose from {', '.join(CONTRACT)}")
    report = {}
    for mode in modes:
        for f in fused:
            contract = TransformContract(
                lambda: make_base_env(task),
                lambda m=mode, f=f: lesr_transforms(task, code, mode=m, fused=f),
                steps=steps,
                env_only_keys=("episode_extrinsic_reward", "episode_intrinsic_reward"),
            )
            for name in checks:
                getattr(contract, name)()
            report[(mode, f)] = list(checks)
    return report

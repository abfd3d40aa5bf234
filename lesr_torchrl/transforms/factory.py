"""The LESR transform chain for a task and a validated pair, and the env that carries it.

Modes (the paper's ablations); every mode writes the same keys, so baseline and LESR
runs share one code path:

============== ================= =================================== =================
mode           policy reads      training ``reward``                 ``r_i`` computed
============== ================= =================================== =================
lesr           ``joint_state``   ``r + w * r_i``                     yes
no_intrinsic   ``joint_state``   ``r`` (w = 0, "Ours w/o IR")        yes, logged
no_state       ``source_state``  ``r + w * r_i`` ("Ours w/o SR")     yes
intrinsic_only ``joint_state``   ``r_i`` ("Directly Intrinsic")      yes
drop_source    ``lesr_features`` ``r + w * r_i`` (Figure "drop src") yes
baseline       ``joint_state``   ``r`` (``joint_state == s``)        no (0)
============== ================= =================================== =================

``intrinsic_only`` trains on the LLM reward as the only signal, unscaled
(``reward = r_i``): the paper's "Directly Intrinsic" trains "without extrinsic reward";
scaling by a constant w would only rescale TD3's targets.

The task's own env (:func:`make_base_env`, and the check a chain runs on the env it is
put on) is built in :mod:`lesr_torchrl.transforms._base_env`.
"""

from __future__ import annotations

import functools
from typing import Any

from tensordict import TensorDictBase
from torchrl.data import Composite
from torchrl.envs import EnvBase, ParallelEnv, SerialEnv, TransformedEnv
from torchrl.envs.transforms import CatTensors, Compose, RewardSum, Transform

from lesr_torchrl.choices import MODES  # declared once
from lesr_torchrl.codegen.types import CheckedCode
from lesr_torchrl.tasks.base import Task
from lesr_torchrl.transforms._base_env import _check_base_env, _make_base, make_base_env
from lesr_torchrl.transforms._internals import (
    FlatRebuildCompose,
    LesrEnv,
    container_of,
    resolve_fused,
    sub_envs,
)
from lesr_torchrl.transforms.chain import LesrCompose, LesrTransform
from lesr_torchrl.transforms.episodes import EpisodeBatch
from lesr_torchrl.transforms.reward import IntrinsicReward
from lesr_torchrl.transforms.state import SourceState, StateRepresentation, on_states

__all__ = [
    "MODES",
    "call_limit_s",
    "function_callers",
    "lesr_transforms",
    "make_base_env",
    "make_env",
    "make_eval_env",
    "nonfinite_counts",
    "policy_key",
]

_POLICY_KEYS = {"no_state": "source_state", "drop_source": "lesr_features"}


def policy_key(mode: str) -> str:
    """The key the policy and the critic read for ``mode``.

    Args:
        mode: one of :data:`MODES`.

    Examples:
        >>> policy_key("lesr"), policy_key("no_state"), policy_key("baseline")
        ('joint_state', 'source_state', 'joint_state')
    """
    _check_mode(mode)
    return _POLICY_KEYS.get(mode, "joint_state")


def _check_mode(mode: str) -> None:
    if mode not in MODES:
        raise ValueError(f"unknown mode {mode!r}; choose one of {', '.join(MODES)}")


# The per-call limit derived from the checker's timing: a call this many times slower
# than the slowest checked call is a hang, not a slow state; never under MIN_CALL_LIMIT_S.
CALL_LIMIT_FACTOR = 1000.0
MIN_CALL_LIMIT_S = 1.0


def call_limit_s(code: CheckedCode | None, limit_s: float | None = None) -> float | None:
    """The per-call time limit of ``code``'s functions during training.

    ``limit_s=None`` derives it from the checker's timing: ``max(MIN_CALL_LIMIT_S,
    CALL_LIMIT_FACTOR x`` the slowest checked call of either function``)``; a number is
    used as it is, ``inf`` (or 0) means no limit.

    Examples:
        >>> from lesr_torchrl.codegen.types import CheckedCode
        >>> c = CheckedCode("", "t", 2, 3, 1, False, max_call_s=0.004)
        >>> call_limit_s(c), call_limit_s(c, 0.5), call_limit_s(c, float("inf"))
        (4.0, 0.5, None)
    """
    if limit_s is not None:
        limit_s = float(limit_s)
        return None if limit_s <= 0 or limit_s == float("inf") else limit_s
    if code is None:
        return None
    # max_call_s: the slowest single call the checker measured (its medians for code
    # checked before that field existed).
    worst_s = float(code.max_call_s) or max(code.revise_state_us, code.intrinsic_reward_us) * 1e-6
    return max(MIN_CALL_LIMIT_S, CALL_LIMIT_FACTOR * worst_s)


def lesr_transforms(
    task: Task,
    code: CheckedCode | None,
    *,
    mode: str = "lesr",
    intrinsic_weight: float | None = None,
    call_limit: float | None = None,
    fused: bool | None = None,
) -> Compose:
    """The chain that turns a task's raw env into the LESR env.

    ``SourceState`` (flatten to ``"source_state"``, float32) -> ``StateRepresentation``
    (``"lesr_features"`` and ``"joint_state"``, source first) -> ``IntrinsicReward``
    (``"extrinsic_reward"``, ``"intrinsic_reward"``, training ``"reward"``, and the
    episode sums ``"episode_extrinsic_reward"``, ``"episode_intrinsic_reward"``), run
    as one :class:`~lesr_torchrl.transforms.LesrTransform` pass (same keys and values
    as ``Compose`` of the three) in a :class:`~lesr_torchrl.transforms.LesrCompose`
    (more transforms can be appended to it) on the torchrl / tensordict versions that
    chain was tested with, as torchrl's stock transforms elsewhere (``fused``). The
    functions are loaded here from ``code.code`` with
    :func:`lesr_torchrl.codegen.load_pair`, in the calling process.

    Append it to the task's own env, :func:`make_base_env`. When the chain is put on
    an env (``TransformedEnv(env, chain)``, ``env.append_transform(chain)``) it checks
    that env and refuses, in one line, an observation of another size than the task
    describes, a dict observation without the task's parts, and, for a task with its
    own reward (Walker2d-Jump), a base env that does not compute it: a plain
    ``GymEnv(task.env_id)`` would train on the wrong reward without a word.

    Args:
        task: the task (its ``obs_parts`` say how to flatten the observation).
        code: the validated pair; ``None`` only for ``mode="baseline"`` (ignored there).
        mode: one of :data:`MODES` (see the module docstring).
        intrinsic_weight: ``w``; defaults to ``task.intrinsic_weight``.
        call_limit: per-call time limit of the functions in seconds (see
            :func:`call_limit_s`: ``None`` derives it from the checker's timing, ``inf``
            means none). The intrinsic reward is bounded as the checker bounds it:
            ``|r_i| <= REWARD_BOUND`` (100), clamped and counted beyond.
        fused: ``True``: the one-pass :class:`~lesr_torchrl.transforms.LesrTransform`
            (an error on a torchrl / tensordict other than the tested versions, naming
            both ways out); ``False``: torchrl's stock composition of the small
            transforms, ``Compose(SourceState, StateRepresentation,
            CatTensors(sort=False), IntrinsicReward, RewardSum)`` (same keys and values,
            tested); ``None``: resolved as :func:`make_env` resolves it, fused on the
            tested versions, else stock (logged once).

    Examples:
        >>> from lesr_torchrl.tasks import get_task
        >>> from torchrl.envs import GymEnv, TransformedEnv
        >>> task = get_task("Swimmer-v5")
        >>> env = TransformedEnv(make_base_env(task), lesr_transforms(task, None, mode="baseline"))
        >>> env.reset()["joint_state"].shape
        torch.Size([8])
        >>> jump = get_task("Walker2d-Jump")
        >>> TransformedEnv(GymEnv("Walker2d-v5"), lesr_transforms(jump, None, mode="baseline"))
        Traceback (most recent call last):
        ...
        ValueError: task Walker2d-Jump trains on its own reward (lesr_torchrl.tasks.custom_rewards:walker_jump_reward) but GymEnv does not compute it; build the env with lesr_torchrl.make_base_env(task)
    """
    _check_mode(mode)
    fused = resolve_fused(fused)
    w = task.intrinsic_weight if intrinsic_weight is None else float(intrinsic_weight)
    d = task.source_dim
    source = SourceState(task.obs_parts)
    if mode == "baseline":
        return _chain(
            task,
            fused,
            source,
            StateRepresentation(None, source_dim=d, n_features=0, joint_key=_joint(fused)),
            IntrinsicReward(None, intrinsic_weight=0.0, episode_keys=_episodes(fused)),
        )
    if code is None:
        raise ValueError(
            f"mode {mode!r} needs a validated pair of functions; pass the CheckedCode "
            f"from check_code/check_answer, or use mode='baseline'"
        )
    if code.source_dim != d:
        raise ValueError(
            f"the code was validated for a source state of {code.source_dim} dims but "
            f"task {task.id} has {d}; validate it on this task with check_code"
        )
    from lesr_torchrl.codegen import load_pair
    from lesr_torchrl.codegen.check import REWARD_BOUND

    revise_state, intrinsic_reward = load_pair(code.code, batched=code.batched)
    limit = call_limit_s(code, call_limit)
    extrinsic_weight, weight = {
        "no_intrinsic": (1.0, 0.0),
        "intrinsic_only": (0.0, 1.0),
    }.get(mode, (1.0, w))
    return _chain(
        task,
        fused,
        source,
        StateRepresentation(
            revise_state,
            source_dim=d,
            n_features=code.n_features,
            batched=code.batched,
            call_limit_s=limit,
            joint_key=_joint(fused),
        ),
        IntrinsicReward(
            intrinsic_reward,
            intrinsic_weight=weight,
            extrinsic_weight=extrinsic_weight,
            batched=code.batched,
            reward_bound=REWARD_BOUND,
            call_limit_s=limit,
            episode_keys=_episodes(fused),
        ),
    )


_JOINT_KEY = "joint_state"
_EPISODE_KEYS = ("episode_extrinsic_reward", "episode_intrinsic_reward")


def _joint(fused: bool) -> str | None:
    # The stock chain builds the joint state with CatTensors.
    return _JOINT_KEY if fused else None


def _episodes(fused: bool) -> tuple[str, str] | None:
    # The stock chain sums the episodes with RewardSum.
    return _EPISODE_KEYS if fused else None


def _chain(
    task: Task,
    fused: bool,
    source: SourceState,
    representation: StateRepresentation,
    reward: IntrinsicReward,
) -> Compose:
    if fused:
        return _TaskChain(task, LesrTransform(source, representation, reward))
    parts = [source.out_keys[0]]
    if representation.features_key is not None:
        parts.append(representation.features_key)
    return _StockTaskChain(
        task,
        source,
        representation,
        CatTensors(parts, _JOINT_KEY, del_keys=False, sort=False),
        reward,
        RewardSum(
            in_keys=[reward.extrinsic_key, reward.intrinsic_key], out_keys=list(_EPISODE_KEYS)
        ),
    )


class _TaskCheck:
    """Checks the env a task's chain is put on.

    The check runs when the chain gets its container (``set_container``: on
    ``TransformedEnv(env, chain)`` and on ``append_transform``) and again when the
    env computes its specs, which also covers a chain inside a ``Compose`` that was
    put on an env later; it costs nothing per step.
    """

    def __init__(self, task: Task, *transforms: Transform):
        super().__init__(*transforms)
        self.__dict__["_lesr_task"] = task

    def set_container(self, container: Transform | EnvBase) -> None:
        super().set_container(container)
        try:
            parent = self.parent
        except IndexError:
            # torchrl 0.14 cannot rebuild the parent of a Compose nested first in
            # another; transform_output_spec checks the env then.
            parent = None
        if parent is not None:
            _check_base_env(self.__dict__["_lesr_task"], parent)

    def transform_output_spec(self, output_spec: Composite) -> Composite:
        env = container_of(self)
        _check_base_env(self.__dict__["_lesr_task"], env, output_spec["full_observation_spec"])
        return super().transform_output_spec(output_spec)


class _TaskChain(_TaskCheck, LesrCompose):
    """The task's fused chain: a :class:`LesrCompose` that checks the env it is put on."""


class _StockTaskChain(_TaskCheck, FlatRebuildCompose):
    """The task's stock chain: a torchrl ``Compose`` that checks the env it is put on.

    Without an env (``forward``: a replay buffer's transform, a module) it does what
    the fused chain does: both states of a transition revised (torchrl's
    ``CatTensors`` reads one level, so it runs on each), the step rewards written, and
    no episode sums (``RewardSum`` sums along a trajectory, which a sampled transition
    is not), in a shallow copy: the input is not changed. Its ``RewardSum`` finds its
    reward spec where torchrl's rebuild of the parent fails (``FlatRebuildCompose``).
    """

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        for t in self.transforms:
            if isinstance(t, RewardSum):
                continue
            if isinstance(t, CatTensors):
                tensordict = on_states(tensordict, t.in_keys, t)
            else:
                tensordict = t(tensordict)
        return tensordict


def make_env(
    task: Task | str,
    code: CheckedCode | None = None,
    *,
    mode: str = "lesr",
    intrinsic_weight: float | None = None,
    seed: int | None = None,
    num_envs: int = 1,
    parallel: bool = False,
    device: str = "cpu",
    call_limit: float | None = None,
    fused: bool | None = None,
) -> TransformedEnv:
    """A TorchRL env of the task with the LESR chain.

    One env is ``LesrEnv(make_base_env(task), lesr_transforms(...))``
    (:class:`~lesr_torchrl.transforms.LesrEnv`: a ``TransformedEnv`` with a leaner step,
    same results).
    With ``num_envs > 1`` the raw envs run in a ``SerialEnv``, or a ``ParallelEnv``
    when ``parallel`` (it spawns processes: guard your script with ``if __name__ ==
    "__main__":``), and the chain sits on top of it: the candidate's functions run in
    this process on the whole ``[num_envs, d]`` batch, in one call when the checker
    found them batch-safe (``code.batched``). Nothing of the candidate is pickled into
    the workers; they only build the raw env. Robotics tasks also write ``"success"``
    (float32 ``[1]``, from the task's success wrapper).

    Args:
        task: a task or its registry id.
        code: the validated pair (``None`` for the baseline).
        mode: one of :data:`MODES`.
        intrinsic_weight: ``w``; defaults to the task's.
        seed: seeds the env(s) with ``env.set_seed(seed)`` (torchrl gives sub-env 0
            ``seed`` and each next sub-env the seed its predecessor's ``set_seed`` returns).
        num_envs: number of sub-envs.
        parallel: ``ParallelEnv`` instead of ``SerialEnv`` when ``num_envs > 1``.
        device: the torch device of the env's tensors.
        call_limit: per-call time limit of the functions (see :func:`lesr_transforms`).
        fused: ``True``: the fused chain in a :class:`~lesr_torchrl.transforms.LesrEnv`
            on the base env's lean step (both tested equal to the stock pieces);
            ``False``: torchrl's stock ``GymWrapper``, ``TransformedEnv`` and
            transforms (:func:`lesr_transforms` with ``fused=False``); ``None``: fused on
            the torchrl / tensordict versions it was tested with, else stock.

    Examples:
        >>> env = make_env("Swimmer-v5", mode="baseline", seed=0)
        >>> td = env.rollout(3)
        >>> td["next", "extrinsic_reward"].shape, td["next", "intrinsic_reward"].sum().item()
        (torch.Size([3, 1]), 0.0)
    """
    if num_envs < 1:
        raise ValueError(f"num_envs must be >= 1, got {num_envs}")
    task, chain, fused = _task_chain(task, code, mode, intrinsic_weight, call_limit, fused)
    make = functools.partial(_make_base, task, device, fused)
    if num_envs == 1:
        base = make()
    else:
        batched_cls = ParallelEnv if parallel else SerialEnv
        base = batched_cls(num_envs, make, device=device)
    env = (LesrEnv if fused else TransformedEnv)(base, chain)
    if seed is not None:
        env.set_seed(seed)
    return env


def _task_chain(
    task: Task | str,
    code: CheckedCode | None,
    mode: str,
    intrinsic_weight: float | None,
    call_limit: float | None,
    fused: bool | None,
) -> tuple[Task, Compose, bool]:
    """The task (an id resolved), its chain and whether it is the fused one."""
    if isinstance(task, str):
        from lesr_torchrl.tasks import get_task

        task = get_task(task)
    _check_mode(mode)
    fused = resolve_fused(fused)
    chain = lesr_transforms(
        task,
        code,
        mode=mode,
        intrinsic_weight=intrinsic_weight,
        call_limit=call_limit,
        fused=fused,
    )
    return task, chain, fused


def make_eval_env(
    task: Task | str,
    code: CheckedCode | None = None,
    *,
    episodes: int,
    mode: str = "lesr",
    intrinsic_weight: float | None = None,
    device: str = "cpu",
    call_limit: float | None = None,
    fused: bool | None = None,
) -> TransformedEnv:
    """The env an evaluation plays its episodes in: the LESR chain on an
    :class:`~lesr_torchrl.transforms.episodes.EpisodeBatch` of ``episodes`` copies of
    the task's base env, for :func:`~lesr_torchrl.transforms.episodes.play_episodes`.

    Args:
        task: a task or its registry id.
        code: the validated pair (``None`` for the baseline).
        episodes: episodes played side by side (sub-envs).
        mode: one of :data:`MODES`.
        intrinsic_weight: ``w``; defaults to the task's.
        device: the torch device of the env's tensors.
        call_limit: per-call time limit of the functions (see :func:`lesr_transforms`).
        fused: as :func:`make_env`.

    Examples:
        >>> env = make_eval_env("Swimmer-v5", episodes=4, mode="baseline")
        >>> env.batch_size
        torch.Size([4])
    """
    task, chain, fused = _task_chain(task, code, mode, intrinsic_weight, call_limit, fused)
    batch = EpisodeBatch(functools.partial(_make_base, task, device, fused), episodes)
    return (LesrEnv if fused else TransformedEnv)(batch, chain)


def _transforms(obj: Any):
    """Every transform of an env's chains: through ``Compose``, ``TransformedEnv`` and
    the sub-envs of a ``SerialEnv`` (a ``ParallelEnv``'s workers are not reached)."""
    if isinstance(obj, Compose):
        for t in obj:
            yield from _transforms(t)
    elif isinstance(obj, Transform):
        yield obj
    elif isinstance(obj, TransformedEnv):
        yield from _transforms(obj.transform)
        yield from _transforms(obj.base_env)
    elif isinstance(obj, SerialEnv):
        for sub in sub_envs(obj):
            yield from _transforms(sub)


def function_callers(env: EnvBase | Transform) -> list[Any]:
    """The :class:`~lesr_torchrl.transforms._functions.FunctionCaller` of each candidate
    function in an env's chains: their counts of replaced values and the bounds they
    apply.

    Examples:
        >>> function_callers(make_env("Swimmer-v5", mode="baseline"))
        []
    """
    found: list[Any] = []
    for t in _transforms(env):
        if isinstance(t, LesrTransform):
            found.extend(c for c in (t._revise_state, t._intrinsic_reward) if c is not None)
        elif isinstance(t, StateRepresentation | IntrinsicReward) and t._caller is not None:
            found.append(t._caller)
    return found


def nonfinite_counts(env: EnvBase | Transform) -> dict[str, int]:
    """Non-finite feature / intrinsic values replaced by 0, summed over the env's chains.

    Walks a ``TransformedEnv`` (and its ``Compose``) and the sub-envs of a
    ``SerialEnv``. Envs from :func:`make_env` keep their chain in this process (on top
    of a ``ParallelEnv`` too), so the counts cover every sub-env. A chain you placed
    inside ``ParallelEnv`` workers yourself is not reached.

    Args:
        env: an env from :func:`make_env`, or a transform / ``Compose``.

    Examples:
        >>> nonfinite_counts(make_env("Swimmer-v5", mode="baseline"))
        {}
    """
    total: dict[str, int] = {}
    for t in _transforms(env):
        if hasattr(t, "nonfinite_counts"):
            for key, value in t.nonfinite_counts().items():
                total[key] = total.get(key, 0) + value
    return total

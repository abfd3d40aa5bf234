"""The LESR pieces as torchrl trainer configs: Hydra dataclasses in torchrl's style.

torchrl's configuration system (``torchrl.trainers.algorithms.configs``, its
``docs/source/reference/config.rst``) builds a whole training run, trainer included,
from YAML. The configs here add the LESR pieces to its groups, each a dataclass whose
``_target_`` is a plain factory of this module or of :mod:`lesr_torchrl.transforms`:

- ``transform/lesr``: :class:`LesrTransformConfig`, the chain of a task and a code
  file (:func:`make_lesr_transforms`);
- ``env/lesr_base_env``: :class:`LesrBaseEnvConfig`, the task's own env
  (:func:`~lesr_torchrl.make_base_env`);
- ``env/lesr_env``: :class:`LesrEnvConfig`, both at once (:func:`make_lesr_env`);
- ``hook/lipschitz_monitor``: :class:`LipschitzMonitorConfig`, the monitor as a
  trainer hook (:func:`make_lipschitz_monitor`).

:func:`register_configs` stores them in Hydra's ``ConfigStore`` (call it before
``@hydra.main`` runs, as ``examples/lesr_trainer/train.py`` does); then a YAML file picks
them as it picks torchrl's own: ``env@training_env: lesr_env``, ``hook@lipschitz:
lipschitz_monitor``, ``transform@training_env.transform: lesr`` on torchrl's
``transformed_env`` with ``env@training_env.base_env: lesr_base_env``. A code file is
checked with :func:`~lesr_torchrl.codegen.check_code` when the config is instantiated,
and a rejected one stops the run with the checker's reason.

Two OmegaConf resolvers size the networks from the task and the code file, so a YAML
file never spells a dimension: ``${lesr_policy_dim:TASK,CODE_PATH,MODE}`` (what the
policy reads: ``d + n`` for the joint state, ``d`` without the state representation)
and ``${lesr_critic_dim:TASK,CODE_PATH,MODE}`` (that plus the action's size, ``${lesr_action_dim:TASK}``); ``${lesr_policy_key:MODE}``
is the key they read. The file
is checked once per content for the resolvers and the env alike.

This module imports hydra, omegaconf and torchrl's configs (the ``hydra`` extra:
``pip install "lesr-torchrl[hydra]"``); ``import lesr_torchrl`` does not import it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, OmegaConf
from torchrl.trainers.algorithms.configs.envs import EnvConfig
from torchrl.trainers.algorithms.configs.hooks import HookConfig
from torchrl.trainers.algorithms.configs.transforms import TransformConfig

from lesr_torchrl.monitor.lipschitz import DEFAULT_EPS, DEFAULT_TAU

if TYPE_CHECKING:
    from torchrl.envs import TransformedEnv
    from torchrl.envs.transforms import Compose

    from lesr_torchrl.codegen.types import CheckedCode
    from lesr_torchrl.monitor import LipschitzMonitor
    from lesr_torchrl.tasks.base import Task

__all__ = [
    "LesrBaseEnvConfig",
    "LesrEnvConfig",
    "LesrTransformConfig",
    "LipschitzMonitorConfig",
    "checked_code_file",
    "make_lesr_env",
    "make_lesr_transforms",
    "make_lipschitz_monitor",
    "policy_input_dim",
    "register_configs",
]


@dataclass
class LesrTransformConfig(TransformConfig):
    """Hydra configuration of the LESR chain, :func:`make_lesr_transforms`.

    Put it on the task's own env (``lesr_base_env``), e.g. as the ``transform`` of
    torchrl's ``transformed_env``.

    Examples:
        >>> from hydra.utils import instantiate
        >>> chain = instantiate(LesrTransformConfig(task="Swimmer-v5", mode="baseline"))
        >>> type(chain).__name__
        '_TaskChain'
    """

    task: str = MISSING
    code_path: str | None = None
    mode: str = "lesr"
    intrinsic_weight: float | None = None
    call_limit: float | None = None
    fused: bool | None = None
    _target_: str = "lesr_torchrl.configs.make_lesr_transforms"

    def __post_init__(self) -> None:
        super().__post_init__()


@dataclass
class LesrBaseEnvConfig(EnvConfig):
    """Hydra configuration of the task's own env, :func:`~lesr_torchrl.make_base_env`.

    Examples:
        >>> from hydra.utils import instantiate
        >>> env = instantiate(LesrBaseEnvConfig(task="Hopper-v5", seed=0))
        >>> env.observation_spec["observation"].shape
        torch.Size([11])
    """

    task: str = MISSING
    seed: int | None = None
    device: str = "cpu"
    _target_: str = "lesr_torchrl.transforms.make_base_env"

    def __post_init__(self) -> None:
        super().__post_init__()


@dataclass
class LesrEnvConfig(EnvConfig):
    """Hydra configuration of a whole LESR env, :func:`make_lesr_env`: one node for a
    collector's ``create_env_fn`` (set ``_partial_: true`` there, as torchrl's trainer
    examples do for their env).

    Examples:
        >>> from hydra.utils import instantiate
        >>> env = instantiate(LesrEnvConfig(task="Hopper-v5", mode="baseline", seed=0))
        >>> env.reset()["joint_state"].shape
        torch.Size([11])
    """

    task: str = MISSING
    code_path: str | None = None
    mode: str = "lesr"
    intrinsic_weight: float | None = None
    seed: int | None = None
    num_envs: int = 1
    parallel: bool = False
    device: str = "cpu"
    call_limit: float | None = None
    fused: bool | None = None
    _target_: str = "lesr_torchrl.configs.make_lesr_env"

    def __post_init__(self) -> None:
        super().__post_init__()


@dataclass
class LipschitzMonitorConfig(HookConfig):
    """Hydra configuration of the :class:`~lesr_torchrl.monitor.LipschitzMonitor` as a
    trainer hook (:func:`make_lipschitz_monitor`): list it in the trainer's ``hooks``
    and it reads every collected batch and logs its ``stats()`` through the trainer's
    logger.

    Examples:
        >>> from hydra.utils import instantiate
        >>> monitor = instantiate(LipschitzMonitorConfig(task="Hopper-v5"))
        >>> monitor.names[:2], monitor.mode
        (['torso_z', 'torso_angle'], 'reward')
    """

    state_keys: list[str] = field(default_factory=lambda: ["source_state", "lesr_features"])
    reward_key: str = "extrinsic_reward"
    mode: str = "reward"
    gamma: float = 0.99
    tau: float = DEFAULT_TAU
    eps: float = DEFAULT_EPS
    task: str | None = None
    names: list[str] | None = None
    _target_: str = "lesr_torchrl.configs.make_lipschitz_monitor"

    def __post_init__(self) -> None:
        super().__post_init__()


def _task(task: Task | str) -> Task:
    from lesr_torchrl.tasks import get_task

    return get_task(task) if isinstance(task, str) else task


def checked_code_file(
    task: Task | str, code_path: str | Path | None, mode: str
) -> CheckedCode | None:
    """The pair in ``code_path``, checked on ``task`` with
    :func:`~lesr_torchrl.codegen.check_code`.

    A relative path is read from the directory the command was started in (also when
    Hydra runs the job in its output directory). ``mode="baseline"`` uses no pair and
    reads no file.

    Args:
        task: a task or its registry id.
        code_path: the file with ``revise_state`` and ``intrinsic_reward``, or ``None``.
        mode: one of :data:`~lesr_torchrl.transforms.factory.MODES`.

    Returns:
        The :class:`~lesr_torchrl.codegen.types.CheckedCode`; ``None`` for the baseline.

    Raises:
        ValueError: (one line) no file for a mode that needs a pair, or the checker's
            reason when it rejects the code.

    Examples:
        >>> checked_code_file("Swimmer-v5", None, "baseline") is None
        True
        >>> checked_code_file("Swimmer-v5", None, "lesr")
        Traceback (most recent call last):
        ...
        ValueError: mode 'lesr' needs a pair of functions: set code_path to a file defining revise_state and intrinsic_reward, or use mode=baseline
    """
    if mode == "baseline":
        return None
    if code_path is None:
        raise ValueError(
            f"mode {mode!r} needs a pair of functions: set code_path to a file defining "
            "revise_state and intrinsic_reward, or use mode=baseline"
        )
    from hydra.utils import to_absolute_path

    task = _task(task)
    path = Path(to_absolute_path(str(code_path)))
    if not path.is_file():
        raise ValueError(f"code_path {str(path)!r} is not a file")
    verdict = _check_text(task, path.read_text(encoding="utf-8"))
    if not verdict.accepted:
        # The reason is data (it quotes the code): kept as text, folded to one line.
        reason = " ".join(verdict.reason.split())
        raise ValueError(f"{path.name} was rejected on {task.id}: {reason}")
    return verdict.checked


_CHECKED: dict[tuple[str, str], Any] = {}


def _check_text(task: Task, code: str):
    """``check_code``'s verdict, once per task and text: the resolvers and the env
    factory of one run ask for the same file (keyed on the task's repr: a Task holds
    dicts, so it is not hashable)."""
    from lesr_torchrl.codegen import check_code

    key = (repr(task), code)
    if key not in _CHECKED:
        if len(_CHECKED) >= 16:
            _CHECKED.clear()
        _CHECKED[key] = check_code(code, task)
    return _CHECKED[key]


def policy_input_dim(task: Task | str, code_path: str | Path | None, mode: str = "lesr") -> int:
    """The size of what the policy reads for ``task``, the pair in ``code_path`` and
    ``mode`` (the ``lesr_policy_dim`` resolver): ``d + n`` for the joint state, ``d``
    for the source state (``no_state``), ``n`` for the features alone (``drop_source``).

    Examples:
        >>> policy_input_dim("Swimmer-v5", "examples/swimmer_pair.py")
        18
        >>> policy_input_dim("Hopper-v5", None, "baseline")
        11
    """
    from lesr_torchrl.transforms import policy_key

    task = _task(task)
    code = checked_code_file(task, code_path, mode)
    d, n = task.source_dim, 0 if code is None else code.n_features
    return {"source_state": d, "lesr_features": n}.get(policy_key(mode), d + n)


def _critic_input_dim(task: Task | str, code_path: str | Path | None, mode: str = "lesr") -> int:
    return policy_input_dim(task, code_path, mode) + _task(task).action_dim


def _policy_key(mode: str) -> str:
    from lesr_torchrl.transforms import policy_key

    return policy_key(mode)


def make_lesr_transforms(
    task: Task | str,
    code_path: str | Path | None = None,
    *,
    mode: str = "lesr",
    intrinsic_weight: float | None = None,
    call_limit: float | None = None,
    fused: bool | None = None,
) -> Compose:
    """:func:`~lesr_torchrl.lesr_transforms` of the pair in a code file.

    The file is checked first (:func:`checked_code_file`).

    Args:
        task: a task or its registry id.
        code_path: the pair's file; ``None`` with ``mode="baseline"``.
        mode: one of :data:`~lesr_torchrl.transforms.factory.MODES`.
        intrinsic_weight: ``w``; defaults to the task's.
        call_limit: per-call time limit of the functions (``lesr_transforms``).
        fused: the one-pass chain (``True``), torchrl's stock composition
            (``False``), or ``None``: as :func:`~lesr_torchrl.lesr_transforms` resolves it.

    Examples:
        >>> from torchrl.envs import TransformedEnv
        >>> from lesr_torchrl.transforms import make_base_env
        >>> chain = make_lesr_transforms("Swimmer-v5", mode="baseline")
        >>> TransformedEnv(make_base_env("Swimmer-v5"), chain).reset()["joint_state"].shape
        torch.Size([8])
    """
    from lesr_torchrl.transforms import lesr_transforms

    task = _task(task)
    return lesr_transforms(
        task,
        checked_code_file(task, code_path, mode),
        mode=mode,
        intrinsic_weight=intrinsic_weight,
        call_limit=call_limit,
        fused=fused,
    )


def make_lesr_env(
    task: Task | str,
    code_path: str | Path | None = None,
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
    """:func:`~lesr_torchrl.make_env` with the pair in a code file (checked first,
    :func:`checked_code_file`): the task's base env under the LESR chain.

    Args:
        task: a task or its registry id.
        code_path: the pair's file; ``None`` with ``mode="baseline"``.
        mode: one of :data:`~lesr_torchrl.transforms.factory.MODES`.
        intrinsic_weight: ``w``; defaults to the task's.
        seed: seeds the env(s).
        num_envs: sub-envs (``SerialEnv``, or ``ParallelEnv`` when ``parallel``).
        parallel: ``ParallelEnv`` instead of ``SerialEnv``.
        device: the torch device of the env's tensors.
        call_limit: per-call time limit of the functions.
        fused: as :func:`~lesr_torchrl.make_env`.

    Examples:
        >>> env = make_lesr_env("Swimmer-v5", mode="baseline", seed=0)
        >>> env.rollout(2)["next", "extrinsic_reward"].shape
        torch.Size([2, 1])
    """
    from lesr_torchrl.transforms import make_env

    task = _task(task)
    return make_env(
        task,
        checked_code_file(task, code_path, mode),
        mode=mode,
        intrinsic_weight=intrinsic_weight,
        seed=seed,
        num_envs=num_envs,
        parallel=parallel,
        device=device,
        call_limit=call_limit,
        fused=fused,
    )


def make_lipschitz_monitor(
    state_keys: Any = ("source_state", "lesr_features"),
    reward_key: str = "extrinsic_reward",
    *,
    mode: str = "reward",
    gamma: float = 0.99,
    tau: float = DEFAULT_TAU,
    eps: float = DEFAULT_EPS,
    task: Task | str | None = None,
    names: Any = None,
) -> LipschitzMonitor:
    """A :class:`~lesr_torchrl.monitor.LipschitzMonitor` (a torchrl trainer hook).

    Args:
        state_keys: keys concatenated into the joint state, source state first.
        reward_key: the reward under ``"next"``.
        mode: ``"reward"``, ``"return"`` or ``"spectral"`` (the trainer's critic).
        gamma: discount of mode ``"return"``.
        tau: soft-update weight of the running value.
        eps: added to each gap.
        task: names the source dims by the task's (when ``names`` is not given).
        names: names of the source dims (or of every dim).

    Examples:
        >>> make_lipschitz_monitor(task="Swimmer-v5").names[0]
        'tip_angle'
    """
    from lesr_torchrl.monitor import LipschitzMonitor

    if names is None and task is not None:
        names = [dim.name for dim in _task(task).dims]
    return LipschitzMonitor(
        tuple(state_keys),
        reward_key,
        mode=mode,
        gamma=gamma,
        tau=tau,
        eps=eps,
        names=None if names is None else [str(name) for name in names],
    )


# (group, name, config): torchrl's own groups, so YAML files pick these as torchrl's.
_CONFIGS = (
    ("transform", "lesr", LesrTransformConfig),
    ("env", "lesr_base_env", LesrBaseEnvConfig),
    ("env", "lesr_env", LesrEnvConfig),
    ("hook", "lipschitz_monitor", LipschitzMonitorConfig),
)


def register_configs() -> None:
    """Stores the LESR configs in Hydra's ``ConfigStore``, in torchrl's groups.

    ``transform/lesr``, ``env/lesr_base_env``, ``env/lesr_env`` and
    ``hook/lipschitz_monitor``, beside torchrl's own (registered when this module
    imports torchrl's configs). Idempotent: calling it again stores the same nodes.

    Examples:
        >>> register_configs()
        >>> from hydra.core.config_store import ConfigStore
        >>> ConfigStore.instance().load("env/lesr_env.yaml").node["_target_"]
        'lesr_torchrl.configs.make_lesr_env'
    """
    cs = ConfigStore.instance()
    for group, name, node in _CONFIGS:
        cs.store(group=group, name=name, node=node)
    OmegaConf.register_new_resolver("lesr_policy_dim", policy_input_dim, replace=True)
    OmegaConf.register_new_resolver("lesr_critic_dim", _critic_input_dim, replace=True)
    OmegaConf.register_new_resolver(
        "lesr_action_dim", lambda task: _task(task).action_dim, replace=True
    )
    OmegaConf.register_new_resolver("lesr_policy_key", _policy_key, replace=True)

"""The task's own env: built (:func:`make_base_env`, and the maker a ``ParallelEnv``'s
workers run) and recognised (the check a task's chain runs on the env it is put on).

The task chains of :mod:`lesr_torchrl.transforms.factory` check the env below them
with ``_check_base_env``; the env factories there build their base envs with
``_make_base`` (a module-level function, so that a ``ParallelEnv`` pickles it into its
workers). :func:`make_base_env` is importable from both modules.
"""

from __future__ import annotations

import functools
from typing import Any

import torch
from torchrl.data import Composite, Unbounded
from torchrl.envs import EnvBase, ParallelEnv, SerialEnv, TransformedEnv
from torchrl.envs.gym_like import BaseInfoDictReader

from lesr_torchrl.tasks.base import Task
from lesr_torchrl.transforms._internals import LeanGymWrapper, gym_env_of
from lesr_torchrl.transforms.episodes import EpisodeBatch

__all__ = ["make_base_env"]

_FIX = "build the env with lesr_torchrl.make_base_env(task)"


def _check_base_env(task: Task, env: EnvBase | None, spec: Composite | None = None) -> None:
    """Raises ``ValueError`` (one line) when ``env`` is not the task's base env.

    ``spec``: the observation spec where the chain starts (default: ``env``'s);
    ``env``: the env holding the chain (``None``: not known, the reward is not checked).
    """
    spec = env.full_observation_spec if spec is None else spec
    parts = task.obs_parts or (("observation", None),)
    size = 0
    for key, idx in parts:
        if key not in spec.keys():
            have = ", ".join(repr(k) for k in spec.keys()) or "no entry"
            raise ValueError(
                f"task {task.id}: the observation has no {key!r} (it has {have}); {_FIX}"
            )
        size += len(idx) if idx is not None else spec[key].shape[-1]
    if size != task.source_dim:
        raise ValueError(
            f"task {task.id}: observation has {size} dims but the task describes "
            f"{task.source_dim}; {_FIX}"
        )
    if task.reward and env is not None and not _computes_task_reward(task, env):
        base = env
        while isinstance(base, TransformedEnv):
            base = base.base_env
        raise ValueError(
            f"task {task.id} trains on its own reward ({task.reward}) but "
            f"{type(base).__name__} does not compute it; {_FIX}"
        )


def _computes_task_reward(task: Task, env: EnvBase) -> bool:
    """Whether the env under the transforms is known to return ``task.reward``."""
    while isinstance(env, TransformedEnv):
        env = env.base_env
    if isinstance(env, EpisodeBatch):
        return all(_computes_task_reward(task, sub) for sub in env.envs)
    if isinstance(env, SerialEnv | ParallelEnv):
        makers = env.create_env_fn
        makers = makers if isinstance(makers, list | tuple) else [makers]
        return all(_makes_task_env(task, fn) for fn in makers)
    gym_env = gym_env_of(env)
    if gym_env is None:
        return False
    from lesr_torchrl.tasks.wrappers import ReplaceReward, resolve_reward

    wanted = resolve_reward(task.reward)
    while gym_env is not None:
        if isinstance(gym_env, ReplaceReward) and gym_env._fn is wanted:
            return True
        gym_env = getattr(gym_env, "env", None)
    return False


def _makes_task_env(task: Task, fn: Any) -> bool:
    # The sub-envs are built in their workers: only a maker of ours is known to apply
    # the task's reward there.
    if not isinstance(fn, functools.partial) or fn.func not in (_make_base, make_base_env):
        return False
    args = (*fn.args, fn.keywords.get("task"))
    return any(isinstance(a, Task) and a.reward == task.reward for a in args)


class _SuccessReader(BaseInfoDictReader):
    """Reads ``info["success"]`` (set every step by the task's wrapper) as float32 ``[1]``."""

    def __init__(self, key: str = "success"):
        self.key = key
        self._spec = Composite({key: Unbounded((1,), dtype=torch.float32)}, shape=())

    def __call__(self, info_dict: dict[str, Any], tensordict):
        value = float(bool(info_dict.get(self.key, False)))
        tensordict.set(self.key, torch.tensor([value], dtype=torch.float32))
        return tensordict

    @property
    def info_spec(self) -> Composite:
        return self._spec


def _make_base(task: Task, device: str, fused: bool = True) -> EnvBase:
    # Module-level so that ParallelEnv can pickle it into spawned workers: the workers
    # only build the raw env; the candidate's functions stay in this process.
    from torchrl.envs import GymWrapper

    from lesr_torchrl.tasks import make_gym_env

    wrapper = LeanGymWrapper if fused else GymWrapper
    base = wrapper(make_gym_env(task), device=device)
    if task.success is not None:
        base.set_info_dict_reader(_SuccessReader())
    return base


def make_base_env(task: Task | str, *, seed: int | None = None, device: str = "cpu") -> EnvBase:
    """The task's own TorchRL env, before any LESR transform: append the chain to it.

    ``GymWrapper(make_gym_env(task))``: the gymnasium env with the task's kwargs
    (Ant-v5 without contact forces: 27 dims), its time limit, its own reward (custom
    tasks such as Walker2d-Jump, your registered ones too) and its success rule
    (robotics tasks also write ``"success"``, float32 ``[1]``). A dict observation
    (Gym-Robotics) stays as one key per part (``"observation"``, ``"desired_goal"``,
    ...), which the chain's source state flattens in the task's order. The plain
    ``GymEnv(task.env_id)`` is not this env, and
    :func:`~lesr_torchrl.transforms.lesr_transforms` refuses it where it differs.

    Args:
        task: a task or its registry id.
        seed: seeds the env with ``env.set_seed(seed)``.
        device: the torch device of the env's tensors.

    Examples:
        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl.envs.utils import check_env_specs
        >>> from lesr_torchrl.tasks import get_task
        >>> from lesr_torchrl.transforms import lesr_transforms
        >>> task = get_task("Ant-v5")
        >>> base = make_base_env(task, seed=0)
        >>> base.observation_spec["observation"].shape
        torch.Size([27])
        >>> env = TransformedEnv(base, lesr_transforms(task, None, mode="baseline"))
        >>> check_env_specs(env)
    """
    if isinstance(task, str):
        from lesr_torchrl.tasks import get_task

        task = get_task(task)
    base = _make_base(task, device)
    if seed is not None:
        base.set_seed(seed)
    return base

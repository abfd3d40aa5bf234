"""Building a task's gymnasium env and reading its source state.

gymnasium and numpy are imported inside the functions so that importing
:mod:`lesr_torchrl.tasks` stays light.
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING, Any

from lesr_torchrl.tasks.base import DEFAULT_DICT_PARTS, Task
from lesr_torchrl.tasks.registry import get_task

if TYPE_CHECKING:
    import gymnasium
    import numpy as np

__all__ = ["flatten_source_state", "make_gym_env", "sample_source_states"]

_log = logging.getLogger(__name__)


def _ensure_registered(env_id: str) -> None:
    """Register gymnasium-robotics' ids on first use (its import is slow)."""
    import gymnasium as gym

    if env_id in gym.registry or ":" in env_id:
        return
    try:
        import gymnasium_robotics
    except ImportError:  # the id may still come from a user's own package
        return
    gym.register_envs(gymnasium_robotics)


def make_gym_env(
    task: Task | str, *, seed: int | None = None, render_mode: str | None = None
) -> gymnasium.Env:
    """The task's gymnasium env, with its kwargs, time limit, reward and success rule.

    The env is ``gymnasium.make(task.env_id, max_episode_steps=..., **task.env_kwargs)``;
    a task with ``reward`` gets its replacement reward (:class:`~lesr_torchrl.tasks.
    wrappers.ReplaceReward`, the env's own reward kept in ``info["env_reward"]``); a task
    with a success rule gets :class:`~lesr_torchrl.tasks.wrappers.SuccessRuleWrapper`:
    ``info["success"]`` every step, termination at the first success when
    ``rule.terminate``. MuJoCo tasks have no rule and no ``info["success"]``.

    Args:
        task: a task or a registry id.
        seed: when given, seeds the action space (the env's RNG is seeded by the first
            ``reset(seed=...)``, as gymnasium wants).
        render_mode: passed to ``gymnasium.make``.

    Examples:
        >>> from lesr_torchrl.tasks import make_gym_env
        >>> env = make_gym_env("FetchPush", seed=0)
        >>> obs, info = env.reset(seed=0)
        >>> info = env.step(env.action_space.sample())[4]
        >>> isinstance(info["success"], bool)
        True
    """
    import gymnasium as gym

    task = get_task(task)
    _ensure_registered(task.env_id)
    kwargs: dict[str, Any] = dict(task.env_kwargs)
    if task.max_episode_steps is not None:
        kwargs["max_episode_steps"] = task.max_episode_steps
    if render_mode is not None:
        kwargs["render_mode"] = render_mode
    try:
        env = gym.make(task.env_id, **kwargs)
    except gym.error.Error as err:
        raise RuntimeError(
            f"task {task.id!r}: gymnasium.make({task.env_id!r}) failed: {err}. Check that the "
            "environment's package is installed and the id and env_kwargs are right."
        ) from err
    if task.reward:
        from lesr_torchrl.tasks.wrappers import ReplaceReward

        env = ReplaceReward(env, task.reward)
    if task.success is not None:
        from lesr_torchrl.tasks.wrappers import SuccessRuleWrapper

        env = SuccessRuleWrapper(env, task.success)
    if seed is not None:
        env.action_space.seed(seed)
    return env


def flatten_source_state(task: Task | str, obs: Any) -> np.ndarray:
    """The source state ``s`` of a raw gymnasium observation, as a float64 array.

    Box observations pass through (flattened); dict observations are assembled from
    ``task.obs_parts`` (default: ``observation`` then ``desired_goal``). A leading batch
    dimension is kept: parts are joined along the last axis.

    Args:
        task: a task or a registry id.
        obs: an observation from ``env.reset()`` / ``env.step()``.

    Raises:
        ValueError: the result does not have ``task.source_dim`` entries.

    Examples:
        >>> import numpy as np
        >>> from lesr_torchrl.tasks import flatten_source_state
        >>> obs = {"observation": np.arange(4.0), "achieved_goal": np.zeros(2),
        ...        "desired_goal": np.array([7.0, 8.0])}
        >>> flatten_source_state("PointMaze-Toy", obs).tolist()
        [0.0, 1.0, 7.0, 8.0]
    """
    import numpy as np

    task = get_task(task)
    if isinstance(obs, dict):
        parts = task.obs_parts or DEFAULT_DICT_PARTS
        chunks = []
        for key, idx in parts:
            if key not in obs:
                raise ValueError(
                    f"task {task.id!r}: the observation has keys {sorted(obs)}, not {key!r}; "
                    "fix the task's obs_parts"
                )
            value = np.asarray(obs[key], dtype=np.float64)
            value = value.reshape(-1) if value.ndim == 0 else value
            chunks.append(value if idx is None else value[..., list(idx)])
        state = np.concatenate(chunks, axis=-1)
    else:
        if task.obs_parts:
            raise ValueError(
                f"task {task.id!r} has obs_parts but the observation is not a dict; "
                "clear obs_parts for a Box observation"
            )
        state = np.atleast_1d(np.asarray(obs, dtype=np.float64))
    if state.shape[-1] != task.source_dim:
        hint = ""
        if "Ant" in task.env_id and state.shape[-1] > task.source_dim:
            hint = "; pass include_cfrc_ext_in_observation=False"
        raise ValueError(
            f"task {task.id!r}: observation has {state.shape[-1]} dims but the task describes "
            f"{task.source_dim}{hint or '; fix the task dims or its env_kwargs'}"
        )
    return state


def sample_source_states(task: Task | str, n: int = 64, seed: int = 0) -> np.ndarray:
    """Source states of a short uniform-random-policy rollout, ``[n, d]`` float64.

    Episodes that end are reset and the rollout goes on, so ``n`` may exceed an
    episode. The same ``seed`` gives the same states.

    Args:
        task: a task or a registry id.
        n: number of states.
        seed: seeds the env's reset and the random actions.

    Examples:
        >>> from lesr_torchrl.tasks import sample_source_states
        >>> sample_source_states("Swimmer-v5", n=8, seed=0).shape
        (8, 8)
    """
    import numpy as np

    task = get_task(task)
    if n < 1:
        raise ValueError(f"n must be at least 1, got {n}")
    env = make_gym_env(task, seed=seed)
    try:
        obs, _ = env.reset(seed=seed)
        states = [flatten_source_state(task, obs)]
        while len(states) < n:
            obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
            if terminated or truncated:
                obs, _ = env.reset()
            states.append(flatten_source_state(task, obs))
    finally:
        env.close()
    return np.stack(states)

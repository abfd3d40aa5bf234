"""gymnasium wrappers that apply a task's rules: its replacement reward and its
success rule. Imports gymnasium; :func:`lesr_torchrl.tasks.make_gym_env` applies them.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

import gymnasium as gym

from lesr_torchrl.tasks.base import SuccessRule

__all__ = ["ReplaceReward", "SuccessRuleWrapper", "resolve_reward"]

RewardFn = Callable[[Any, Any, Any, float, dict], float]


def resolve_reward(spec: str) -> RewardFn:
    """The function named by ``"package.module:function"`` (``Task.reward``).

    Examples:
        >>> from lesr_torchrl.tasks.wrappers import resolve_reward
        >>> resolve_reward("lesr_torchrl.tasks.custom_rewards:walker_jump_reward").__name__
        'walker_jump_reward'
    """
    module_name, sep, attr = spec.partition(":")
    if not sep or not module_name or not attr:
        raise ValueError(
            f"reward {spec!r} must read 'package.module:function', e.g. "
            "'lesr_torchrl.tasks.custom_rewards:walker_jump_reward'"
        )
    module = importlib.import_module(module_name)
    try:
        fn = getattr(module, attr)
    except AttributeError:
        raise ValueError(f"reward {spec!r}: module {module_name!r} has no {attr!r}") from None
    if not callable(fn):
        raise ValueError(f"reward {spec!r} is not callable")
    return fn


class ReplaceReward(gym.Wrapper):
    """Replace the env's reward by ``fn(obs, action, next_obs, reward, info)``.

    The env's own reward stays in ``info["env_reward"]``.

    Args:
        env: the env.
        fn: the reward function, or its ``"module:function"`` name.

    Examples:
        >>> import gymnasium as gym
        >>> from lesr_torchrl.tasks.wrappers import ReplaceReward
        >>> env = ReplaceReward(gym.make("Walker2d-v5"),
        ...     "lesr_torchrl.tasks.custom_rewards:walker_jump_reward")
        >>> obs, _ = env.reset(seed=0)
        >>> _, r, *_ = env.step(env.action_space.sample())
    """

    def __init__(self, env: gym.Env, fn: RewardFn | str):
        super().__init__(env)
        self._fn = resolve_reward(fn) if isinstance(fn, str) else fn
        self._last_obs: Any = None

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._last_obs = obs
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        info = dict(info)
        info["env_reward"] = float(reward)
        new_reward = float(self._fn(self._last_obs, action, obs, float(reward), info))
        self._last_obs = obs
        return obs, new_reward, terminated, truncated, info


class SuccessRuleWrapper(gym.Wrapper):
    """Set ``info["success"]`` every step from a :class:`SuccessRule`; end the episode at
    the first success when ``rule.terminate`` (the paper's rule for robotics tasks).

    Args:
        env: the env.
        rule: the task's success rule.

    Examples:
        >>> import gymnasium as gym
        >>> from lesr_torchrl.tasks import SuccessRule
        >>> from lesr_torchrl.tasks.wrappers import SuccessRuleWrapper
        >>> env = SuccessRuleWrapper(gym.make("Pendulum-v1"), SuccessRule("abs_reward_below", 0.5))
        >>> _ = env.reset(seed=0)
        >>> "success" in env.step(env.action_space.sample())[4]
        True
    """

    def __init__(self, env: gym.Env, rule: SuccessRule):
        super().__init__(env)
        self.rule = rule

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        info = dict(info)
        success = self.rule.is_success(float(reward), info)
        info["success"] = success
        if success and self.rule.terminate:
            terminated = True
        return obs, reward, terminated, truncated, info

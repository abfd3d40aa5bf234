"""Evaluation episodes played side by side: one batched env, one policy call per step.

An evaluation plays ``E`` episodes of the deterministic policy. One after the other in
one env, every step pays the torchrl env's and the chain's per-step bookkeeping and one
policy call for a single state. :class:`EpisodeBatch` holds ``n`` copies of the task's
base env as one env of batch size ``[n]``: each step calls every sub-env that is still
in its episode (a finished one holds its last output, ``done`` set) and the chain and
the policy run once on the whole ``[n, d]`` batch.

The episodes are the sequential ones: sub-env ``i`` of a batch seeded ``s`` starts where
the ``i``-th episode of an env seeded ``s`` and played episode after episode starts (the
gymnasium reset stream is advanced to that episode; the envs' steps draw nothing from
it, which the tests check on every kind of task). :func:`play_episodes` plays ``E``
episodes in batches of at most ``n`` and gives the per-episode returns of
:func:`play_episodes_sequential`, the one-env reference, up to the policy's float
rounding on a batch (a ``[n, k]`` matmul and ``n`` single-row ones may differ in the
last bit).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs import EnvBase
from torchrl.envs.utils import step_mdp

from lesr_torchrl.transforms._internals import step_base

__all__ = ["EpisodeBatch", "play_episodes", "play_episodes_sequential"]

# An episode's step cap (every registered task has a time limit far below).
MAX_EPISODE_STEPS = 100_000

# Steps between two progress calls (a heartbeat for the executor).
PING_STEPS = 500


class EpisodeBatch(EnvBase):
    """``n`` copies of a base env stepped as one env of batch size ``[n]``, one episode each.

    A reset starts an episode in every sub-env. A step steps the sub-envs still in their
    episode; a sub-env whose episode ended holds its last output (``done`` true) until
    the next reset, so the batch can be stepped until every episode has ended.
    Seeding (:meth:`set_seed`) gives sub-env ``i`` the start state of the ``i``-th
    episode played one after another in a single env with that seed; :meth:`advance`
    moves every sub-env ``n`` episodes further on that stream (the next batch of
    episodes).

    Args:
        make_base: builds one base env (a torchrl env of batch size ``[]``, e.g.
            :func:`~lesr_torchrl.transforms.make_base_env` of a task).
        n: the number of sub-envs.

    Examples:
        >>> import functools
        >>> from lesr_torchrl.transforms import make_base_env
        >>> env = EpisodeBatch(functools.partial(make_base_env, "Swimmer-v5"), 3)
        >>> _ = env.set_seed(0)
        >>> td = env.rollout(2)
        >>> td["next", "observation"].shape, td["next", "done"].shape
        (torch.Size([3, 2, 8]), torch.Size([3, 2, 1]))
    """

    def __init__(self, make_base: Callable[[], EnvBase], n: int):
        if n < 1:
            raise ValueError(f"EpisodeBatch needs n >= 1 sub-envs, got {n}")
        envs = [make_base() for _ in range(n)]
        first = envs[0]
        if first.batch_size != torch.Size([]):
            raise ValueError(
                f"EpisodeBatch: the base env has batch size {tuple(first.batch_size)}; "
                "it batches single envs"
            )
        super().__init__(device=first.device, batch_size=[n])
        self._envs = envs
        self.full_observation_spec = first.full_observation_spec.expand(n).clone()
        self.full_reward_spec = first.full_reward_spec.expand(n).clone()
        self.full_done_spec = first.full_done_spec.expand(n).clone()
        self.full_action_spec = first.full_action_spec.expand(n).clone()
        self.full_state_spec = first.full_state_spec.expand(n).clone()
        self._action_keys = list(first.full_action_spec.keys(True, True))
        self._running = [False] * n
        self._last: list[dict[str, torch.Tensor] | None] = [None] * n
        # Sub-envs whose step is LeanGymWrapper's (values without a TensorDict each).
        self._lean = [
            len(self._action_keys) == 1 and bool(getattr(env, "lean", lambda: False)())
            for env in envs
        ]

    @property
    def envs(self) -> list[EnvBase]:
        """The sub-envs (read only: stepping one directly desynchronises the batch)."""
        return list(self._envs)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        outs = [env.reset() for env in self._envs]
        self._running = [True] * len(self._envs)
        self._last = [None] * len(self._envs)
        return torch.stack(outs)  # a step before any output: every sub-env is stepped

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        actions = [tensordict.get(key) for key in self._action_keys]
        for i, env in enumerate(self._envs):
            if not self._running[i]:
                continue  # its episode ended: it holds its last output
            if self._lean[i]:
                values, info = env.step_values(actions[0][i])
                values = env.with_info(values, info)
            else:
                sub_in = TensorDict(
                    {key: a[i] for key, a in zip(self._action_keys, actions, strict=True)}, []
                )
                values = dict(step_base(env, sub_in).items())
            self._last[i] = values
            if bool(values["done"].any()):
                self._running[i] = False
        keys = self._last[0].keys()
        return TensorDict(
            {key: torch.stack([last[key] for last in self._last]) for key in keys},
            batch_size=self.batch_size,
        )

    def _set_seed(self, seed: int | None) -> None:
        for i, env in enumerate(self._envs):
            env.set_seed(seed)
            # The i-th episode of a single env seeded `seed` starts at its i-th reset
            # after the seeding one.
            for _ in range(i):
                env.reset()

    def advance(self) -> None:
        """Moves each sub-env ``n`` episodes on along its reset stream: the next reset
        then starts episode ``i + n`` of the sequential order in sub-env ``i``."""
        for env in self._envs:
            for _ in range(len(self._envs) - 1):
                env.reset()

    def close(self, *, raise_if_closed: bool = True) -> None:
        """Closes every sub-env."""
        for env in self._envs:
            if not env.is_closed:
                env.close()
        super().close(raise_if_closed=raise_if_closed)


def _episode_values(nxt: TensorDictBase, n: int, success: bool) -> tuple[Any, Any, Any, Any]:
    ext = nxt.get("extrinsic_reward").reshape(n, -1).sum(-1)
    intr = nxt.get("intrinsic_reward").reshape(n, -1).sum(-1)
    hit = nxt.get("success").reshape(n, -1).amax(-1) if success else None
    done = nxt.get("done").reshape(n, -1).any(-1)
    return ext, intr, hit, done


def play_episodes(
    env: EnvBase,
    policy: Callable[[TensorDictBase], Any],
    episodes: int,
    success: bool,
    seed: int,
    ping: Callable[[], None] | None = None,
) -> list[tuple[float, float, float]]:
    """``(extrinsic return, intrinsic return, success)`` of ``episodes`` episodes of
    ``policy`` on a batched env whose base is an :class:`EpisodeBatch` of ``n`` sub-envs.

    The episodes (and their start states) are those :func:`play_episodes_sequential`
    plays in one env seeded ``seed``: in batches of ``n``, each batch stepped until all
    its episodes have ended, the policy writing ``"action"`` for the whole batch in one
    call. ``success`` is the episode's maximum of ``("next", "success")`` (0 without
    it). ``ping`` is called every :data:`PING_STEPS` steps of the batch.

    Args:
        env: the LESR env on an :class:`EpisodeBatch` (or the batch itself, if it writes
            ``extrinsic_reward`` and ``intrinsic_reward``).
        policy: reads the observation keys, writes ``"action"`` in place.
        episodes: how many episodes.
        success: whether to read ``("next", "success")``.
        seed: the seed of the episode stream.
        ping: progress callback.
    """
    batch = _episode_batch(env)
    n = batch.batch_size[0]
    env.set_seed(seed)
    out: list[tuple[float, float, float]] = []
    steps = 0
    while len(out) < episodes:
        if out:
            batch.advance()
        td = env.reset()
        ext = torch.zeros(n, dtype=torch.float64)
        intr = torch.zeros(n, dtype=torch.float64)
        hit = torch.zeros(n, dtype=torch.float64)
        running = torch.ones(n, dtype=torch.bool)
        for _ in range(MAX_EPISODE_STEPS):
            steps += 1
            if ping is not None and steps % PING_STEPS == 0:
                ping()
            policy(td)
            td = env.step(td)
            r_ext, r_int, r_hit, done = _episode_values(td.get("next"), n, success)
            ext += torch.where(running, r_ext.double(), 0.0)
            intr += torch.where(running, r_int.double(), 0.0)
            if success:
                hit = torch.where(running, torch.maximum(hit, r_hit.double()), hit)
            running &= ~done
            if not running.any():
                break
            td = step_mdp(td, keep_other=True, exclude_action=False)
        take = min(n, episodes - len(out))
        out.extend((float(ext[i]), float(intr[i]), float(hit[i])) for i in range(take))
    return out


def play_episodes_sequential(
    env: EnvBase,
    policy: Callable[[TensorDictBase], Any],
    episodes: int,
    success: bool,
    seed: int,
    ping: Callable[[], None] | None = None,
) -> list[tuple[float, float, float]]:
    """The reference of :func:`play_episodes`: the episodes one after the other in one
    env of batch size ``[]`` seeded ``seed``, reset once, then
    ``step_and_maybe_reset`` starting each next episode where the last one ended."""
    env.set_seed(seed)
    out: list[tuple[float, float, float]] = []
    td = env.reset()
    steps = 0
    for _ in range(episodes):
        ext = intr = hit = 0.0
        for _ in range(MAX_EPISODE_STEPS):
            steps += 1
            if ping is not None and steps % PING_STEPS == 0:
                ping()
            policy(td)
            step, td = env.step_and_maybe_reset(td)
            nxt = step.get("next")
            ext += float(nxt.get("extrinsic_reward").sum())
            intr += float(nxt.get("intrinsic_reward").sum())
            if success:
                hit = max(hit, float(nxt.get("success").max()))
            if bool(nxt.get("done").any()):
                break
        else:  # no episode end within the cap: the next one starts afresh
            td = env.reset()
        out.append((ext, intr, hit))
    return out


def _episode_batch(env: EnvBase) -> EpisodeBatch:
    base = env
    while not isinstance(base, EpisodeBatch):
        inner = getattr(base, "base_env", None)
        if inner is None:
            raise TypeError(
                f"play_episodes needs an env on an EpisodeBatch, got {type(env).__name__}"
            )
        base = inner
    return base

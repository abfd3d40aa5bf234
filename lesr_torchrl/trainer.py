"""The training loop of :func:`lesr_torchrl.train.train`: one run's state (:class:`_Run`),
its off- and on-policy loops, evaluation and bookkeeping, and the collector.

The loop reads as the algorithm (Fujimoto's ``main.py`` for TD3): collect, store,
update, evaluate; the algorithm is a :class:`~lesr_torchrl.objectives.Learner`
from the registry (:mod:`lesr_torchrl.algorithms`), never named here.

Examples:
    >>> _next_eval(5000, 7000), _batch_frames(TrainConfig(steps=300, random_steps=100))
    (10000, 50)
"""

from __future__ import annotations

import logging
import math
import random
import time
import traceback
from typing import Any

from lesr_torchrl.codegen.types import CheckedCode
from lesr_torchrl.tasks.base import Task
from lesr_torchrl.train_config import TrainConfig

__all__ = ["EVAL_BATCH"]

_log = logging.getLogger("lesr_torchrl.train")


class _Diverged(Exception):
    def __init__(self, step: int, what: str):
        super().__init__(f"non-finite {what} at step {step}")
        self.step = step


class _TimedOut(Exception):
    pass


class _Invalid(Exception):
    pass


# States a candidate function must have seen before its share of replaced values is
# judged (the first steps of a run may well be odd ones).
_BAD_FRACTION_MIN_STATES = 1000


class _Run:
    """State of one run, so that a partial result survives any way the loop ends."""

    def __init__(
        self,
        task,
        code,
        config: TrainConfig,
        result,
        start,
        progress,
        on_eval=None,
        on_checkpoint=None,
    ):
        self.task, self.code, self.cfg, self.result = task, code, config, result
        self.start, self.progress_fn, self.on_eval = start, progress, on_eval
        self.on_checkpoint = on_checkpoint
        self.env = self.eval_env = self.collector = self.monitor = self.logger = None
        self.buffer = None
        self.parts = self.acting = None
        self.callers = []  # the candidate functions' callers (bounds, counts)
        self.frames = 0
        self.last_score = float("nan")
        self.train_ext: list[float] = []
        self.train_int: list[float] = []
        self.train_success: list[float] = []
        self.nonfinite_losses = 0
        self._ep_success = None
        # Continuing a training (train(checkpoint=..., stop_at=...)): see _restore.
        self.checkpoint = self.saved = None
        self.end = config.steps  # the env step this process stops at
        self.start_frames = 0  # the env step this process started at (set by _build)
        self.updates = 0
        self.prior_wall_s = 0.0
        self.segments: list[list[int]] = []
        self.last_checkpoint = 0  # the env step of the last periodic checkpoint

    # -- setup -------------------------------------------------------------------
    def _build(self) -> None:
        import numpy as np
        import torch

        from lesr_torchrl.transforms import function_callers, make_env, make_eval_env, policy_key

        cfg = self.cfg
        torch.manual_seed(cfg.seed)
        np.random.seed(cfg.seed)
        random.seed(cfg.seed)
        kwargs = dict(
            mode=cfg.mode,
            intrinsic_weight=cfg.intrinsic_weight,
            call_limit=cfg.call_limit_s,
            fused=cfg.fused,
        )
        if self.saved is not None:
            self.start_frames = self.frames = int(self.saved["frames"])
            self.last_checkpoint = self.start_frames
        # A continued training starts a new episode, on a reset stream of its own.
        self.env = make_env(self.task, self.code, seed=cfg.seed + self.start_frames, **kwargs)
        # The evaluation's episodes are played side by side (one policy call per step).
        self.eval_env = make_eval_env(
            self.task, self.code, episodes=min(cfg.eval_episodes, EVAL_BATCH), **kwargs
        )
        self.callers = function_callers(self.env)
        self.key = policy_key(cfg.mode)
        obs_dim = self.env.observation_spec[self.key].shape[-1]
        from lesr_torchrl.objectives import make_learner

        self.parts = make_learner(cfg, obs_dim, self.env.action_spec, obs_key=self.key)
        # The policies the env acts with: the learner's own on the CPU, else a CPU copy
        # whose weights are refreshed once per batch (ActingPolicy.sync).
        self.acting = self.parts.acting_policy()
        extra = self.parts.env_transform(self.env.action_spec)
        if extra is not None:
            self.env.append_transform(extra)
        self._build_logger()

    def _build_logger(self) -> None:
        cfg = self.cfg
        if cfg.log_dir is None or cfg.logger == "none":
            return
        import importlib.util

        from torchrl.record.loggers import get_logger

        package = {"tensorboard": "tensorboard", "wandb": "wandb"}.get(cfg.logger)
        if package and importlib.util.find_spec(package) is None:
            raise ValueError(
                f"logger {cfg.logger!r} needs the {package!r} package, which is not installed; "
                "install it or use logger='csv'"
            )
        self.logger = get_logger(cfg.logger, logger_name=str(cfg.log_dir), experiment_name="logs")

    def _monitor(self, collector) -> None:
        from lesr_torchrl.monitor import LipschitzMonitor

        # The task's own dim names, so the feedback the LLM reads says "torso_angle", not "s_0".
        self.monitor = LipschitzMonitor(
            mode=self.cfg.lipschitz_mode,
            gamma=self.cfg.gamma,
            names=[dim.name for dim in self.task.dims],
        )
        self.monitor.attach(collector)

    # -- the loop ----------------------------------------------------------------
    def execute(self) -> None:
        from lesr_torchrl.checkpoint import stoppable

        self._build()
        stoppable(self.checkpoint is not None)  # a SIGTERM then waits for a batch end
        try:
            if self.parts.on_policy:
                self._on_policy()
            else:
                self._off_policy()
        finally:
            stoppable(False)
        if self.frames and (
            not self.result.eval_curve or self.result.eval_curve[-1][0] != self.frames
        ):
            self._evaluate()
            self._report()
        if self.checkpoint is not None:
            self._save()

    # -- continuing a training ---------------------------------------------------
    def _restore(self, rb) -> None:
        """Load the checkpoint's state into the freshly built run (before its loop)."""
        from lesr_torchrl.checkpoint import load_buffer_state, set_rng_state

        state = self.saved
        if state is None:
            return
        self.parts.load_state_dict(state["learner"])
        if rb is not None:
            load_buffer_state(rb, state["buffer"])
        self.monitor.load_state_dict(state["monitor"])
        book = state["run"]
        self.updates = int(book["updates"])
        self.nonfinite_losses = int(book["nonfinite_losses"])
        self.last_score = float(book["last_score"])
        self.train_ext, self.train_int = list(book["train_ext"]), list(book["train_int"])
        self.train_success = list(book["train_success"])
        self.prior_wall_s = float(book["wall_time_s"])
        self.segments = [list(seg) for seg in book["segments"]]
        self.result.eval_curve = [(int(s), float(v)) for s, v in book["eval_curve"]]
        self.result.episode_stats.update(book["eval_stats"])
        if len(book["callers"]) != len(self.callers):
            raise ValueError("the checkpoint's candidate functions differ from this run's")
        for caller, saved in zip(self.callers, book["callers"], strict=True):
            caller.counts[:] = saved["counts"].numpy()
            caller.clamped[:] = saved["clamped"].numpy()
            caller.states, caller.bad_states = int(saved["states"]), int(saved["bad_states"])
        set_rng_state(state["rng"], self.parts.device)
        self.acting.sync()  # the restored weights, to the policy the env acts with
        if self.on_checkpoint is not None:  # the file on disk is at this step
            self.on_checkpoint(self.start_frames)

    def _segments(self) -> list[list[int]]:
        """The stretches trained so far, this process's included when it trained any."""
        mine = [[self.start_frames, self.frames]] if self.frames > self.start_frames else []
        return [*self.segments, *mine]

    def _save(self) -> None:
        import torch

        from lesr_torchrl.checkpoint import buffer_state, rng_state, save_checkpoint

        stats = self.result.episode_stats
        book = {
            "updates": self.updates,
            "nonfinite_losses": self.nonfinite_losses,
            "last_score": self.last_score,
            "train_ext": self.train_ext,
            "train_int": self.train_int,
            "train_success": self.train_success,
            "wall_time_s": self.prior_wall_s + time.monotonic() - self.start,
            "segments": self._segments(),
            "eval_curve": [[s, v] for s, v in self.result.eval_curve],
            "eval_stats": {k: stats[k] for k in stats if k.startswith("eval_")},
            "callers": [
                {
                    "counts": torch.from_numpy(c.counts.copy()),
                    "clamped": torch.from_numpy(c.clamped.copy()),
                    "states": c.states,
                    "bad_states": c.bad_states,
                }
                for c in self.callers
            ],
        }
        state = {
            "identity": _identity(self.task, self.code, self.result.config),
            "frames": self.frames,
            "learner": self.parts.state_dict(),
            "buffer": None if self.buffer is None else buffer_state(self.buffer),
            "monitor": self.monitor.state_dict(),
            "rng": rng_state(self.parts.device),
            "run": book,
        }
        save_checkpoint(self.checkpoint, state)

    def _periodic_checkpoint(self) -> None:
        """Every ``checkpoint_every`` env steps (at the first batch end past each
        multiple, so the batches stay those of a run without checkpoints), the state a
        killed run continues from; at once when the process was asked to stop."""
        from lesr_torchrl.checkpoint import Preempted, stop_requested

        if stop_requested():  # a preemption's notice: save now, then stop
            if self.checkpoint is not None:
                self._save()
                if self.on_checkpoint is not None:
                    self.on_checkpoint(self.frames)
            raise Preempted(self.frames, self.checkpoint is not None)
        every = self.cfg.checkpoint_every
        if not every or self.checkpoint is None or self.frames >= self.end:
            return
        if self.frames < (self.last_checkpoint // every + 1) * every:
            return
        self._save()
        self.last_checkpoint = self.frames
        if self.on_checkpoint is not None:
            self.on_checkpoint(self.frames)

    def _off_policy(self) -> None:
        from torchrl.data import LazyTensorStorage, ReplayBuffer

        cfg, parts = self.cfg, self.parts
        start, end = self.start_frames, self.end
        fpb = _batch_frames(cfg, start, end)
        collector = _make_collector(
            self.env,
            self.acting.collect,
            fpb,
            max(end - start, 1),
            max(0, cfg.random_steps - start),
        )
        self.collector = collector
        self._monitor(collector)
        storage = LazyTensorStorage(min(cfg.buffer_size, cfg.steps), device=parts.device)
        rb = self.buffer = ReplayBuffer(storage=storage, batch_size=cfg.batch_size)
        self._restore(rb)
        keys = [self.key, "action"]
        next_keys = [self.key, "reward", "terminated", "done"]
        sample_fn = parts.sampler(rb, cfg.batch_size)
        next_eval = _next_eval(cfg.eval_every, start)
        q_sum, q_n = 0.0, 0
        for batch in collector if start < end else ():
            batch = batch.reshape(-1)
            self._episode_stats(batch)
            rb.extend(batch.select(*keys, *[("next", k) for k in next_keys]))
            self.frames += batch.numel()
            target_updates = max(0, self.frames - cfg.random_steps)
            first = self.updates + 1
            losses = []  # the batch's losses, read in one transfer below
            while self.updates < target_updates:
                self.updates += 1
                q, a, actor = parts.learn(sample_fn(), self.updates)
                losses.append((q, a if actor else None))
                if self.updates % 256 == 0:
                    self._check_time()
            for update, (q, a) in enumerate(_host_losses(losses), start=first):
                if not math.isfinite(q) or (a is not None and not math.isfinite(a)):
                    self.nonfinite_losses += 1
                    # update k runs at env step random_steps + k (one update per step)
                    step = cfg.random_steps + update
                    a = float("nan") if a is None else a
                    raise _Diverged(step, f"loss (critic {q!r}, actor {a!r})")
                q_sum += q
                q_n += 1
            self.acting.sync()  # the weights the next batch (and an evaluation) acts with
            if self.logger is not None and q_n and self.frames % cfg.log_every < fpb:
                self.logger.log_scalar("train/critic_loss", q_sum / q_n, step=self.frames)
                q_sum, q_n = 0.0, 0
            if cfg.eval_every and self.frames >= next_eval:
                self._evaluate()
                next_eval += cfg.eval_every
            self._report()
            self._check_time()
            self._check_bounds()
            self._periodic_checkpoint()
            if self.frames >= end:
                break

    def _on_policy(self) -> None:
        cfg, parts = self.cfg, self.parts
        start, end = self.start_frames, self.end
        fpb = max(1, min(cfg.batch_size, cfg.steps))
        collector = _make_collector(self.env, self.acting.collect, fpb, max(end - start, 1), 0)
        self.collector = collector
        self._monitor(collector)
        self._restore(None)
        next_eval = _next_eval(cfg.eval_every, start)
        for batch in collector if start < end else ():
            self._episode_stats(batch.reshape(-1))
            self.frames += batch.numel()
            lr = parts.batch_lr((self.frames - fpb) / cfg.steps)
            q, a = parts.learn_batch(_to_device(batch, parts.device), lr=lr)
            self.acting.sync()
            if not math.isfinite(q) or not math.isfinite(a):
                self.nonfinite_losses += 1
                raise _Diverged(self.frames, f"loss (critic {q!r}, actor {a!r})")
            if self.logger is not None:
                self.logger.log_scalar("train/critic_loss", q, step=self.frames)
            if cfg.eval_every and self.frames >= next_eval:
                self._evaluate()
                while next_eval <= self.frames:
                    next_eval += cfg.eval_every
            self._report()
            self._check_time()
            self._check_bounds()
            self._periodic_checkpoint()
            if self.frames >= end:
                break

    # -- bookkeeping -------------------------------------------------------------
    def _episode_stats(self, batch) -> None:
        nxt = batch.get("next")
        done = nxt.get("done").reshape(-1)
        if self.task.metric == "success":
            success = nxt.get("success").reshape(-1)
            if self._ep_success is None:
                self._ep_success = 0.0
            # an episode counts as a success if any of its steps succeeded
            for s, d in zip(success.tolist(), done.tolist(), strict=True):
                self._ep_success = max(self._ep_success, s)
                if d:
                    self.train_success.append(self._ep_success)
                    self._ep_success = 0.0
        if not done.any():
            return
        ext = nxt.get("episode_extrinsic_reward").reshape(-1)[done]
        intr = nxt.get("episode_intrinsic_reward").reshape(-1)[done]
        self.train_ext.extend(ext.tolist())
        self.train_int.extend(intr.tolist())
        if self.logger is not None:
            for value in ext.tolist():
                self.logger.log_scalar("train/episode_extrinsic_return", value, step=self.frames)

    def _evaluate(self) -> None:
        import torch
        from torchrl.envs.utils import ExplorationType, set_exploration_type

        from lesr_torchrl.transforms.episodes import play_episodes

        cfg = self.cfg
        scores, ext_returns, int_returns = [], [], []
        policy, env = self.acting.actor, self.eval_env
        success = self.task.metric == "success"
        # Fujimoto's eval_policy builds a fresh env seeded seed + 100 for every
        # evaluation: each evaluation plays the same start states.
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            episodes = play_episodes(
                env,
                policy,
                cfg.eval_episodes,
                success,
                seed=cfg.seed + cfg.eval_seed_offset,
                ping=self._report,
            )
            for ext, intr, hit in episodes:
                ext_returns.append(ext)
                int_returns.append(intr)
                scores.append(hit if success else ext)
        score = sum(scores) / len(scores)
        self.last_score = score
        self.result.eval_curve.append((self.frames, score))
        if self.on_eval is not None:
            self.on_eval(self.frames, score)
        self.result.episode_stats["eval_extrinsic_return"] = sum(ext_returns) / len(ext_returns)
        self.result.episode_stats["eval_intrinsic_return"] = sum(int_returns) / len(int_returns)
        if self.logger is not None:
            self.logger.log_scalar("eval/score", score, step=self.frames)
        _log.info("%s step %d: eval score %.4g", self.task.id, self.frames, score)

    def _check_bounds(self) -> None:
        """Stop with status invalid once too many states needed a replaced value."""
        for caller in self.callers:
            if caller.states < _BAD_FRACTION_MIN_STATES:
                continue
            fraction = caller.bad_fraction()
            if fraction > self.cfg.max_bad_fraction:
                what = (
                    f"was not finite in float32 or beyond the reward bound of {caller.bound:g}"
                    if caller.out_dim is None
                    else "was not finite in float32"
                )
                raise _Invalid(
                    f"{caller.name}: on {fraction:.1%} of the {caller.states} states seen "
                    f"its output {what} (replaced and counted; the limit is "
                    f"{self.cfg.max_bad_fraction:.1%}, max_bad_fraction). The checked states "
                    "gave sound values; states reached in training do not."
                )

    def _check_time(self) -> None:
        limit = self.cfg.time_limit_s
        if limit is not None and time.monotonic() - self.start > limit:
            raise _TimedOut()

    def _report(self) -> None:
        if self.progress_fn is None:
            return
        elapsed = max(time.monotonic() - self.start, 1e-9)
        rate = (self.frames - self.start_frames) / elapsed
        self.progress_fn(self.frames, self.end, rate, self.last_score)

    def finish(self) -> None:
        """Fill the result from whatever the run reached, then release the envs."""
        r = self.result
        r.steps = self.frames
        r.segments = self._segments()
        curve = [s for _, s in r.eval_curve]
        if curve:
            last = curve[-self.cfg.score_last :]
            r.score = sum(last) / len(last)
        stats = r.episode_stats
        stats["train_episodes"] = len(self.train_ext)
        stats["train_extrinsic_returns"] = self.train_ext[-1000:]
        stats["train_intrinsic_returns"] = self.train_int[-1000:]
        if self.train_ext:
            tail = self.train_ext[-10:]
            stats["train_extrinsic_return_last10"] = sum(tail) / len(tail)
            tail = self.train_int[-10:]
            stats["train_intrinsic_return_last10"] = sum(tail) / len(tail)
        if self.task.metric == "success":
            stats["train_successes"] = int(sum(self.train_success))
            stats["train_success_rate"] = (
                sum(self.train_success) / len(self.train_success) if self.train_success else 0.0
            )
        counts: dict[str, int] = {}
        if self.env is not None:
            from lesr_torchrl.transforms import nonfinite_counts

            counts.update(nonfinite_counts(self.env))
        if self.callers:
            # The run-time bounds this run applied, and how often they bit.
            reward_bounds = [c.bound for c in self.callers if c.out_dim is None]
            stats["bounds"] = {
                "call_limit_s": self.callers[0].call_limit_s,
                "reward_bound": reward_bounds[0] if reward_bounds else None,
                "max_bad_fraction": self.cfg.max_bad_fraction,
                "bad_fraction": {c.name: c.bad_fraction() for c in self.callers},
                "states": {c.name: c.states for c in self.callers},
            }
        if self.parts is not None:  # where it trained ("auto" resolved) and in what
            stats["device"] = str(self.parts.device)
            stats["precision"] = self.parts.precision
        counts["loss"] = self.nonfinite_losses
        r.nonfinite_counts = counts
        if self.monitor is not None:
            try:
                summary = self.monitor.summary()
                r.lipschitz = [float(v) for v in summary["values"]]
                r.lipschitz_names = list(summary["names"])
                r.lipschitz_source_dim = int(summary["source_dim"])
                r.lipschitz_mode = str(summary["mode"])
            except Exception:  # a monitor that saw no full trajectory yet
                _log.warning("no Lipschitz summary:\n%s", traceback.format_exc())
        if self.parts is not None:
            r.spectral_norm = self.parts.critic_spectral_norm()
        if self.collector is not None:
            self.collector.shutdown()
        for env in (self.env, self.eval_env):
            if env is not None and not env.is_closed:
                env.close()


# Sub-envs of the evaluation env: the episodes of one evaluation are played in
# batches of at most this many.
EVAL_BATCH = 10


def _batch_frames(cfg: TrainConfig, start: int = 0, end: int | None = None) -> int:
    """The largest batch size <= ``frames_per_batch`` that divides the run's step count,
    its random phase and its evaluation period (and where this process starts and
    stops), so that batches end exactly there."""
    g = math.gcd(cfg.steps, cfg.random_steps or 0, cfg.eval_every or 0, start, end or 0)
    return max(d for d in range(1, max(1, min(cfg.frames_per_batch, g)) + 1) if g % d == 0)


def _next_eval(every: int, start: int) -> int:
    """The first evaluation step after ``start`` (evaluations every ``every`` steps)."""
    return (start // every + 1) * every if every else 0


def _host_losses(losses: list) -> list[tuple[float, float | None]]:
    """A batch's ``(critic, actor or None)`` losses as floats: the 0-dim tensors among
    them (a learner's on its device) stacked and read in one transfer."""
    import torch

    tensors = [v for pair in losses for v in pair if isinstance(v, torch.Tensor)]
    if not tensors:
        return [(float(q), None if a is None else float(a)) for q, a in losses]
    values = iter(torch.stack([t.reshape(()) for t in tensors]).tolist())

    def read(v):
        return None if v is None else next(values) if isinstance(v, torch.Tensor) else float(v)

    return [(read(q), read(a)) for q, a in losses]


def _to_device(batch, device):
    """``batch`` on the learner's ``device`` (one transfer; itself on the CPU)."""
    return batch if device.type == "cpu" else batch.to(device, non_blocking=True)


def _make_collector(env, policy, frames_per_batch: int, steps: int, random_steps: int):
    """The collector of a run: ``frames_per_batch`` steps per batch, uniform-random actions
    (the action spec's ``rand``) for the first ``random_steps``, then ``policy`` with
    its exploration noise. It resets an env when its episode ends, after writing the
    true final observation under ``("next", ...)``. A :class:`~lesr_torchrl.collect.LeanCollector`:
    torchrl's ``Collector`` with its rollout's per-step bookkeeping left out, the same
    batches."""
    from torchrl.envs.utils import ExplorationType

    from lesr_torchrl.collect import LeanCollector

    return LeanCollector(
        env,
        policy,
        frames_per_batch=frames_per_batch,
        total_frames=-(-steps // frames_per_batch) * frames_per_batch,
        init_random_frames=random_steps or None,
        exploration_type=ExplorationType.RANDOM,
        auto_register_policy_transforms=False,
        # Training runs on the CPU: naming the device spares the collector a
        # tensordict cast to the storing device on every step.
        device="cpu",
        # No trajectory ids (a per-step cost): one env, batches in time order, so
        # the LipschitzMonitor splits episodes by done/truncated alone.
        track_traj_ids=False,
    )


def _identity(task: Task, code: CheckedCode | None, config: dict[str, Any]) -> dict[str, Any]:
    from lesr_torchrl.checkpoint import identity

    return identity(task.id, "" if code is None else code.code, config)

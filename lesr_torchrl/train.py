"""One candidate's training run: env + LESR transforms, collector, replay buffer, stock
TorchRL loss, evaluation, Lipschitz monitor -> a :class:`CandidateResult`.

The loop reads as the algorithm (Fujimoto's ``main.py`` for TD3): collect, store,
update, evaluate. Baseline and LESR runs share it: ``code=None`` trains the plain
baseline (``mode="baseline"``), whose ``"joint_state"`` is the source state.

Episode ends: a time limit truncates (the critic bootstraps from the next state), a
termination does not bootstrap; torchrl's losses read ``("next", "terminated")``
for that. Robotics tasks terminate at the first success (the task's rule), and the
successful episodes are counted.

Evaluation: every ``eval_every`` env steps (and once at the end) the deterministic
policy plays ``eval_episodes`` episodes (10; 50 for success-rate tasks) on a
separate env reseeded ``seed + eval_seed_offset`` before each evaluation (so every
evaluation plays the same start states, as Fujimoto's); the episodes are played side
by side, up to ``EVAL_BATCH`` at a time, with one policy call per step for all of them
(:mod:`lesr_torchrl.transforms.episodes`: the same episodes one env would play one
after another). A MuJoCo score is the mean extrinsic return, a robotics score the
success rate. The run's ``score`` is the
mean of the last ``score_last`` evaluations.

Examples:
    >>> from lesr_torchrl.train import TrainConfig, train
    >>> cfg = TrainConfig(steps=300, random_steps=100, eval_every=150, eval_episodes=1)
    >>> result = train("Swimmer-v5", None, cfg)  # doctest: +SKIP
    >>> result.status, len(result.eval_curve)  # doctest: +SKIP
    ('ok', 2)
"""

from __future__ import annotations

import dataclasses
import logging
import os
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

from lesr_torchrl._inert import inert, inert_lines
from lesr_torchrl.codegen.types import CheckedCode
from lesr_torchrl.results import CandidateResult
from lesr_torchrl.tasks.base import Task
from lesr_torchrl.train_config import TrainConfig
from lesr_torchrl.trainer import (  # the loop; these names stay importable from here
    EVAL_BATCH,
    _batch_frames,  # noqa: F401
    _Diverged,
    _identity,
    _Invalid,
    _make_collector,  # noqa: F401  (tests and benchmarks/td3_throughput.py use it)
    _next_eval,  # noqa: F401
    _Run,
    _TimedOut,
)

__all__ = ["EVAL_BATCH", "ProgressFn", "TrainConfig", "save_result", "train"]

_log = logging.getLogger(__name__)

ProgressFn = Callable[[int, int, float, float], None]
"""``progress(step, total_steps, steps_per_s, last_score)``; ``last_score`` is nan
before the first evaluation."""


def train(
    task: Task | str,
    code: CheckedCode | str | None,
    config: TrainConfig | None = None,
    *,
    progress: ProgressFn | None = None,
    on_eval: Callable[[int, float], None] | None = None,
    checkpoint: str | os.PathLike[str] | None = None,
    stop_at: int | None = None,
    on_checkpoint: Callable[[int], None] | None = None,
) -> CandidateResult:
    """Train one pair of functions (or the baseline) and return its result record.

    Never raises for the candidate's own failure: a pair rejected by the checker gives
    status ``"invalid"``, a function that breaks during training ``"failed"`` (with
    the error text), non-finite losses ``"diverged"`` (with the step), the wall-clock
    limit or a call past ``call_limit_s`` ``"timeout"``, the memory limit ``"failed"``
    (``memory: ...``), too many out-of-bound values ``"invalid"``; the partial result
    is kept in every case.

    This runs in the calling process: the per-call and memory limits are enforced by a
    watchdog thread (:mod:`lesr_torchrl.watchdog`), which cannot stop a call stuck in
    one C function or survive a segfault. ``lesr train`` and the search's local
    workers run it in a child process, which contains those too.

    Args:
        task: a task or its registry id.
        code: a :class:`CheckedCode`, module source (checked here with
            ``check_code``), or ``None`` for the baseline.
        config: the hyperparameters (defaults: the references').
        progress: called after each collector batch (and every few hundred
            evaluation steps) with ``(step, total_steps, steps_per_s, last_score)``.
        on_eval: called with ``(step, score)`` after each evaluation.
        checkpoint: a file (a local path or a URI, see :mod:`lesr_torchrl.checkpoint`)
            of this training's state. When it exists the training continues from it
            (networks, optimizers, replay buffer, random generators, curve and
            counters; the env starts a new episode) instead of starting; every
            ``config.checkpoint_every`` env steps and when the run stops sound (status
            ``ok``) the state is written there, so a later call continues. The
            checkpoint must be of this task, pair and training configuration
            (wall-clock, memory, logging and checkpoint settings may differ).
        stop_at: stop after this many env steps (of ``config.steps``, which still
            sets every schedule: the random phase, PPO's learning-rate decay), with
            an evaluation there; ``None``: ``config.steps``. With ``checkpoint``
            this trains one stretch of a longer training (a rung of a race).
        on_checkpoint: called with the env step of the checkpoint on disk: the one
            a continued training started from, then each one written.

    Raises:
        ValueError: ``stop_at`` is not in ``1..config.steps``, or ``checkpoint``
            is unreadable or of another training.

    Examples:
        >>> cfg = TrainConfig(steps=300, random_steps=100, eval_every=150, eval_episodes=1)
        >>> train("Swimmer-v5", None, cfg).status  # doctest: +SKIP
        'ok'
    """
    import torch

    from lesr_torchrl.tasks import get_task

    if isinstance(task, str):
        task = get_task(task)
    config = (config or TrainConfig()).resolved(task)
    result = CandidateResult(
        task=task.id,
        algo=config.algo,
        seed=config.seed,
        config=_config_dict(config),
    )
    start = time.monotonic()
    if isinstance(code, str):
        from lesr_torchrl.codegen import check_code

        verdict = check_code(code, task)
        if not verdict.accepted:
            result.status = "invalid"
            result.error = f"{verdict.stage}: {verdict.reason}"
            return result
        code = verdict.checked
    if code is None:
        config = dataclasses.replace(config, mode="baseline")
        result.config["mode"] = "baseline"
    if stop_at is not None and not 1 <= stop_at <= config.steps:
        raise ValueError(f"stop_at={stop_at!r}: must be in 1..steps ({config.steps})")
    saved = None
    if checkpoint is not None:
        from lesr_torchrl.checkpoint import checkpoint_exists, load_for

        if checkpoint_exists(checkpoint):
            saved = load_for(checkpoint, _identity(task, code, result.config))
    threads = torch.get_num_threads()
    torch.set_num_threads(config.num_threads)
    run = _Run(task, code, config, result, start, progress, on_eval, on_checkpoint)
    run.checkpoint, run.saved = checkpoint, saved
    run.end = config.steps if stop_at is None else stop_at
    from lesr_torchrl.transforms import CandidateFunctionError, CandidateTimeoutError
    from lesr_torchrl.watchdog import CallTimeout, MemoryLimitExceeded, memory_limit

    guard = memory_limit(config.memory_limit_mb)
    try:
        with guard:
            run.execute()
    except CandidateTimeoutError as err:
        result.status = "timeout"
        result.error = str(err)
    except CallTimeout:  # fired just as a call returned: the call still overran
        result.status = "timeout"
        result.error = (
            f"a candidate function call ran past its per-call limit "
            f"({config.call_limit_s or 'derived'} s) and was stopped"
        )
    except MemoryLimitExceeded:
        result.status = "failed"
        result.error = (
            f"memory: the training process used {guard.details.get('rss_mb', 0):.0f} MiB, "
            f"past its limit of {config.memory_limit_mb:g} MiB (memory_limit_mb); a candidate "
            "function that keeps state between calls, or a replay buffer too large for it"
        )
    except _Invalid as err:
        result.status = "invalid"
        result.error = str(err)
    except _Diverged as err:
        result.status = "diverged"
        result.diverged_step = err.step
        result.error = str(err)
    except _TimedOut:
        result.status = "timeout"
        result.error = f"wall-clock limit of {config.time_limit_s} s reached"
    except Exception as err:  # the candidate's failure, reported not raised
        if config.raise_errors and not isinstance(err, CandidateFunctionError):
            raise
        result.status = "failed"
        # A traceback quotes the candidate's exception text: inert, line by line.
        result.error = (
            inert(str(err))
            if isinstance(err, CandidateFunctionError)
            else inert_lines("".join(traceback.format_exception(err)).strip())
        )
        if not isinstance(err, CandidateFunctionError):
            _log.error("training %s failed:\n%s", task.id, result.error)
    finally:
        torch.set_num_threads(threads)
        run.finish()
        result.wall_time_s = run.prior_wall_s + time.monotonic() - start
    return result


def _config_dict(config: TrainConfig) -> dict[str, Any]:
    d = dataclasses.asdict(config)
    d["hidden"] = list(d["hidden"]) if d["hidden"] is not None else None
    if not d["algo_options"]:
        # a record (and a checkpoint's identity) of a run without options stays as it was
        del d["algo_options"]
    return d


def save_result(result: CandidateResult, directory: str | os.PathLike) -> Path:
    """Write ``result.json`` and ``curve.csv`` (``step,score``) into ``directory``, atomically.

    Args:
        result: the record from :func:`train`.
        directory: created if missing.

    Returns:
        The path of ``result.json``.

    Examples:
        >>> import tempfile
        >>> from lesr_torchrl.results import CandidateResult
        >>> r = CandidateResult(task="Swimmer-v5", algo="td3", seed=0, eval_curve=[(5000, 1.5)])
        >>> save_result(r, tempfile.mkdtemp()).name
        'result.json'
    """
    from lesr_torchrl.rundir import write_result

    return write_result(directory, result)

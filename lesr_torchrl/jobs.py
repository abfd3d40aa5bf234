"""One training as an executor runs it: the :class:`TrainJob` record,
:func:`run_candidate` (the one task function of every executor) and :func:`run_jobs`
(the one way the search, ``lesr train`` and the benchmarks train jobs).

A job is a plain value (task id, the checked pair, the TrainConfig fields), so it
crosses a process or a Ray task unchanged; :func:`run_candidate` takes a
:class:`TrainJob` and returns a :class:`~lesr_torchrl.results.CandidateResult`.
:func:`run_jobs` hands jobs to an executor and gives back one result per job, a
worker that died included (its curve so far kept); :mod:`lesr_torchrl.executors` only
runs functions.
"""

from __future__ import annotations

import traceback
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

from lesr_torchrl._inert import inert_lines
from lesr_torchrl.codegen.types import CheckedCode
from lesr_torchrl.executors import TaskFailure
from lesr_torchrl.results import CandidateResult

__all__ = ["TrainJob", "failure_result", "run_candidate", "run_jobs"]


@dataclass(frozen=True)
class TrainJob:
    """One training of one pair (or of the baseline).

    Args:
        task: the task id.
        config: fields of :class:`~lesr_torchrl.train.TrainConfig`.
        checked: the checked pair; ``None`` trains the baseline.
        task_files: task files to register first (custom tasks).
        task_def: the task's ``Task.to_dict()``, registered first: a task the driver
            registered in its own process only (``register_task``).
        reward_components: also compute the EUREKA-style statistics of each reward
            component of the code, stored in ``episode_stats["reward_components"]``.
        stop_at: train up to this env step only (a rung of a race); ``None``: all
            of ``config["steps"]``.
        checkpoint: the training's checkpoint file: continued from when it exists,
            written when the training stops sound (see :func:`~lesr_torchrl.train.train`).

    Examples:
        >>> job = TrainJob("Swimmer-v5", {"steps": 150})
        >>> TrainJob.from_dict(job.to_dict()) == job
        True
    """

    task: str
    config: dict[str, Any] = field(default_factory=dict)
    checked: CheckedCode | None = None
    task_files: tuple[str, ...] = ()
    task_def: dict[str, Any] | None = None
    reward_components: bool = False
    stop_at: int | None = None
    checkpoint: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return {
            "task": self.task,
            "task_files": list(self.task_files),
            "task_def": self.task_def,
            "checked": self.checked.to_dict() if self.checked is not None else None,
            "config": dict(self.config),
            "reward_components": self.reward_components,
            "stop_at": self.stop_at,
            "checkpoint": self.checkpoint,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TrainJob:
        """The job from :meth:`to_dict`; every key but ``task`` may be missing."""
        checked = d.get("checked")
        return cls(
            task=d["task"],
            config=dict(d.get("config") or {}),
            checked=CheckedCode.from_dict(checked) if checked else None,
            task_files=tuple(d.get("task_files") or ()),
            task_def=d.get("task_def") or None,
            reward_components=bool(d.get("reward_components")),
            stop_at=d.get("stop_at"),
            checkpoint=d.get("checkpoint"),
        )


def run_candidate(
    job: TrainJob | dict[str, Any], progress: Callable[[dict], None] | None = None
) -> CandidateResult:
    """Train one job and return its result record.

    Plain values in and out (a job's :meth:`TrainJob.to_dict` is accepted too), so it
    crosses a process or a Ray task unchanged. Never raises: any failure, including
    one in an import, comes back as a result with ``status="failed"`` and the error
    text.

    Args:
        job: the training.
        progress: called with a dict (``steps``, ``total``, ``sps``, ``score``)
            while training, with ``{"eval": [step, score]}`` after each evaluation
            (what the driver keeps as the curve should the worker die) and with
            ``{"checkpoint": step}`` for the checkpoint on disk (the one a continued
            training started from, then each one written: where a retry goes on from).

    Examples:
        >>> run_candidate(TrainJob("no-such-task")).status
        'failed'
    """
    payload = job.to_dict() if isinstance(job, TrainJob) else job
    config_fields = dict(payload.get("config") or {})
    try:
        from lesr_torchrl.tasks import get_task, load_task_file
        from lesr_torchrl.train import TrainConfig, train

        job = TrainJob.from_dict(payload)
        for path in job.task_files:
            load_task_file(path, overwrite=True)
        if job.task_def:
            from lesr_torchrl.tasks import register_task
            from lesr_torchrl.tasks.base import Task

            register_task(Task.from_dict(job.task_def), overwrite=True)
        task = get_task(job.task)
        config = TrainConfig(**config_fields)
        report = on_eval = on_checkpoint = None
        if progress is not None:

            def report(step, total, steps_per_s, last_score) -> None:
                progress({"steps": step, "total": total, "sps": steps_per_s, "score": last_score})

            def on_eval(step: int, score: float) -> None:
                progress({"eval": [int(step), float(score)]})

            def on_checkpoint(step: int) -> None:
                progress({"checkpoint": int(step)})

        result = train(
            task,
            job.checked,
            config,
            progress=report,
            on_eval=on_eval,
            checkpoint=job.checkpoint,
            stop_at=job.stop_at,
            on_checkpoint=on_checkpoint,
        )
        if job.reward_components and job.checked is not None:
            result.episode_stats["reward_components"] = _reward_components(task, job.checked.code)
        return result
    except Exception:
        return CandidateResult(
            task=str(payload.get("task")),
            algo=str(config_fields.get("algo", "")),
            seed=int(config_fields.get("seed", 0) or 0),
            status="failed",
            error=inert_lines(traceback.format_exc()),  # may quote candidate text
        )


def run_jobs(
    executor: Any,
    jobs: Sequence[TrainJob],
    *,
    on_progress: Callable[[int, dict], None] | None = None,
    timeouts: Sequence[float | None] | None = None,
    prior_curves: Sequence[Sequence[tuple[int, float]]] | None = None,
    retries: int = 0,
) -> Iterator[tuple[int, CandidateResult]]:
    """Train ``jobs`` on ``executor`` and yield ``(index, result)`` as each ends.

    A job whose worker was killed from outside (SIGKILL, SIGTERM, a lost Ray node) is
    trained again, up to ``retries`` times, from its last checkpoint (a job with a
    ``checkpoint`` file continues from it; see :func:`~lesr_torchrl.train.train`);
    ``on_progress`` then receives ``{"event": "retry", "attempt": k, "error": ...,
    "resumed_from": step}``. A job whose worker ended without a result otherwise
    (killed past its limits, hung, crashed, or out of retries) still yields one:
    :func:`failure_result`, with the curve the worker reported before it ended.

    Args:
        executor: an executor of :mod:`lesr_torchrl.executors`.
        jobs: the trainings.
        on_progress: called with ``(index, info)`` for every progress report of a
            worker (see :func:`run_candidate`).
        timeouts: per job, seconds before the executor kills it (``None``: none).
        prior_curves: per job, the curve it continues (a training resumed from its
            checkpoint), kept in front of what its worker reports.
        retries: how many times a job whose worker was killed from outside is
            trained again.

    Examples:
        >>> from lesr_torchrl.executors import InlineExecutor
        >>> [(i, r.status) for i, r in run_jobs(InlineExecutor(), [TrainJob("no-such")])]
        [(0, 'failed')]
    """
    curves = [list(c) for c in prior_curves] if prior_curves else [[] for _ in jobs]
    # Where each job goes on from if trained again: the step of its checkpoint on disk
    # (its worker reports it), else its start.
    saved = [0] * len(jobs)
    retried = [0] * len(jobs)

    def progress(index: int, info: dict) -> None:
        if "eval" in info:  # kept as the curve of a worker that dies later
            curves[index].append((int(info["eval"][0]), float(info["eval"][1])))
        if "checkpoint" in info:
            saved[index] = int(info["checkpoint"])
        if info.get("event") == "retry":
            retried[index] = int(info.get("attempt", retried[index] + 1))
            if jobs[index].checkpoint is None:
                saved[index] = 0
            # the points past the checkpoint are trained again
            curves[index] = [p for p in curves[index] if p[0] <= saved[index]]
            info = {**info, "resumed_from": saved[index]}
        if on_progress is not None:
            on_progress(index, info)

    kwargs = [{"job": job} for job in jobs]
    # an executor of one's own need not know retries until it is asked for them
    extra = {"retries": retries} if retries else {}
    for index, outcome in executor.map(
        run_candidate, kwargs, on_progress=progress, timeouts=timeouts, **extra
    ):
        job = jobs[index]
        if isinstance(outcome, TaskFailure):
            result = failure_result(outcome, job.task, job.config, curves[index])
            if retried[index]:
                result.error += f" (after {retried[index]} retries from its checkpoint)"
            yield index, result
        elif isinstance(outcome, CandidateResult):
            yield index, outcome
        else:  # a worker of an earlier version: the dict form
            yield index, CandidateResult.from_dict(outcome)


def _reward_components(task, code: str) -> dict[str, Any]:
    """EUREKA's feedback numbers: each reward component's statistics on the states
    of a short random-policy rollout; an error text if the code fails on them."""
    from lesr_torchrl.eureka import component_statistics
    from lesr_torchrl.tasks import sample_source_states

    try:
        return component_statistics(code, sample_source_states(task, n=256, seed=0))
    except Exception as err:  # the generated code's failure is feedback, not a crash
        nan = float("nan")
        return {"error": {"mean": nan, "std": nan, "min": nan, "max": nan, "text": str(err)}}


def failure_result(
    failure: TaskFailure,
    task: str,
    config: dict[str, Any],
    curve: Sequence[tuple[int, float]] = (),
) -> CandidateResult:
    """The result record of a training whose call ended without one.

    Status ``timeout`` for a wall-clock limit or a silent worker, else ``failed``;
    ``curve`` (the points the worker reported before it ended) is kept, and the
    score taken from it as :func:`~lesr_torchrl.train.train` would.

    Examples:
        >>> r = failure_result(TaskFailure("hung", "hung: no progress"), "Swimmer-v5", {},
        ...                    [(5, 2.0)])
        >>> r.status, r.steps, r.score
        ('timeout', 5, 2.0)
    """
    curve = [(int(step), float(score)) for step, score in curve]
    result = CandidateResult(
        task=task,
        algo=str(config.get("algo", "")),
        seed=int(config.get("seed", 0) or 0),
        status="timeout" if failure.kind in ("timeout", "hung") else "failed",
        error=inert_lines(failure.error),
        eval_curve=curve,
        steps=curve[-1][0] if curve else 0,
        config=dict(config),
    )
    if curve:
        last = [score for _, score in curve][-int(config.get("score_last", 5)) :]
        result.score = sum(last) / len(last)
    return result

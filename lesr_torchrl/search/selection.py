"""The search's selection and the final evaluation's record (light: no torch).

:func:`select_best` picks the best candidate over all iterations and writes
``best/``; :func:`search_steps` counts what the search trained; :func:`final_summary`
reads the final runs back into ``final/summary.json``'s record. Plain values in and
out: the loop hands them its run directory, its schedule and its settings.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from lesr_torchrl import rundir
from lesr_torchrl.records import ArmSummary, BestSummary, FinalSummary
from lesr_torchrl.results import CandidateRecord, mean_std
from lesr_torchrl.search.feedback import improvement

__all__ = ["final_summary", "search_steps", "select_best"]


def select_best(
    run_dir: Path, everything: Sequence[CandidateRecord], schedule: Any, n_small: int
) -> CandidateRecord | None:
    """The best trained candidate (highest score; the earliest wins a tie), its code and
    summary written to ``best/``; ``None`` (and why, in ``best/summary.json``) if no
    candidate trained soundly.

    Scores compare at equal training only, as the schedule says
    (:meth:`~lesr_torchrl.search.schedules.Schedule.selectable`): a race's stopped
    candidates (scored part way) do not compete with those trained fully.
    """
    ok = [c for c in everything if c.status == "ok" and math.isfinite(c.score)]
    if not ok:
        rundir.write_best(
            run_dir, BestSummary(found=False, reason="no candidate trained successfully")
        )
        return None
    full = [c for c in ok if schedule.selectable(steps=c.steps, n_small=n_small)]
    ok = full or ok
    best = max(ok, key=lambda c: (c.score, -c.iteration, -c.sample))
    d = rundir.candidate_dir(run_dir, best.iteration, best.sample)
    rundir.write_text(rundir.best_dir(run_dir) / rundir.CODE, best.code)
    summary = BestSummary(
        found=True,
        iteration=best.iteration,
        sample=best.sample,
        score=best.score,
        n_features=best.n_features,
        lipschitz=best.lipschitz,
        lipschitz_names=best.lipschitz_names,
        source_dim=best.source_dim,
        candidate_dir=str(d.relative_to(run_dir)),
    )
    rundir.write_best(run_dir, summary)
    return best


def search_steps(run_dir: Path) -> int:
    """Env steps the search trained, every candidate as trained (failed ones too)."""
    total = 0
    for folder in rundir.iteration_dirs(run_dir):
        for cand in rundir.candidate_dirs(folder):
            result = rundir.read_result(cand, default=None)
            if result is not None:
                total += int(result.steps or 0)
    return total


def final_summary(
    run_dir: Path,
    *,
    task_id: str,
    metric: str,
    seeds: Sequence[int],
    n_final: int,
    final_budget: str,
    algo: str,
    method: str,
    have_best: bool,
    search_steps: int,
    baseline_steps: int,
) -> FinalSummary:
    """``final/summary.json``'s record from the final runs' results on disk."""

    def arm(name: str) -> ArmSummary:
        scores, statuses = [], []
        for seed in seeds:
            r = rundir.read_result(rundir.final_run_dir(run_dir, name, seed))
            scores.append(r.score)
            statuses.append(r.status)
        mean, std = mean_std(scores)
        return ArmSummary(scores=scores, statuses=statuses, mean=mean, std=std)

    baseline = arm("baseline")
    ours = arm("best") if have_best else None
    return FinalSummary(
        task=task_id,
        metric=metric,
        improvement_name="PI" if metric == "success" else "RPI",
        seeds=list(seeds),
        n_final=n_final,
        # What each figure cost: the search's env steps (all candidates, as trained),
        # each final run's, and the baseline's (per seed).
        search_steps=search_steps,
        final_budget=final_budget,
        baseline_steps=baseline_steps,
        algo=algo,
        method=method,
        baseline=baseline,
        best=ours,
        improvement=improvement(ours.mean, baseline.mean, metric) if ours else float("nan"),
    )

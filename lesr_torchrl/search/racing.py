"""Successive halving over one iteration's candidates (``--schedule halving``).

Every valid candidate trains to the first rung; the better ``1/eta`` of them by score
(at least one) continue to the next rung, each from its own checkpoint (networks,
optimizers, replay buffer: :mod:`lesr_torchrl.checkpoint`), and so on; the last rung
ends at ``n_small``. Rungs lie at ``n_small / eta**k``: with the defaults (``eta=2``,
three rungs) at a quarter, half and all of ``n_small``, and K=6 candidates train
6 x 1/4 + 3 x 1/4 + 1 x 1/2 = 2.75 budgets instead of 6. A stopped candidate keeps its
result as trained (its curve, its partial Lipschitz constants, its steps), which the
feedback prompt shows with how far it trained.

The race is written to ``iter_<i>/race.json`` after each rung (its budget, entrants,
their scores and steps, who continued), so a resumed run picks it up at the first
unfinished rung: a candidate whose ``result.json`` reached the rung is not trained
again, one killed mid-rung continues from its checkpoint of the rung before. The
checkpoints are deleted when the iteration's race is over.

Examples:
    >>> rung_budgets(800_000, 2, 3)
    [200000, 400000, 800000]
    >>> [n_continuing(n, 2) for n in (6, 3, 1)]
    [3, 1, 1]
    >>> survivors({"a": 1.0, "b": float("nan"), "c": 3.0, "d": 1.0}, 2)
    ['c', 'a']
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from pathlib import Path

from lesr_torchrl import rundir
from lesr_torchrl.checkpoint import checkpoint_exists, remove_checkpoint
from lesr_torchrl.records import RaceRecord, RungRecord
from lesr_torchrl.results import CandidateResult
from lesr_torchrl.search.schedules import Jobs

__all__ = ["n_continuing", "reached", "rung_budgets", "run_race", "survivors"]


def rung_budgets(n_small: int, eta: int, rungs: int) -> list[int]:
    """The env step each rung ends at, ``round(n_small / eta**(rungs - 1 - k))``.

    Raises:
        ValueError: two rungs would end at the same step (``n_small`` too small for
            that many rungs), named with the numbers.
    """
    budgets = [max(1, round(n_small / eta ** (rungs - 1 - k))) for k in range(rungs)]
    if len(set(budgets)) != len(budgets):
        raise ValueError(
            f"--rungs {rungs} with --eta {eta} needs a larger --n-small than {n_small}: the "
            f"rungs would end at steps {budgets}; use fewer rungs"
        )
    return budgets


def n_continuing(n_entered: int, eta: int) -> int:
    """How many of a rung's ``n_entered`` candidates continue: ``n // eta``, at least 1."""
    return max(1, n_entered // eta)


def survivors(scores: dict[str, float], keep: int) -> list[str]:
    """The ``keep`` best keys by score, best first; a tie goes to the earlier key and a
    non-finite score (a failed candidate) never continues."""
    order = list(scores)
    ok = [k for k in order if math.isfinite(scores[k])]
    ok.sort(key=lambda k: (-scores[k], order.index(k)))
    return ok[:keep]


def run_race(
    folder: Path,
    entrants: Jobs,
    budgets: list[int],
    eta: int,
    train: Callable[[Jobs, int], None],
) -> RaceRecord:
    """Race ``entrants`` (key -> (candidate dir, its full-budget job)) over ``budgets``.

    ``train(jobs, rung)`` trains the jobs of rung ``rung`` (counted from 0) whose
    result has not reached their ``stop_at`` and writes each ``result.json`` (the
    search's ``_run_jobs``). Returns the race record (also written to
    ``folder / race.json``).
    """
    try:
        record = rundir.read_race(folder, default=None)
    except (ValueError, TypeError):  # not a race record: the race starts over
        record = None
    if record is None or record.budgets != budgets:
        record = RaceRecord(schedule="halving", eta=eta, budgets=list(budgets))
    alive = list(entrants)
    for r, budget in enumerate(budgets):
        if r < len(record.rungs):  # finished before a resume
            alive = list(record.rungs[r].continued)
            continue
        jobs: Jobs = {}
        for key in alive:
            d, job = entrants[key]
            ckpt = _checkpoint(d, job)
            if r > 0 and not reached(d, budget) and not checkpoint_exists(ckpt):
                _lost_checkpoint(d, ckpt, budgets[r - 1])
                continue
            jobs[key] = (d, dataclasses.replace(job, stop_at=budget, checkpoint=ckpt))
        train(jobs, r)
        results = {key: rundir.read_result(entrants[key][0], default=None) for key in alive}
        scores = {
            key: res.score if res is not None and res.status == "ok" else float("nan")
            for key, res in results.items()
        }
        last = r == len(budgets) - 1
        continued = [] if last else survivors(scores, n_continuing(len(alive), eta))
        record.rungs.append(
            RungRecord(
                budget=budget,
                entered=alive,
                scores=scores,
                steps={k: (res.steps if res else 0) for k, res in results.items()},
                continued=continued,
            )
        )
        rundir.write_race(folder, record)
        alive = continued
    for d, job in entrants.values():
        remove_checkpoint(_checkpoint(d, job))
    return record


def _checkpoint(d: Path, job) -> str:
    """The entrant's checkpoint: its job's (``--checkpoint-dir``), else in its directory."""
    return job.checkpoint or str(d / rundir.CHECKPOINT)


def reached(d: Path, budget: int) -> bool:
    """The training in ``d`` has a result that reached step ``budget``, or stopped
    unsound (it will not continue either way)."""
    res = rundir.read_result(d, default=None)
    return res is not None and (res.status != "ok" or res.steps >= budget)


def _lost_checkpoint(d: Path, ckpt: str, previous: int) -> None:
    """A continuing candidate without its checkpoint: recorded failed, not restarted."""
    res = rundir.read_result(d, default=None) or CandidateResult(task="", algo="", seed=0)
    res.status = "failed"
    res.error = (
        f"its checkpoint ({ckpt}) of the rung ending at step {previous:,} "
        "is missing, so it cannot continue; it was not restarted from scratch"
    )
    rundir.write_result(d, res)

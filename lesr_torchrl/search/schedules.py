"""How an iteration's candidates train (``--schedule``): one object per schedule behind
one protocol, so the loop keeps Algorithm 1 only and the report and the prompts ask
the object instead of testing names (light: no torch).

A schedule decides which candidates train to which step (:meth:`Schedule.train`),
which of them the selection may pick (:meth:`Schedule.selectable`), and how a record
is described (:attr:`Schedule.verb` in the progress line, :attr:`Schedule.stopped_by`
for a candidate it stopped short, :meth:`Schedule.settings_text` and
:meth:`Schedule.iteration_text` in the report). ``full`` (the paper's: every
candidate ``n_small`` steps) and ``halving`` (successive halving,
:mod:`lesr_torchrl.search.racing`) are registered here; :func:`register_schedule` adds
one from outside the package, constructed from the :class:`SearchConfig` (its own
options in ``SearchConfig.schedule_options``).

Examples:
    >>> from lesr_torchrl.search import SearchConfig
    >>> s = make_schedule(SearchConfig(task="Swimmer-v5", schedule="halving", n_small=800))
    >>> s.verb, s.budgets, s.selectable(steps=400, n_small=800)
    ('racing', [200, 400, 800], False)
    >>> make_schedule(SearchConfig(task="Swimmer-v5")).selectable(steps=400, n_small=800)
    True
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from lesr_torchrl.jobs import TrainJob
    from lesr_torchrl.search.config import SearchConfig

__all__ = [
    "FullSchedule",
    "HalvingSchedule",
    "Schedule",
    "make_schedule",
    "register_schedule",
    "schedule_names",
]

#: key -> (candidate directory, its full-budget job).
Jobs = dict[str, tuple[Path, "TrainJob"]]
#: Trains the jobs whose result is not on disk yet (or has not reached the job's
#: ``stop_at``) and writes each ``result.json``: the search's ``_run_jobs``.
RunJobs = Callable[[Jobs], None]


class Schedule:
    """The protocol every schedule follows; the base class trains every candidate its
    whole budget at once (``full``'s behaviour), so a subclass overrides what differs.

    Attributes:
        name: the ``--schedule`` value.
        verb: how the progress line calls an iteration's training ("training").
        stopped_by: who stopped a candidate short of its budget, in the prompt's and
            report's words ("the race"); "" if it never does.
        options: the keys of ``SearchConfig.schedule_options`` it reads; any other
            key is refused at the config's construction.
    """

    name = "full"
    verb = "training"
    stopped_by = ""
    options: tuple[str, ...] = ()

    def __init__(self, config: SearchConfig) -> None:
        self.config = config

    # --------------------------------------------------------------- validation
    def check(self) -> None:
        """Refuse an impossible setting (``ValueError``, one line) at the config's
        construction, before anything is written; a subclass calls ``super().check()``
        first (the options' keys)."""
        unknown = sorted(set(self.config.schedule_options) - set(self.options))
        if unknown:
            takes = f"it takes {', '.join(self.options)}" if self.options else "it takes none"
            raise ValueError(
                f"schedule_options {', '.join(unknown)}: not an option of schedule "
                f"{self.name!r} ({takes})"
            )

    def warnings(self, random_steps: int) -> list[str]:
        """What to warn about before the run starts (``random_steps``: the resolved
        random steps before learning)."""
        return []

    # ----------------------------------------------------------------- training
    def train(
        self, folder: Path, jobs: Jobs, run_jobs: RunJobs, stage: Callable[[str], None]
    ) -> Any:
        """Train one iteration's ``jobs`` (in ``folder``, the iteration's directory).

        ``stage(text)`` shows what is being done. Returns the schedule's record of the
        iteration (its own type, e.g. halving's
        :class:`~lesr_torchrl.records.RaceRecord`; shown by :meth:`iteration_text`), or
        ``None``.
        """
        run_jobs(jobs)
        return None

    def selectable(self, *, steps: int, n_small: int) -> bool:
        """Whether a candidate trained ``steps`` of ``n_small`` may be selected as the
        best: scores compare at equal training only."""
        return True

    # ------------------------------------------------------------------- report
    def settings_text(self, records: list[Any]) -> str:
        """The report's ``schedule`` setting (``records``: each iteration's record, as
        :meth:`read_record` reads it)."""
        return f"{self.name} (every candidate N_small steps)"

    def iteration_text(self, record: Any) -> str | None:
        """A line under an iteration's table in the report, or ``None``."""
        return None

    def read_record(self, folder: Path) -> Any:
        """The record :meth:`train` left in ``folder`` (the report reads it)."""
        return None


class FullSchedule(Schedule):
    """Every valid candidate trains ``n_small`` steps (the paper's)."""


class HalvingSchedule(Schedule):
    """Successive halving (:mod:`lesr_torchrl.search.racing`): every candidate trains to
    the first rung, the better ``1/eta`` continue from their checkpoints, ..., the last
    rung ends at ``n_small``; only candidates trained to ``n_small`` are selectable."""

    name = "halving"
    verb = "racing"
    stopped_by = "the race"

    def check(self) -> None:
        super().check()
        self.budgets  # noqa: B018 (ValueError if the rungs are too fine)

    @property
    def budgets(self) -> list[int]:
        from lesr_torchrl.search.racing import rung_budgets

        cfg = self.config
        return rung_budgets(cfg.n_small, cfg.eta, cfg.rungs)

    def warnings(self, random_steps: int) -> list[str]:
        first = self.budgets[0]
        out = []
        if first <= random_steps:
            out.append(
                f"--schedule halving: the first rung ends at step {first}, inside the "
                f"{random_steps} random steps before learning: it ranks untrained policies "
                "(raise --n-small, or lower random_steps with --train-set)"
            )
        cfg = self.config
        remote = cfg.executor == "ray" and cfg.ray_address not in (None, "local")
        if remote and cfg.checkpoint_dir is None:
            out.append(
                f"--schedule halving on the Ray cluster {cfg.ray_address}: each candidate's "
                "checkpoint is a file in the run directory, which every Ray worker must see "
                "(shared storage), or give --checkpoint-dir URI (s3://..., a shared path)"
            )
        return out

    def train(
        self, folder: Path, jobs: Jobs, run_jobs: RunJobs, stage: Callable[[str], None]
    ) -> Any:
        from lesr_torchrl.search.racing import run_race

        if not jobs:
            return None
        budgets = self.budgets

        def train_rung(rung_jobs: Jobs, r: int) -> None:
            stage(
                f"rung {r + 1}/{len(budgets)}, {len(rung_jobs)} candidates to step {budgets[r]:,}"
            )
            run_jobs(rung_jobs)

        return run_race(folder, jobs, budgets, self.config.eta, train_rung)

    def selectable(self, *, steps: int, n_small: int) -> bool:
        return steps >= n_small

    def settings_text(self, records: list[Any]) -> str:
        eta = self.config.eta
        budgets = next((r.budgets for r in records if r is not None and r.budgets), None)
        if not budgets:
            return f"halving (eta {eta}, {self.config.rungs} rungs)"
        return f"halving (eta {eta}; rungs end at {', '.join(f'{b:,}' for b in budgets)})"

    def iteration_text(self, record: Any) -> str | None:
        if record is None:
            return None
        rungs = "; ".join(
            f"to step {r.budget:,}: {len(r.entered)} trained, "
            + (f"{len(r.continued)} continued" if r.continued else "done")
            for r in record.rungs
        )
        return (
            f"Raced (successive halving, eta {record.eta}): {rungs}. A candidate "
            "stopped short of N_small is scored at its last step."
        )

    def read_record(self, folder: Path) -> Any:
        from lesr_torchrl import rundir

        try:
            return rundir.read_race(folder, default=None)
        except (ValueError, TypeError):  # not a race record
            return None


_SCHEDULES: dict[str, Callable[[SearchConfig], Schedule]] = {}


def register_schedule(
    name: str, factory: Callable[[SearchConfig], Schedule], *, replace: bool = False
) -> None:
    """Make ``name`` a ``--schedule`` choice built by ``factory(config)``.

    Args:
        name: the choice (letters, digits, ``_``, ``-``).
        factory: called with the run's :class:`SearchConfig` (a :class:`Schedule`
            subclass itself will do); its options are ``config.schedule_options``.
        replace: allow replacing a registered schedule.

    Raises:
        ValueError: a bad name, or the name is taken.

    Examples:
        >>> register_schedule("full", FullSchedule)
        Traceback (most recent call last):
        ...
        ValueError: schedule 'full' is registered already (replace=True)
    """
    if not isinstance(name, str) or not name.replace("_", "").replace("-", "").isalnum():
        raise ValueError(f"schedule name {name!r}: use letters, digits, '_' or '-'")
    if not callable(factory):
        raise TypeError(f"register_schedule({name!r}, ...): the factory is not callable")
    if name in _SCHEDULES and not replace:
        raise ValueError(f"schedule {name!r} is registered already (replace=True)")
    _SCHEDULES[name] = factory


def schedule_names() -> tuple[str, ...]:
    """The registered schedules, ``full`` and ``halving`` first."""
    return tuple(_SCHEDULES)


def make_schedule(config: SearchConfig) -> Schedule:
    """The schedule object of ``config.schedule``.

    Raises:
        ValueError: no such schedule (naming the registered ones), or its factory
            refused the config.
    """
    try:
        factory = _SCHEDULES[config.schedule]
    except (KeyError, TypeError):
        raise ValueError(
            f"schedule={config.schedule!r} is not one of {', '.join(schedule_names())}"
        ) from None
    schedule = factory(config)
    if not isinstance(schedule, Schedule):
        raise TypeError(
            f"schedule {config.schedule!r}: its factory returned "
            f"{type(schedule).__name__}, not a Schedule"
        )
    return schedule


register_schedule("full", FullSchedule)
register_schedule("halving", HalvingSchedule)

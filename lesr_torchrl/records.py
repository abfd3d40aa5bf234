"""The record type of each run-directory file (light: no torch).

One dataclass per JSON file a run directory holds, besides ``result.json``
(:class:`~lesr_torchrl.results.CandidateResult`): a candidate's ``check.json``
(:class:`CheckRecord`), ``best/summary.json`` (:class:`BestSummary`),
``final/summary.json`` (:class:`FinalSummary`, one :class:`ArmSummary` per arm), an
iteration's ``race.json`` (:class:`RaceRecord` of :class:`RungRecord`) and the
``summary.json`` of ``lesr train`` (:class:`TrainSummary`). :mod:`lesr_torchrl.rundir`
reads and writes them; the search, the report, ``lesr train`` and the benchmarks pass
them around instead of dicts.

``to_dict`` writes exactly the JSON the files have always held (the same keys in the
same order), and ``from_dict`` reads any file an earlier version wrote: a missing key
takes its default, an unknown one is ignored.

Examples:
    >>> rec = CheckRecord(accepted=False, attempts=2, reasons=["no code", "bad dim"])
    >>> rec.to_dict()
    {'accepted': False, 'attempts': 2, 'reasons': ['no code', 'bad dim']}
    >>> CheckRecord.from_dict(rec.to_dict()) == rec
    True
    >>> BestSummary(found=False, reason="none trained").to_dict()
    {'found': False, 'reason': 'none trained'}
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from lesr_torchrl.codegen.types import CheckedCode

__all__ = [
    "ArmSummary",
    "BestSummary",
    "CheckRecord",
    "FinalSummary",
    "RaceRecord",
    "RungRecord",
    "TrainPlan",
    "TrainSummary",
]

_NAN = float("nan")


def _known(cls: type, d: dict[str, Any]) -> dict[str, Any]:
    names = {f.name for f in dataclasses.fields(cls)}
    return {k: v for k, v in d.items() if k in names}


@dataclass
class CheckRecord:
    """``iter_<i>/cand_<k>/check.json``: how one slot's answers fared.

    Attributes:
        accepted: an answer passed every check.
        attempts: answers asked for (the first and each retry).
        reasons: the rejection reason of each rejected answer, in order.
        checked: the accepted pair, as checked; ``None`` if none was.
    """

    accepted: bool = False
    attempts: int = 0
    reasons: list[str] = field(default_factory=list)
    checked: CheckedCode | None = None

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "accepted": self.accepted,
            "attempts": self.attempts,
            "reasons": list(self.reasons),
        }
        if self.checked is not None:
            d["checked"] = self.checked.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> CheckRecord:
        checked = d.get("checked")
        return cls(
            accepted=bool(d.get("accepted", False)),
            attempts=int(d.get("attempts", 0) or 0),
            reasons=[str(r) for r in d.get("reasons") or []],
            checked=CheckedCode.from_dict(checked) if checked else None,
        )


@dataclass
class BestSummary:
    """``best/summary.json``: the pair the search selected, or why there is none.

    Attributes:
        found: a candidate was selected.
        reason: why none was (when not ``found``).
        iteration, sample: where the best candidate is.
        score: its search score.
        n_features: its extra features.
        lipschitz, lipschitz_names, source_dim: its per-dimension constants.
        candidate_dir: its folder, relative to the run directory.
    """

    found: bool = False
    reason: str = ""
    iteration: int = -1
    sample: int = -1
    score: float = _NAN
    n_features: int = 0
    lipschitz: list[float] = field(default_factory=list)
    lipschitz_names: list[str] = field(default_factory=list)
    source_dim: int = 0
    candidate_dir: str = ""

    def to_dict(self) -> dict[str, Any]:
        if not self.found:
            return {"found": False, "reason": self.reason}
        d = dataclasses.asdict(self)
        del d["reason"]
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> BestSummary:
        return cls(**_known(cls, d))


@dataclass
class ArmSummary:
    """One arm (the best pair, or the baseline) of ``final/summary.json``."""

    scores: list[float] = field(default_factory=list)
    statuses: list[str] = field(default_factory=list)
    mean: float = _NAN
    std: float = _NAN

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ArmSummary:
        return cls(**_known(cls, d))


@dataclass
class FinalSummary:
    """``final/summary.json``: the final evaluation of the best pair and the baseline.

    Attributes:
        task, metric: the task and its metric (``return`` or ``success``).
        improvement_name: ``RPI`` (MuJoCo) or ``PI`` (robotics).
        seeds, n_final: the final runs' seeds and steps.
        search_steps: env steps the search trained (every candidate, as trained).
        final_budget: ``same`` or ``equal``; baseline_steps: the baseline's per seed.
        algo, method: the algorithm and the method (``lesr``, ``eureka``).
        baseline, best: the arms (``best`` is ``None`` when no pair was found).
        improvement: RPI or PI of ``best`` over ``baseline`` (NaN without a best).
    """

    task: str = ""
    metric: str = "return"
    improvement_name: str = "RPI"
    seeds: list[int] = field(default_factory=list)
    n_final: int = 0
    search_steps: int = 0
    final_budget: str = "same"
    baseline_steps: int = 0
    algo: str = "td3"
    method: str = "lesr"
    baseline: ArmSummary = field(default_factory=ArmSummary)
    best: ArmSummary | None = None
    improvement: float = _NAN

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> FinalSummary:
        values = _known(cls, d)
        values["baseline"] = ArmSummary.from_dict(d.get("baseline") or {})
        values["best"] = ArmSummary.from_dict(d["best"]) if d.get("best") else None
        return cls(**values)


@dataclass
class RungRecord:
    """One rung of a race: its budget, who entered, their scores and steps, who went on."""

    budget: int
    entered: list[str] = field(default_factory=list)
    scores: dict[str, float] = field(default_factory=dict)
    steps: dict[str, int] = field(default_factory=dict)
    continued: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RungRecord:
        return cls(**_known(cls, d))


@dataclass
class RaceRecord:
    """``iter_<i>/race.json``: an iteration's race (``--schedule halving``)."""

    schedule: str = "halving"
    eta: int = 2
    budgets: list[int] = field(default_factory=list)
    rungs: list[RungRecord] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RaceRecord:
        values = _known(cls, d)
        values["rungs"] = [RungRecord.from_dict(r) for r in d.get("rungs") or []]
        return cls(**values)


@dataclass
class TrainPlan:
    """The ``train.json`` of ``lesr train``, written before any training: what
    ``lesr train --resume DIR`` needs to continue the run (the task and its
    definition, the label of the pair, per seed its ``TrainConfig`` fields under
    ``"config"``, and the per-process settings; the paths are the directory's own)."""

    task: str
    task_def: dict[str, Any] = field(default_factory=dict)
    code: str | None = None
    jobs: list[dict[str, Any]] = field(default_factory=list)
    workers: int = 1
    heartbeat_s: float = 300.0
    memory_mb: float = 8192.0
    retries: int = 2

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TrainPlan:
        return cls(**_known(cls, d))


@dataclass
class TrainSummary:
    """The ``summary.json`` of ``lesr train``: one pair (or the baseline) over seeds."""

    task: str
    algo: str
    code: str | None = None
    seeds: list[int] = field(default_factory=list)
    scores: list[float] = field(default_factory=list)
    statuses: list[str] = field(default_factory=list)
    score_mean: float = _NAN
    score_std: float = _NAN
    metric: str = "return"

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TrainSummary:
        return cls(**_known(cls, d))

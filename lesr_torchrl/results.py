"""The result records: a training's :class:`CandidateResult` (a plain value that
crosses processes and lands in ``result.json``), the search's :class:`CandidateRecord`
of one candidate, and :func:`mean_std` over seeds. Light module (no torch).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

__all__ = ["CandidateRecord", "CandidateResult", "Status", "mean_std"]

Status = Literal["ok", "failed", "timeout", "diverged", "invalid"]


@dataclass
class CandidateResult:
    """One training run of one pair of functions (or of the baseline).

    ``score`` is the mean of the last evaluations (mean return for MuJoCo tasks,
    success rate for robotics tasks). ``lipschitz`` has one entry per dimension of
    the joint state ``s_c`` (source dims first), named by ``lipschitz_names``;
    ``lipschitz_source_dim`` tells where the extra dims start. ``segments`` are the
    ``[start, stop]`` env steps of each process that trained it: one for a training
    run in one go, one per rung for a raced candidate continued from its checkpoints.
    """

    task: str
    algo: str
    seed: int
    status: Status = "ok"
    score: float = float("nan")
    eval_curve: list[tuple[int, float]] = field(default_factory=list)
    lipschitz: list[float] = field(default_factory=list)
    lipschitz_names: list[str] = field(default_factory=list)
    lipschitz_source_dim: int = 0
    lipschitz_mode: str = "reward"
    spectral_norm: float = float("nan")
    episode_stats: dict[str, Any] = field(default_factory=dict)
    nonfinite_counts: dict[str, int] = field(default_factory=dict)
    steps: int = 0
    wall_time_s: float = 0.0
    error: str = ""
    diverged_step: int | None = None
    config: dict[str, Any] = field(default_factory=dict)
    segments: list[list[int]] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["eval_curve"] = [list(p) for p in self.eval_curve]
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> CandidateResult:
        d = dict(d)
        d["eval_curve"] = [(int(s), float(v)) for s, v in d.get("eval_curve", [])]
        known = {f for f in cls.__dataclass_fields__}
        return cls(**{k: v for k, v in d.items() if k in known})

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, allow_nan=True)

    @classmethod
    def from_json(cls, text: str) -> CandidateResult:
        return cls.from_dict(json.loads(text))


@dataclass
class CandidateRecord:
    """What the analysis prompt, the proposer and the selection read about one
    candidate of the search: its code and, once trained, its result.

    A slot that never yielded a valid pair has status ``"invalid"`` and its last
    rejection as ``error``. ``episode_stats`` and ``components`` (the EUREKA-style
    statistics of each reward component) are ``None`` for a candidate that never
    trained, and then absent from :meth:`to_dict`. ``steps`` is how far it trained
    of its ``budget`` (``n_small``): less when its schedule stopped it (a race), so its
    score and constants are partial, and ``stopped_by`` says who stopped it in the
    schedule's words (``""`` otherwise).

    Examples:
        >>> r = CandidateRecord(iteration=0, sample=1, source_dim=8, error="no code")
        >>> d = r.to_dict()
        >>> d["status"], "components" in d, CandidateRecord.from_dict(d) == r
        ('invalid', False, True)
    """

    iteration: int
    sample: int
    code: str = ""
    score: float = float("nan")
    status: str = "invalid"
    error: str = ""
    lipschitz: list[float] = field(default_factory=list)
    lipschitz_names: list[str] = field(default_factory=list)
    source_dim: int = 0
    n_features: int = 0
    spectral_norm: float = float("nan")
    episode_stats: dict[str, Any] | None = None
    components: dict[str, Any] | None = None
    steps: int = 0
    budget: int = 0
    stopped_by: str = ""

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        for key in ("episode_stats", "components"):
            if d[key] is None:
                del d[key]
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> CandidateRecord:
        known = set(cls.__dataclass_fields__)
        return cls(**{k: v for k, v in d.items() if k in known})


def mean_std(values: Iterable[float | None]) -> tuple[float, float]:
    """Mean and population std (ddof=0) over the finite values; NaN when none.

    Examples:
        >>> mean_std([1.0, 3.0, float("nan"), None])
        (2.0, 1.0)
        >>> mean_std([])
        (nan, nan)
    """
    vals = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    if not vals:
        return float("nan"), float("nan")
    mean = sum(vals) / len(vals)
    return mean, math.sqrt(sum((v - mean) ** 2 for v in vals) / len(vals))

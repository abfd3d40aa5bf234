"""The candidate result record: a plain value that crosses processes and lands in
``result.json``. Light module (no torch).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

__all__ = ["CandidateResult", "Status"]

Status = Literal["ok", "failed", "timeout", "diverged", "invalid"]


@dataclass
class CandidateResult:
    """One training run of one pair of functions (or of the baseline).

    ``score`` is the mean of the last evaluations (mean return for MuJoCo tasks,
    success rate for robotics tasks). ``lipschitz`` has one entry per dimension of
    the joint state ``s_c`` (source dims first), named by ``lipschitz_names``;
    ``lipschitz_source_dim`` tells where the extra dims start.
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

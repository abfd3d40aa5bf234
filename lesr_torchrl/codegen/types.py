"""Plain values produced by the code checker. Light module (numpy-free)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

from lesr_torchrl._inert import inert

__all__ = ["CheckedCode", "CodeRejected", "Verdict"]


@dataclass(frozen=True)
class CheckedCode:
    """A pair of functions that passed every check, as text plus what was measured.

    Args:
        code: the module source defining ``revise_state`` and ``intrinsic_reward``.
        task_id: the task it was validated on.
        source_dim: d, the source-state dimension.
        feature_dim: length of ``revise_state(s)`` (d + n_features).
        n_features: number of extra features ``F(s)[d:]``.
        batched: the pair gives identical results on a 2-D batch of states, so the
            transforms may call it once per batch.
        revise_state_us: median microseconds per ``revise_state`` call (one state).
        intrinsic_reward_us: median microseconds per ``intrinsic_reward`` call.
        warnings: odd results on edge states (zeros, large values); not rejections.
        max_call_s: the worst single call measured while checking, in seconds: the
            largest wall-clock time of one ``revise_state`` or one
            ``intrinsic_reward`` call (one state) over every validated state, real
            and edge states, first calls included. Every call was also under the
            checker's per-call limit (``MAX_CALL_US``, after re-timing slow calls),
            so a per-call watchdog in training can be a multiple of this value;
            ``0.0`` for records made before it was measured.
    """

    code: str
    task_id: str
    source_dim: int
    feature_dim: int
    n_features: int
    batched: bool
    revise_state_us: float = 0.0
    intrinsic_reward_us: float = 0.0
    warnings: tuple[str, ...] = ()
    max_call_s: float = 0.0

    def __post_init__(self) -> None:
        # Warnings quote what candidate code raised: inert text, one line each.
        object.__setattr__(self, "warnings", tuple(inert(w) for w in self.warnings))

    def to_dict(self) -> dict[str, Any]:
        """The fields as a dict (``check.json``'s ``checked``)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> CheckedCode:
        """The record back from :meth:`to_dict` or its JSON (lists become tuples).

        Examples:
            >>> c = CheckedCode("def f(): ...", "Swimmer-v5", 8, 9, 1, True, warnings=("w",))
            >>> import json
            >>> CheckedCode.from_dict(json.loads(json.dumps(c.to_dict()))) == c
            True
        """
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


@dataclass(frozen=True)
class Verdict:
    """The checker's answer for one LLM answer.

    ``reason`` is written for the LLM: it is fed back verbatim when the answer is
    rejected. ``stage`` says where it failed: ``"extract"``, ``"static"``,
    ``"load"``, ``"validate"``, ``"timeout"``, ``"memory"``, ``"crash"``, or ``"ok"``.
    ``reason`` and ``warnings`` are inert text (:func:`lesr_torchrl._inert.inert`):
    one line each, no control characters or escape sequences, every code point
    encodable, whatever the candidate's exceptions said.
    """

    accepted: bool
    stage: str
    reason: str = ""
    checked: CheckedCode | None = None
    answer: str = ""
    code: str = ""
    warnings: tuple[str, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        object.__setattr__(self, "stage", inert(self.stage, 40))
        object.__setattr__(self, "reason", inert(self.reason))
        object.__setattr__(self, "warnings", tuple(inert(w) for w in self.warnings))


class CodeRejected(Exception):
    """Generated code failed a check; ``reason`` is written for the LLM to read.

    Args:
        reason: what was wrong and what to do about it (names the line when known).
        stage: ``"extract"``, ``"static"``, ``"load"``, ``"validate"``, ``"timeout"``,
            ``"memory"`` or ``"crash"``.
        lineno: 1-based line in the extracted module, or ``None``.

    Examples:
        >>> err = CodeRejected("line 3: `import os` is not allowed", "static", 3)
        >>> err.stage, err.lineno
        ('static', 3)
    """

    def __init__(self, reason: str, stage: str = "static", lineno: int | None = None):
        reason = inert(reason)
        super().__init__(reason)
        self.reason = reason
        self.stage = stage
        self.lineno = lineno

    def __reduce__(self):  # picklable across processes despite the extra fields
        return (type(self), (self.reason, self.stage, self.lineno))

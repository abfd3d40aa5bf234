"""The ``--feedback`` modes: one object per mode deciding both what the LLM is shown of
a candidate's measurements and how (light: no torch).

A mode names the :class:`~lesr_torchrl.monitor.LipschitzMonitor` mode that measures
its figures (``monitor_mode``), the record fields it shows (``shows``, of
:data:`MEASURES`: the others are hidden from the proposer, the way the prompt hides
them), the analysis template it fills (``template``) and the lines it writes under each
candidate (:meth:`FeedbackMode.lines`). The paper's four (its LC / DR / SN / w/o LC
ablations) are registered here; :func:`register_feedback` adds one from outside the
package.

Examples:
    >>> get_feedback("spectral").monitor_mode, get_feedback("none").shows
    ('spectral', ())
    >>> c = {"score": 1.0, "lipschitz": [2.0], "spectral_norm": 3.0}
    >>> get_feedback("spectral").visible([c])
    [{'score': 1.0, 'lipschitz': None, 'spectral_norm': 3.0}]
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from lesr_torchrl.tasks.base import Task

__all__ = [
    "MEASURES",
    "FeedbackMode",
    "LipschitzFeedback",
    "NoFeedback",
    "SpectralFeedback",
    "feedback_names",
    "get_feedback",
    "register_feedback",
]

#: The measured fields of a candidate record a mode shows or hides.
MEASURES: tuple[str, ...] = ("lipschitz", "spectral_norm")

# The monitor modes a feedback mode may ask for (lesr_torchrl.choices.LIPSCHITZ_MODES,
# restated here to keep this module import-free; a test keeps them equal).
_MONITOR_MODES = ("reward", "return", "spectral")


@dataclass(frozen=True)
class FeedbackMode:
    """What one ``--feedback`` mode measures, shows and hides.

    Subclass it and override :meth:`lines` for another way of showing a candidate.

    Attributes:
        name: the ``--feedback`` value.
        monitor_mode: the LipschitzMonitor mode measuring the figures (``reward``,
            ``return`` or ``spectral``); the report reads it too, so a mode that shows
            nothing still has one.
        shows: the fields of :data:`MEASURES` the LLM sees; the others are hidden.
        template: the analysis template it fills (a file of ``prompts/templates/`` or
            of ``$LESR_PROMPT_DIR``), with ``{iteration_results}`` for the candidates.
        description: one line for ``--help`` and the report.
    """

    name: str
    monitor_mode: str
    shows: tuple[str, ...]
    template: str
    description: str = ""

    def visible(self, candidates: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
        """The candidate records with the fields this mode hides set to ``None``: what
        a proposer reading records (the offline one) is handed, as the prompt shows."""
        hidden = dict.fromkeys(m for m in MEASURES if m not in self.shows)
        return [{**c, **hidden} for c in candidates]

    def lines(self, task: Task, candidate: Any) -> list[str]:
        """The lines shown under one trained candidate, after its performance."""
        return []


@dataclass(frozen=True)
class LipschitzFeedback(FeedbackMode):
    """Each dim's Lipschitz constant against ``against``, source and extra dims apart."""

    against: str = "reward"

    def lines(self, task: Task, candidate: Any) -> list[str]:
        from lesr_torchrl.prompts.builders import lipschitz_block

        return lipschitz_block(task, candidate, self.against)


@dataclass(frozen=True)
class SpectralFeedback(FeedbackMode):
    """The critic's spectral-norm bound instead of per-dim constants."""

    def lines(self, task: Task, candidate: Any) -> list[str]:
        from lesr_torchrl.prompts.builders import candidate_value, format_value

        bound = candidate_value(candidate, "spectral_norm", None)
        return ["Spectral-norm bound of the critic (lower is smoother): " + format_value(bound)]


@dataclass(frozen=True)
class NoFeedback(FeedbackMode):
    """No measurement at all (the paper's "LESR w/o LC")."""


_MODES: dict[str, FeedbackMode] = {}


def register_feedback(mode: FeedbackMode, *, replace: bool = False) -> FeedbackMode:
    """Make ``mode`` a ``--feedback`` choice (``SearchConfig.feedback``, ``lesr run
    --feedback``, ``analysis_prompt(..., feedback=)``).

    Args:
        mode: the mode; its ``name`` is the choice.
        replace: allow replacing a registered mode of the same name.

    Raises:
        ValueError: a bad name, monitor mode or shown field, or the name is taken.

    Examples:
        >>> register_feedback(NoFeedback("none", "reward", (), "analysis_none.txt"))
        Traceback (most recent call last):
        ...
        ValueError: feedback mode 'none' is registered already (replace=True)
    """
    if not isinstance(mode, FeedbackMode):
        raise TypeError(f"register_feedback takes a FeedbackMode, got {type(mode).__name__}")
    if not mode.name or not mode.name.replace("_", "").replace("-", "").isalnum():
        raise ValueError(f"feedback mode name {mode.name!r}: use letters, digits, '_' or '-'")
    if mode.monitor_mode not in _MONITOR_MODES:
        raise ValueError(
            f"feedback mode {mode.name!r}: monitor_mode {mode.monitor_mode!r} is not one of "
            f"{', '.join(_MONITOR_MODES)}"
        )
    unknown = [m for m in mode.shows if m not in MEASURES]
    if unknown:
        raise ValueError(
            f"feedback mode {mode.name!r}: shows {unknown}, not among {', '.join(MEASURES)}"
        )
    if mode.name in _MODES and not replace:
        raise ValueError(f"feedback mode {mode.name!r} is registered already (replace=True)")
    _MODES[mode.name] = mode
    return mode


def get_feedback(name: str | FeedbackMode) -> FeedbackMode:
    """The registered mode ``name`` (a mode object is returned as it is).

    Raises:
        ValueError: no such mode, naming the registered ones.
    """
    if isinstance(name, FeedbackMode):
        return name
    try:
        return _MODES[name]
    except (KeyError, TypeError):
        raise ValueError(f"feedback={name!r} is not one of {', '.join(feedback_names())}") from None


def feedback_names() -> tuple[str, ...]:
    """The registered modes' names, the paper's four first."""
    return tuple(_MODES)


register_feedback(
    LipschitzFeedback(
        "lipschitz",
        "reward",
        ("lipschitz",),
        "analysis.txt",
        "per-dim Lipschitz constants with the reward (the paper's LC)",
    )
)
register_feedback(
    LipschitzFeedback(
        "return",
        "return",
        ("lipschitz",),
        "analysis_return.txt",
        "per-dim Lipschitz constants with the discounted return (DR)",
        against="discounted return",
    )
)
register_feedback(
    SpectralFeedback(
        "spectral",
        "spectral",
        ("spectral_norm",),
        "analysis_spectral.txt",
        "the critic's spectral-norm bound (SN)",
    )
)
register_feedback(NoFeedback("none", "reward", (), "analysis_none.txt", "scores only (w/o LC)"))

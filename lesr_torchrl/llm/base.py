"""The LLM protocol: messages in, text out, with usage. Light module."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

__all__ = [
    "LLM",
    "BudgetExceeded",
    "Completion",
    "LLMError",
    "PermanentLLMError",
    "Request",
    "RequestContext",
]

# The order of the meta dict's keys, as the search has always written them (the
# transcript keeps the meta, so the order is part of its bytes).
_META_KEYS = (
    "error",
    "task_id",
    "task",
    "iteration",
    "sample",
    "kind",
    "method",
    "feedback",
    "feedback_mode",
)


@dataclass(frozen=True)
class RequestContext:
    """What the search tells a backend about a request, beside its messages: typed,
    plain values only (a request crosses processes).

    Text-only backends ignore it; the offline proposers read it.

    Attributes:
        kind: ``"propose"`` (a new answer), ``"retry"`` (after a rejection) or
            ``"analysis"`` (the feedback analysis).
        iteration, sample: where in the search (from 0; the analysis' sample is -1).
        task_id: the task's registry id.
        task: the task's :meth:`~lesr_torchrl.tasks.Task.to_dict` (rebuilt with
            :meth:`~lesr_torchrl.tasks.Task.from_dict`): a task registered only in
            the driver's process.
        method: the search's method (``lesr``, ``eureka``).
        error: the rejection reason a retry answers.
        feedback: the last iteration's candidate records as the prompt shows them
            (:meth:`~lesr_torchrl.results.CandidateRecord.to_dict`, the fields the
            feedback mode hides set to ``None``).
        feedback_mode: the ``--feedback`` mode that chose what is shown.

    Examples:
        >>> ctx = RequestContext(kind="retry", task_id="Swimmer-v5", error="no code")
        >>> RequestContext.from_meta(ctx.to_meta()) == ctx
        True
    """

    kind: str = "propose"
    iteration: int = 0
    sample: int = 0
    task_id: str = ""
    task: dict[str, Any] | None = None
    method: str = ""
    error: str = ""
    feedback: tuple[dict[str, Any], ...] | None = None
    feedback_mode: str = ""

    def to_meta(self) -> dict[str, Any]:
        """The ``Request.meta`` dict of this context (what a backend written for the
        dict reads, and what the transcript keeps of it)."""
        values = {
            "error": self.error,
            "task_id": self.task_id,
            "task": self.task,
            "iteration": self.iteration,
            "sample": self.sample,
            "kind": self.kind,
            "method": self.method,
            "feedback": None if self.feedback is None else [dict(c) for c in self.feedback],
            "feedback_mode": self.feedback_mode,
        }
        return {k: values[k] for k in _META_KEYS}

    @classmethod
    def from_meta(cls, meta: dict[str, Any]) -> RequestContext:
        """The context of a meta dict (every key optional; ``reason`` is read as
        ``error``, a ``Task`` object as its ``to_dict()``)."""
        task = meta.get("task")
        if task is not None and not isinstance(task, dict):
            task = task.to_dict()  # a Task object
        feedback = meta.get("feedback")
        return cls(
            kind=str(meta.get("kind") or "propose"),
            iteration=int(meta.get("iteration") or 0),
            sample=int(meta.get("sample") or 0),
            task_id=str(meta.get("task_id") or ""),
            task=task,
            method=str(meta.get("method") or ""),
            error=str(meta.get("error") or meta.get("reason") or ""),
            feedback=None if feedback is None else tuple(dict(c) for c in feedback),
            feedback_mode=str(meta.get("feedback_mode") or ""),
        )


@dataclass(frozen=True)
class Request:
    """One request to an LLM.

    Args:
        messages: Anthropic-style turns ``[{"role": "user"|"assistant", "content": str}]``.
        system: optional system prompt.
        context: what the search knows about the request (:class:`RequestContext`),
            which text-only backends ignore and the offline proposers read.
        meta: the context as a dict (its :meth:`RequestContext.to_meta`), for a
            backend written against the dict; given alone, the context is read from
            it. Neither is part of the request hash; the transcript keeps the meta
            without ``task`` and ``feedback``.

    Examples:
        >>> r = Request(({"role": "user", "content": "x"},), meta={"task_id": "Hopper-v5"})
        >>> r.context.task_id, r.context.kind
        ('Hopper-v5', 'propose')
    """

    messages: tuple[dict[str, str], ...]
    system: str = ""
    meta: dict[str, Any] = field(default_factory=dict, compare=False, hash=False)
    context: RequestContext | None = field(default=None, compare=False, hash=False)

    def __post_init__(self) -> None:
        if self.context is None:
            object.__setattr__(self, "context", RequestContext.from_meta(self.meta or {}))
        elif not self.meta:
            object.__setattr__(self, "meta", self.context.to_meta())


@dataclass(frozen=True)
class Completion:
    """One answer. ``usage`` holds ``input_tokens`` and ``output_tokens``.

    ``stop_reason`` is the API's (``"end_turn"``, ``"max_tokens"``, ...; ``""`` when
    the backend has none); ``replayed`` is true when the answer came from a recorded
    transcript instead of a live call.
    """

    text: str
    model: str
    usage: dict[str, int] = field(default_factory=dict)
    latency_s: float = 0.0
    request_hash: str = ""
    backend: str = ""
    stop_reason: str = ""
    replayed: bool = False


class LLMError(RuntimeError):
    """An LLM request failed after its retries (transient causes exhausted)."""


class PermanentLLMError(LLMError):
    """A failure that retrying cannot fix (bad key, bad request, unknown model)."""


class BudgetExceeded(LLMError):
    """The next request would exceed ``--max-llm-tokens``."""


@runtime_checkable
class LLM(Protocol):
    """What the search loop talks to. ``complete_many`` runs requests concurrently
    (bounded) and returns answers in request order."""

    name: str

    def complete(self, request: Request) -> Completion: ...

    def complete_many(self, requests: list[Request]) -> list[Completion]: ...

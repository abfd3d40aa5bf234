"""The LLM protocol: messages in, text out, with usage. Light module."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

__all__ = ["LLM", "Completion", "Request", "LLMError", "PermanentLLMError", "BudgetExceeded"]


@dataclass(frozen=True)
class Request:
    """One request to an LLM.

    Args:
        messages: Anthropic-style turns ``[{"role": "user"|"assistant", "content": str}]``.
        system: optional system prompt.
        meta: structured context that text-only backends ignore and the offline
            proposer reads, plain values only: ``task`` (the task's
            :meth:`~lesr_torchrl.tasks.Task.to_dict`, which
            :meth:`~lesr_torchrl.tasks.Task.from_dict` rebuilds; a ``Task`` object is
            still accepted) or ``task_id`` (a registered task), ``iteration``,
            ``sample``, ``kind`` (``"propose"``, ``"analysis"``, ``"retry"``) and
            ``feedback`` (a list of per-candidate dicts with ``score``,
            ``lipschitz``, ``lipschitz_names``, ``source_dim``, ``code``,
            ``status``). Not part of the request hash; the transcript keeps it
            without ``task`` and ``feedback``.
    """

    messages: tuple[dict[str, str], ...]
    system: str = ""
    meta: dict[str, Any] = field(default_factory=dict, compare=False, hash=False)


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

"""LLM backends behind one small protocol: messages in, text out, with usage.

``make_llm(spec, transcript=..., **options)`` builds one:

- ``"anthropic"``: Claude through the official SDK (:class:`AnthropicLLM`);
- ``"offline"``: the deterministic proposer that needs no network and says so in
  every answer (:class:`OfflineProposer`);
- ``"replay:PATH"``: the answers of a recorded transcript (:class:`ReplayLLM`);
- ``"openai"``: an OpenAI-compatible server (vLLM, Ollama, llama.cpp) through the
  ``openai`` SDK, the ``openai`` extra (:class:`~lesr_torchrl.llm.openai_llm.OpenAILLM`).

Every backend appends each answered request to the transcript
(``llm_transcript.jsonl``); ``resume=True`` answers what the transcript already
holds from it and only sends the rest (:class:`ReplayThenLive`). Backends also
report ``usage_totals()`` and ``estimated_cost_usd()``.

Importing this package does not import the ``anthropic`` SDK.

Examples:
    >>> import tempfile, os
    >>> path = os.path.join(tempfile.mkdtemp(), "llm_transcript.jsonl")
    >>> llm = make_llm("offline", transcript=path, seed=1)
    >>> req = Request(messages=({"role": "user", "content": "..."},),
    ...               meta={"task_id": "Hopper-v5", "sample": 0})
    >>> answer = llm.complete(req).text
    >>> make_llm(f"replay:{path}").complete(req).text == answer
    True
"""

from __future__ import annotations

import inspect
import logging
import os
from typing import Any

from lesr_torchrl._lazy import lazy_getattr
from lesr_torchrl.llm.base import (
    LLM,
    BudgetExceeded,
    Completion,
    LLMError,
    PermanentLLMError,
    Request,
)

__all__ = [
    "LLM",
    "OFFLINE_MARKER",
    "AnthropicLLM",
    "BudgetExceeded",
    "Completion",
    "LLMError",
    "OfflineProposer",
    "PermanentLLMError",
    "ReplayLLM",
    "ReplayThenLive",
    "Request",
    "TranscriptMiss",
    "default_llm_spec",
    "feature_catalogue",
    "make_llm",
    "read_transcript",
]

# Loaded on first use, so that importing the package stays light (no SDK).
_LAZY = {
    "AnthropicLLM": "lesr_torchrl.llm.anthropic_llm",
    "OFFLINE_MARKER": "lesr_torchrl.llm.offline",
    "OfflineProposer": "lesr_torchrl.llm.offline",
    "feature_catalogue": "lesr_torchrl.llm.offline_features",
    "ReplayLLM": "lesr_torchrl.llm.replay",
    "ReplayThenLive": "lesr_torchrl.llm.replay",
    "TranscriptMiss": "lesr_torchrl.llm.replay",
    "read_transcript": "lesr_torchrl.llm.transcript",
}


__getattr__ = lazy_getattr(__name__, _LAZY, globals())


_log = logging.getLogger("lesr_torchrl.llm")

_SPECS = ("anthropic", "offline", "replay:PATH", "openai")


def default_llm_spec() -> str:
    """``"anthropic"`` when ``ANTHROPIC_API_KEY`` is set, else ``"offline"``.

    Examples:
        >>> default_llm_spec() in ("anthropic", "offline")
        True
    """
    return "anthropic" if os.environ.get("ANTHROPIC_API_KEY") else "offline"


def _backend_class(spec: str) -> type:
    if spec == "anthropic":
        from lesr_torchrl.llm.anthropic_llm import AnthropicLLM

        return AnthropicLLM
    if spec == "offline":
        from lesr_torchrl.llm.offline import OfflineProposer

        return OfflineProposer
    if spec == "openai":
        from lesr_torchrl.llm.openai_llm import OpenAILLM

        return OpenAILLM
    raise ValueError(f"unknown --llm {spec!r}: use one of {', '.join(_SPECS)}")


def _accepted(cls: type) -> set[str]:
    return {
        name
        for name, p in inspect.signature(cls.__init__).parameters.items()
        if p.kind == p.KEYWORD_ONLY
    }


# Every option some backend takes (tests check this against their signatures); kept
# as data so that validating options imports no SDK.
_OPTIONS = frozenset(
    {
        "api_key",
        "base_url",
        "connect_retry_s",
        "max_concurrency",
        "max_features",
        "max_llm_tokens",
        "max_retries",
        "max_retry_after_s",
        "max_tokens",
        "model",
        "resume",
        "retry_base_s",
        "retry_cap_s",
        "seed",
        "task",
        "temperature",
        "timeout",
        "tokens_used",
    }
)


def make_llm(spec: str, *, transcript: str | os.PathLike[str] | None = None, **options: Any):
    """Build the backend named by ``spec``.

    Args:
        spec: ``"anthropic"``, ``"offline"``, ``"replay:PATH"`` or ``"openai"``.
        transcript: the transcript to append every answered request to (the run's
            ``llm_transcript.jsonl``); ``None`` records nothing.
        **options: backend options; ``None`` values mean "the default". Options a
            backend does not take are ignored (callers pass one set for all), names
            that no backend takes are an error. Common ones:

            - ``model``: model id (default ``LESR_MODEL``, else
              :data:`~lesr_torchrl.llm.anthropic_llm.DEFAULT_MODEL`);
            - ``temperature``: ``None`` (the API default) for Anthropic, 1.0 for
              OpenAI-compatible servers;
            - ``max_tokens`` (4096), ``timeout`` (300 s), ``base_url``;
            - ``max_concurrency`` (6: the paper's K); ``max_retries`` (8),
              ``retry_base_s`` (1 s), ``retry_cap_s`` (60 s);
            - ``max_llm_tokens``: token budget, refused before sending;
            - ``seed``: the offline proposer's seed;
            - ``resume``: answer from ``transcript`` first where it holds the
              request, then live (:class:`~lesr_torchrl.llm.replay.ReplayThenLive`).

    Returns:
        an object following the :class:`LLM` protocol, with ``usage_totals()`` and
        ``estimated_cost_usd()``.

    Raises:
        ValueError: an unknown spec or option.
        PermanentLLMError: the backend cannot start (no API key, no SDK).
        FileNotFoundError: ``replay:PATH`` names no file.

    Examples:
        >>> make_llm("offline").name
        'offline'
    """
    options = {k: v for k, v in options.items() if v is not None}
    unknown = sorted(set(options) - _OPTIONS)
    if unknown:
        raise ValueError(f"unknown LLM option(s) {unknown}; known: {sorted(_OPTIONS)}")
    resume = bool(options.pop("resume", False))
    if spec.startswith("replay:"):
        from lesr_torchrl.llm.replay import ReplayLLM

        path = spec[len("replay:") :]
        if not path:
            raise ValueError("--llm replay:PATH needs the path of a llm_transcript.jsonl")
        return ReplayLLM(path, transcript=transcript)
    cls = _backend_class(spec)
    accepted = _accepted(cls)
    ignored = sorted(set(options) - accepted)
    if ignored:
        _log.debug("--llm %s ignores options %s", spec, ignored)
    llm = cls(transcript=transcript, **{k: v for k, v in options.items() if k in accepted})
    if resume and transcript is not None and os.path.exists(transcript):
        from lesr_torchrl.llm.replay import ReplayThenLive

        return ReplayThenLive(transcript, llm)
    return llm

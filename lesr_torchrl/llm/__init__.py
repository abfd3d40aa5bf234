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

import importlib
import inspect
import logging
import os
from collections.abc import Callable
from typing import Any

from lesr_torchrl._lazy import lazy_getattr
from lesr_torchrl.llm.base import (
    LLM,
    BudgetExceeded,
    Completion,
    LLMError,
    PermanentLLMError,
    Request,
    RequestContext,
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
    "RequestContext",
    "TranscriptMiss",
    "backend_names",
    "backend_options",
    "check_backend_options",
    "default_llm_spec",
    "feature_catalogue",
    "make_llm",
    "read_transcript",
    "register_backend",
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

# The backends by name: a factory ``factory(*, transcript=None, **options) -> LLM`` or,
# for the built-in ones, "module:attribute" (imported when used: no SDK at import).
_BACKENDS: dict[str, Any] = {
    "anthropic": "lesr_torchrl.llm.anthropic_llm:AnthropicLLM",
    "offline": "lesr_torchrl.llm.offline:OfflineProposer",
    "openai": "lesr_torchrl.llm.openai_llm:OpenAILLM",
}
_BUILTIN = frozenset(_BACKENDS)


def register_backend(name: str, factory: Callable[..., Any], *, overwrite: bool = False) -> None:
    """Make ``name`` an LLM backend: ``make_llm(name)``, ``--llm name``.

    Args:
        name: the spec that names it (a plain name; ``replay:`` is taken).
        factory: ``factory(*, transcript=None, **options)`` returning an object of the
            :class:`LLM` protocol (subclass :class:`~lesr_torchrl.llm._common.BaseLLM`
            and implement ``_complete`` to get the transcript, the budget, retries
            and resume). Its keyword-only parameters are the options it accepts
            (``--llm-option KEY=VALUE`` is checked against them and their types).
        overwrite: replace a backend of that name.

    Raises:
        ValueError: the name is taken (without ``overwrite``) or not a plain name.

    Examples:
        >>> from lesr_torchrl.llm.offline import OfflineProposer
        >>> register_backend("offline2", OfflineProposer)
        >>> make_llm("offline2", seed=3).name
        'offline'
        >>> _ = _BACKENDS.pop("offline2")
    """
    if not isinstance(name, str) or not name.isidentifier():
        raise ValueError(f"backend name {name!r}: use a plain name such as 'my_llm'")
    if name in _BACKENDS and not overwrite:
        raise ValueError(f"LLM backend {name!r} is registered already; pass overwrite=True")
    _BACKENDS[name] = factory


def backend_names() -> tuple[str, ...]:
    """The backend specs (plug-ins of ``$LESR_PLUGINS`` loaded first), ``replay:PATH``
    last."""
    from lesr_torchrl.algorithms.registry import load_plugins

    load_plugins()
    return (*sorted(_BACKENDS), "replay:PATH")


def _factory(spec: str) -> Any:
    if spec not in _BACKENDS:
        from lesr_torchrl.algorithms.registry import load_plugins

        load_plugins()
    factory = _BACKENDS.get(spec)
    if factory is None:
        raise ValueError(f"unknown --llm {spec!r}: use one of {', '.join(backend_names())}")
    if isinstance(factory, str):
        module, _, attr = factory.partition(":")
        factory = getattr(importlib.import_module(module), attr)
    return factory


def backend_options(spec: str) -> dict[str, Any]:
    """The options backend ``spec`` accepts: its factory's keyword-only parameters
    (``transcript`` aside), name -> type hint (``Any`` where it has none).

    Examples:
        >>> sorted(backend_options("offline"))[:3]
        ['max_concurrency', 'max_features', 'max_llm_tokens']
    """
    import typing

    if spec.startswith("replay:"):
        return {}
    factory = _factory(spec)
    target = factory.__init__ if isinstance(factory, type) else factory
    try:
        hints = typing.get_type_hints(target)
    except Exception:  # an annotation that does not resolve: no type check
        hints = {}
    return {
        name: hints.get(name, Any)
        for name, p in inspect.signature(target).parameters.items()
        if p.kind == p.KEYWORD_ONLY and name != "transcript"
    }


def check_backend_options(spec: str, options: dict[str, Any]) -> None:
    """Refuse, in one line, an option that backend ``spec`` does not take or a value of
    the wrong type (``--llm-option KEY=VALUE``), naming the accepted options.

    Raises:
        ValueError: the first such option.

    Examples:
        >>> try:
        ...     check_backend_options("offline", {"seed": "x"})
        ... except ValueError as err:
        ...     print(str(err)[:52])
        --llm-option seed='x': must be int; --llm offline ta
    """
    from lesr_torchrl._typecheck import fits, hint_name

    accepted = backend_options(spec)
    listed = ", ".join(f"{k} ({hint_name(v)})" for k, v in sorted(accepted.items())) or "none"
    for key, value in options.items():
        if key not in accepted:
            raise ValueError(
                f"--llm-option {key}: --llm {spec} takes no such option; it takes: {listed}"
            )
        if not fits(value, accepted[key]):
            raise ValueError(
                f"--llm-option {key}={value!r}: must be {hint_name(accepted[key])}; "
                f"--llm {spec} takes: {listed}"
            )


def default_llm_spec() -> str:
    """``"anthropic"`` when ``ANTHROPIC_API_KEY`` is set, else ``"offline"``.

    Examples:
        >>> default_llm_spec() in ("anthropic", "offline")
        True
    """
    return "anthropic" if os.environ.get("ANTHROPIC_API_KEY") else "offline"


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
    known = set(_OPTIONS)
    for name in list(_BACKENDS):
        if name not in _BUILTIN:  # a plug-in's options (the built-ins' are _OPTIONS)
            known |= set(backend_options(name))
    unknown = sorted(set(options) - known)
    if unknown:
        raise ValueError(f"unknown LLM option(s) {unknown}; known: {sorted(_OPTIONS)}")
    resume = bool(options.pop("resume", False))
    if spec.startswith("replay:"):
        from lesr_torchrl.llm.replay import ReplayLLM

        path = spec[len("replay:") :]
        if not path:
            raise ValueError("--llm replay:PATH needs the path of a llm_transcript.jsonl")
        return ReplayLLM(path, transcript=transcript)
    cls = _factory(spec)
    accepted = set(backend_options(spec))
    ignored = sorted(set(options) - accepted)
    if ignored:
        _log.debug("--llm %s ignores options %s", spec, ignored)
    llm = cls(transcript=transcript, **{k: v for k, v in options.items() if k in accepted})
    if resume and transcript is not None and os.path.exists(transcript):
        from lesr_torchrl.llm.replay import ReplayThenLive

        return ReplayThenLive(transcript, llm)
    return llm

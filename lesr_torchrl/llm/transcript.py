"""The LLM transcript: one JSON line per answered request, appended as it happens.

Each line of ``llm_transcript.jsonl`` is a JSON object with:

- ``event``: ``"completion"`` (an answer) or ``"error"`` (a request that failed for
  good; replay ignores these lines);
- ``timestamp`` (UTC, ISO 8601), ``backend``, ``model``, ``params`` (the sampling
  parameters that shape the answer, e.g. ``max_tokens``), ``system``, ``messages``;
- ``response`` (the answer text), ``usage``, ``latency_s``, ``stop_reason``;
- ``request_hash``: sha256 of the canonical JSON of ``model``, ``params``,
  ``system`` and ``messages`` (see :func:`request_hash`), the same whichever backend
  computes it; ``prompt_hash``: the same over ``system`` and ``messages`` only;
- ``occurrence``: 0 for the first time this exact request was sent in the run, 1 for
  the second, and so on (the K samples of an iteration are often identical
  requests); replay serves answers by ``(hash, occurrence)``, so record then replay
  is byte-identical even when answers were recorded out of order;
- ``meta``: the request's meta without the bulky ``feedback`` and ``task`` entries.

Lines are written under a lock, flushed and fsynced one by one, so a run killed
at any moment leaves a transcript whose every complete line is an answer already
paid for.

Examples:
    >>> from lesr_torchrl.llm.base import Request
    >>> req = Request(messages=({"role": "user", "content": "hi"},))
    >>> len(request_hash(req, model="m", params={"max_tokens": 8}))
    64
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import logging
import os
import threading
from pathlib import Path
from typing import Any

from lesr_torchrl.llm.base import Completion, Request

__all__ = [
    "TranscriptWriter",
    "canonical_json",
    "prompt_hash",
    "read_transcript",
    "request_hash",
]

# Meta entries that are large (the task's ``to_dict()``, the candidates' records) or,
# from older callers, not JSON values (a ``Task``); the prompt text already carries what
# the LLM read of them.
_META_DROPPED = ("feedback", "task")


def canonical_json(obj: Any) -> str:
    """Sorted keys, no whitespace, ASCII only: the same bytes on every platform."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=True)


def _messages(request: Request) -> list[dict[str, Any]]:
    return [dict(m) for m in request.messages]


def request_hash(request: Request, *, model: str, params: dict[str, Any]) -> str:
    """sha256 hex digest of the canonical JSON of model, params, system and messages.

    Args:
        request: the request; its ``meta`` is not hashed.
        model: the model id the backend sends.
        params: the sampling parameters the backend sends (``None`` values dropped).

    Examples:
        >>> from lesr_torchrl.llm.base import Request
        >>> a = Request(messages=({"role": "user", "content": "x"},), meta={"sample": 1})
        >>> b = Request(messages=({"role": "user", "content": "x"},), meta={"sample": 2})
        >>> request_hash(a, model="m", params={}) == request_hash(b, model="m", params={})
        True
    """
    payload = {
        "model": model,
        "params": {k: v for k, v in params.items() if v is not None},
        "system": request.system,
        "messages": _messages(request),
    }
    return hashlib.sha256(canonical_json(payload).encode()).hexdigest()


def prompt_hash(request: Request) -> str:
    """sha256 hex digest of the canonical JSON of system and messages only."""
    payload = {"system": request.system, "messages": _messages(request)}
    return hashlib.sha256(canonical_json(payload).encode()).hexdigest()


def _json_safe(value: Any) -> Any:
    """Meta values as JSON: numpy arrays and scalars become lists and numbers."""
    if isinstance(value, dict):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    if isinstance(value, str | int | float | bool) or value is None:
        return value
    if hasattr(value, "tolist"):
        return value.tolist()
    return repr(value)


class TranscriptWriter:
    """Thread-safe, crash-safe appender of transcript lines.

    Args:
        path: the ``.jsonl`` file; its folder is created; existing lines are kept.

    Examples:
        >>> import tempfile, os
        >>> w = TranscriptWriter(os.path.join(tempfile.mkdtemp(), "t.jsonl"))
        >>> w.path.name
        't.jsonl'
    """

    def __init__(self, path: str | os.PathLike[str]):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._lock = threading.Lock()
        # A run killed mid-write leaves a line without its newline: end it, so the
        # next record starts on a line of its own.
        if self.path.exists() and self.path.stat().st_size > 0:
            with open(self.path, "rb+") as f:
                f.seek(-1, os.SEEK_END)
                if f.read(1) != b"\n":
                    f.write(b"\n")

    def append(self, record: dict[str, Any]) -> None:
        """Append one record as a JSON line, flushed and fsynced before returning."""
        line = json.dumps(record, ensure_ascii=True, allow_nan=True) + "\n"
        with self._lock:
            with open(self.path, "a", encoding="utf-8") as f:
                f.write(line)
                f.flush()
                os.fsync(f.fileno())

    def record_completion(
        self,
        request: Request,
        completion: Completion,
        *,
        params: dict[str, Any],
        occurrence: int,
    ) -> None:
        """Append the line of one answered request."""
        self.append(
            {
                "event": "completion",
                "timestamp": _now(),
                "backend": completion.backend,
                "model": completion.model,
                "params": {k: v for k, v in params.items() if v is not None},
                "system": request.system,
                "messages": _messages(request),
                "response": completion.text,
                "usage": dict(completion.usage),
                "latency_s": completion.latency_s,
                "stop_reason": completion.stop_reason,
                "request_hash": completion.request_hash,
                "prompt_hash": prompt_hash(request),
                "occurrence": occurrence,
                "meta": _json_safe(
                    {k: v for k, v in request.meta.items() if k not in _META_DROPPED}
                ),
            }
        )

    def record_error(
        self,
        request: Request,
        error: BaseException,
        *,
        backend: str,
        model: str,
        params: dict[str, Any],
        rhash: str,
        occurrence: int,
    ) -> None:
        """Append the line of a request that failed for good (kept for the record)."""
        self.append(
            {
                "event": "error",
                "timestamp": _now(),
                "backend": backend,
                "model": model,
                "params": {k: v for k, v in params.items() if v is not None},
                "system": request.system,
                "messages": _messages(request),
                "error": f"{type(error).__name__}: {error}",
                "request_hash": rhash,
                "prompt_hash": prompt_hash(request),
                "occurrence": occurrence,
                "meta": _json_safe(
                    {k: v for k, v in request.meta.items() if k not in _META_DROPPED}
                ),
            }
        )


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="milliseconds")


def read_transcript(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """The completion records of a transcript, in file order.

    Error lines are skipped, and so is a torn line (a run killed mid-write), with
    a warning in the log.

    Args:
        path: the ``.jsonl`` file.

    Raises:
        FileNotFoundError: there is no such file.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(
            f"no transcript at {path}: pass the llm_transcript.jsonl of a finished or "
            "interrupted run"
        )
    lines = path.read_text(encoding="utf-8").splitlines()
    records: list[dict[str, Any]] = []
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            logging.getLogger(__name__).warning(
                "%s: ignoring torn line %d (the run was interrupted while writing it)",
                path,
                i + 1,
            )
            continue
        if rec.get("event", "completion") == "completion":
            rec["_line"] = i + 1
            records.append(rec)
    return records

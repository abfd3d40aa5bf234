"""Answers from a recorded transcript: replay, and replay-then-live for resume.

:class:`ReplayLLM` (``--llm replay:PATH``) serves the answers of a transcript. A
request matches a record when its system prompt and messages are identical (the
record's model and parameters are not compared, since a replay has no model of its
own; pass ``model=`` to insist on one). Several answers to one identical request
are served in the order they were first asked (their ``occurrence``). A request the
transcript does not hold raises :class:`TranscriptMiss`, naming the first
difference against the closest recorded request.

:class:`ReplayThenLive` is the resume mechanism: it answers from the transcript
while it can, matching model and parameters too, and sends only new requests to
the live backend, which appends them to the same transcript. An interrupted run
therefore never pays for an answer twice.

Examples:
    >>> import tempfile, os
    >>> from lesr_torchrl.llm.offline import OfflineProposer
    >>> path = os.path.join(tempfile.mkdtemp(), "llm_transcript.jsonl")
    >>> req = Request(messages=({"role": "user", "content": "hello"},),
    ...               meta={"task_id": "Hopper-v5"})
    >>> first = OfflineProposer(transcript=path).complete(req).text
    >>> ReplayLLM(path).complete(req).text == first
    True
"""

from __future__ import annotations

import os
import threading
from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

from lesr_torchrl.llm._common import BaseLLM
from lesr_torchrl.llm.base import BudgetExceeded, Completion, PermanentLLMError, Request
from lesr_torchrl.llm.transcript import prompt_hash, read_transcript

__all__ = ["ReplayLLM", "ReplayThenLive", "TranscriptMiss", "first_difference"]

_SNIPPET = 40


class TranscriptMiss(PermanentLLMError):
    """The transcript holds no (more) answers for a request."""


def _snip(text: str, at: int) -> str:
    start = max(0, at - 10)
    piece = text[start : start + _SNIPPET]
    return ("..." if start else "") + piece + ("..." if start + _SNIPPET < len(text) else "")


def _first_text_difference(recorded: str, requested: str) -> int | None:
    if recorded == requested:
        return None
    n = min(len(recorded), len(requested))
    for i in range(n):
        if recorded[i] != requested[i]:
            return i
    return n


def first_difference(record: dict[str, Any], request: Request) -> tuple[int, str]:
    """Where ``request`` first departs from a transcript ``record``.

    Returns ``(score, text)``: ``score`` grows with the length of the matching
    prefix (for picking the closest record) and ``text`` says what differs, e.g.
    ``"message 1 (user) differs at char 523: recorded '...' vs requested '...'"``.

    Examples:
        >>> rec = {"system": "", "messages": [{"role": "user", "content": "abcd"}]}
        >>> first_difference(rec, Request(messages=({"role": "user", "content": "abXd"},)))[1]
        "message 0 (user) differs at char 2: recorded 'abcd' vs requested 'abXd'"
    """
    score = 0
    rec_system = record.get("system", "")
    at = _first_text_difference(rec_system, request.system)
    if at is not None:
        return at, (
            f"the system prompt differs at char {at}: recorded {_snip(rec_system, at)!r} vs "
            f"requested {_snip(request.system, at)!r}"
        )
    score += len(rec_system) + 1
    rec_msgs = record.get("messages", [])
    for i, (rm, qm) in enumerate(zip(rec_msgs, request.messages, strict=False)):
        if rm.get("role") != qm.get("role"):
            return score, (
                f"message {i} has role {qm.get('role')!r} but the recorded one has "
                f"{rm.get('role')!r}"
            )
        rc, qc = str(rm.get("content", "")), str(qm.get("content", ""))
        at = _first_text_difference(rc, qc)
        if at is not None:
            return score + at, (
                f"message {i} ({qm.get('role')}) differs at char {at}: recorded "
                f"{_snip(rc, at)!r} vs requested {_snip(qc, at)!r}"
            )
        score += len(rc) + 1
    if len(rec_msgs) != len(request.messages):
        return score, (
            f"the request has {len(request.messages)} messages but the recorded one has "
            f"{len(rec_msgs)}"
        )
    return score, "the request is identical"


class _Index:
    """Records grouped by key, each group in occurrence order."""

    def __init__(self, records: list[dict[str, Any]], key_of: Any):
        self.records = records
        groups: dict[str, list[dict[str, Any]]] = defaultdict(list)
        for rec in records:
            groups[key_of(rec)].append(rec)
        for group in groups.values():
            # Occurrence order, file order for ties (transcripts without the field).
            group.sort(key=lambda r: int(r.get("occurrence", 0)))
        self.groups = dict(groups)

    def get(self, key: str, occurrence: int) -> dict[str, Any] | None:
        group = self.groups.get(key, [])
        return group[occurrence] if occurrence < len(group) else None

    def count(self, key: str) -> int:
        return len(self.groups.get(key, []))


def _record_prompt_hash(rec: dict[str, Any]) -> str:
    # Recomputed from the recorded text rather than read, so a transcript edited by
    # hand (or written by an older version) still matches on what it says.
    return prompt_hash(
        Request(messages=tuple(rec.get("messages", ())), system=rec.get("system", ""))
    )


def _completion_from(rec: dict[str, Any], backend: str) -> Completion:
    return Completion(
        text=rec["response"],
        model=rec.get("model", ""),
        usage={k: int(v) for k, v in rec.get("usage", {}).items()},
        latency_s=float(rec.get("latency_s", 0.0)),
        request_hash=rec.get("request_hash", ""),
        backend=backend,
        stop_reason=rec.get("stop_reason", ""),
        replayed=True,
    )


def _miss_message(
    source: Path, records: list[dict[str, Any]], request: Request, served: int, held: int
) -> str:
    if held:
        return (
            f"{source} holds {held} answer(s) to this request and all were served "
            f"already (this is request number {served + 1} of it): the run asked for more "
            "samples than the recorded one; replay it with the same settings, or resume "
            "with a live backend to answer the rest"
        )
    if not records:
        return f"{source} holds no answers: record a run first (any --llm writes one)"
    scored = [(first_difference(rec, request), rec) for rec in records]
    (_, why), closest = max(scored, key=lambda t: t[0][0])
    return (
        f"{source} holds no answer for this request; against the closest recorded "
        f"request (line {closest.get('_line', '?')}): {why}. The prompts changed since "
        "the recording (task, templates or feedback differ): replay with the same "
        "inputs, or resume with a live backend"
    )


class ReplayLLM(BaseLLM):
    """Serves answers from a recorded transcript (``--llm replay:PATH``).

    Args:
        source: the recorded ``llm_transcript.jsonl``.
        model: only replay records of this model (default: any).
        transcript: a transcript of this run to append the served answers to (skipped
            when it is ``source`` itself, which holds them already).

    Raises:
        FileNotFoundError: ``source`` does not exist.
    """

    name = "replay"

    def __init__(
        self,
        source: str | os.PathLike[str],
        *,
        model: str | None = None,
        transcript: str | os.PathLike[str] | None = None,
    ):
        self.source = Path(source)
        records = read_transcript(self.source)
        if model is not None:
            records = [r for r in records if r.get("model") == model]
        same_file = transcript is not None and Path(transcript).resolve() == (self.source.resolve())
        super().__init__(
            model=model or "replay",
            params={},
            transcript=None if same_file else transcript,
            max_concurrency=1,  # answers are local: no point in threads
        )
        self._records = records
        self._index = _Index(records, _record_prompt_hash)

    def request_hash(self, request: Request) -> str:
        # Replay matches on the prompt only (see the module docstring).
        return prompt_hash(request)

    def complete_many(self, requests: list[Request]) -> list[Completion]:
        """Answer each request from the transcript, in request order.

        Raises:
            TranscriptMiss: a request the transcript does not hold (nothing of the
                batch is served then).
        """
        out = []
        with self._lock:
            seen = Counter(self._occurrences)
            picks = []
            for req in requests:
                key = self.request_hash(req)
                rec = self._index.get(key, seen[key])
                if rec is None:
                    raise TranscriptMiss(
                        _miss_message(
                            self.source, self._records, req, seen[key], self._index.count(key)
                        )
                    )
                picks.append((req, rec, seen[key]))
                seen[key] += 1
            self._occurrences = seen
            self._usage["requests"] += len(picks)
            self._usage["replayed_requests"] += len(picks)
        for req, rec, occ in picks:
            completion = _completion_from(rec, self.name)
            if self._writer is not None:
                self._writer.record_completion(
                    req, completion, params=rec.get("params", {}), occurrence=occ
                )
            out.append(completion)
        return out


class ReplayThenLive:
    """Answers from a transcript while it can, then from a live backend (resume).

    A request is answered from the transcript when a record has the same
    ``request_hash`` (model, parameters, system, messages, as the live backend would
    send it) and the same occurrence; otherwise the live backend answers it and
    appends it to its transcript (normally the same file).

    Args:
        transcript_path: the run's ``llm_transcript.jsonl`` (may not exist yet).
        live: the live backend (made with ``transcript=transcript_path``).
        prompt_only: match on the system prompt and messages alone, as
            :class:`ReplayLLM` does: for a resume on another backend than the one
            that answered (``lesr run --resume DIR --llm SPEC``), whose model and
            parameters differ from the recorded ones.

    Examples:
        >>> import tempfile, os
        >>> from lesr_torchrl.llm.offline import OfflineProposer
        >>> path = os.path.join(tempfile.mkdtemp(), "llm_transcript.jsonl")
        >>> req = Request(messages=({"role": "user", "content": "hello"},),
        ...               meta={"task_id": "Hopper-v5"})
        >>> first = OfflineProposer(transcript=path).complete(req)
        >>> resumed = ReplayThenLive(path, OfflineProposer(transcript=path))
        >>> resumed.complete(req).replayed, resumed.usage_totals()["replayed_requests"]
        (True, 1)
    """

    def __init__(
        self, transcript_path: str | os.PathLike[str], live: BaseLLM, *, prompt_only: bool = False
    ):
        self.transcript_path = Path(transcript_path)
        self.live = live
        self.name = f"{live.name}+resume"
        self.prompt_only = prompt_only
        self._live_occurrences: Counter[str] = Counter()
        records = read_transcript(self.transcript_path) if self.transcript_path.exists() else []
        if prompt_only:
            self._index = _Index(records, _record_prompt_hash)
        else:
            self._index = _Index(records, lambda r: r.get("request_hash", ""))
        self._occurrences: Counter[str] = Counter()
        self._lock = threading.Lock()
        self._replayed = 0
        # Tokens the recorded answers cost: the live backend's budget covers the run.
        self.recorded_tokens = sum(
            int(r.get("usage", {}).get("input_tokens", 0))
            + int(r.get("usage", {}).get("output_tokens", 0))
            for r in records
        )
        live.count_tokens_used(self.recorded_tokens)

    def complete(self, request: Request) -> Completion:
        """Answer one request (see :meth:`complete_many`)."""
        return self.complete_many([request])[0]

    def complete_many(self, requests: list[Request]) -> list[Completion]:
        """Recorded answers where the transcript has them, live ones for the rest.

        The live ones are sent together (concurrently, within the live backend's
        bounds and budget); answers come back in request order.
        """
        results: list[Completion | None] = [None] * len(requests)
        live_jobs = []
        with self._lock:
            for i, req in enumerate(requests):
                key = self.live.request_hash(req)
                match = prompt_hash(req) if self.prompt_only else key
                occ = self._occurrences[match]
                self._occurrences[match] += 1
                rec = self._index.get(match, occ)
                if rec is not None:
                    results[i] = _completion_from(rec, self.live.name)
                    self._replayed += 1
                elif self.prompt_only:
                    # The live backend's own occurrence of its request, for its records.
                    live_jobs.append((i, req, key, self._live_occurrences[key]))
                    self._live_occurrences[key] += 1
                else:
                    live_jobs.append((i, req, key, occ))
        if live_jobs:
            try:
                answers = self.live.complete_as([(req, key, occ) for _, req, key, occ in live_jobs])
            except BudgetExceeded:
                self._forget(live_jobs)
                raise
            for (i, _, _, _), ans in zip(live_jobs, answers, strict=True):
                results[i] = ans
        return [r for r in results if r is not None]

    def _forget(self, jobs: list[tuple[int, Request, str, int]]) -> None:
        # A refused batch was not asked: its occurrences are free again.
        with self._lock:
            for _, req, key, _ in jobs:
                if self.prompt_only:
                    self._occurrences[prompt_hash(req)] -= 1
                    self._live_occurrences[key] -= 1
                else:
                    self._occurrences[key] -= 1

    def usage_totals(self) -> dict[str, int]:
        """The live backend's totals plus the requests served from the transcript."""
        out = self.live.usage_totals()
        with self._lock:
            out["requests"] += self._replayed
            out["replayed_requests"] += self._replayed
        return out

    def estimated_cost_usd(self) -> float | None:
        """Estimated cost of the live answers of this session (replays are free)."""
        return self.live.estimated_cost_usd()

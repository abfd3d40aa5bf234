"""What every backend shares: transcript recording, usage and budget accounting,
bounded concurrency and the occurrence count of identical requests; for the backends
behind a network API, their options and the retry loop.

A backend subclasses :class:`BaseLLM` (a network one :class:`RemoteLLM`) and
implements ``_complete(request)``, which returns a :class:`Completion` with ``text``,
``usage`` and ``stop_reason`` (the rest is filled in here).
"""

from __future__ import annotations

import email.utils
import logging
import math
import os
import random
import threading
import time
from collections import Counter
from collections.abc import Callable
from concurrent.futures import FIRST_EXCEPTION, ThreadPoolExecutor, wait
from dataclasses import replace
from typing import Any

from lesr_torchrl.llm.base import (
    BudgetExceeded,
    Completion,
    LLMError,
    PermanentLLMError,
    Request,
)
from lesr_torchrl.llm.transcript import TranscriptWriter, request_hash

__all__ = [
    "CONNECT_RETRY_S",
    "DEFAULT_MAX_CONCURRENCY",
    "DEFAULT_MAX_RETRIES",
    "DEFAULT_MAX_RETRY_AFTER_S",
    "DEFAULT_MAX_TOKENS",
    "DEFAULT_RETRY_BASE_S",
    "DEFAULT_RETRY_CAP_S",
    "DEFAULT_TIMEOUT_S",
    "BaseLLM",
    "ConnectionRetries",
    "RemoteLLM",
    "env_default",
    "estimate_prompt_tokens",
    "retry_after_s",
]

_log = logging.getLogger("lesr_torchrl.llm")

# Claude's tokenizer gives about 3.5-4 characters per token on English prose and
# fewer on code and numbers; 3 characters per token over-estimates, which is the
# safe side for a budget check.
_CHARS_PER_TOKEN = 3.0
_TOKENS_PER_MESSAGE = 8  # role markers and separators


def estimate_prompt_tokens(request: Request) -> int:
    """A deliberately high estimate of a request's input tokens (3 characters each).

    Examples:
        >>> from lesr_torchrl.llm.base import Request
        >>> estimate_prompt_tokens(Request(messages=({"role": "user", "content": "x" * 300},)))
        116
    """
    chars = len(request.system) + sum(len(str(m.get("content", ""))) for m in request.messages)
    return int(math.ceil(chars / _CHARS_PER_TOKEN)) + _TOKENS_PER_MESSAGE * (
        len(request.messages) + 1
    )


# The defaults of the network backends' options (``make_llm`` documents them).
DEFAULT_MAX_TOKENS = 4096  # a prose analysis plus two functions fits comfortably
DEFAULT_TIMEOUT_S = 300.0
DEFAULT_MAX_RETRIES = 8
DEFAULT_RETRY_BASE_S = 1.0
DEFAULT_RETRY_CAP_S = 60.0
DEFAULT_MAX_RETRY_AFTER_S = 600.0
DEFAULT_MAX_CONCURRENCY = 6  # the paper's K samples of an iteration at once


def env_default(value: Any, variable: str, default: Any = None) -> Any:
    """``value``, else the environment's ``variable``, else ``default`` (empty counts as unset).

    Examples:
        >>> env_default("m", "LESR_NO_SUCH_VARIABLE", "d"), env_default(None, "LESR_NO_SUCH_VARIABLE", "d")
        ('m', 'd')
    """
    return value or os.environ.get(variable) or default


# Seconds a request keeps retrying connection failures (DNS, refused, reset) before it
# gives up: long enough for a brief network blip, short enough that a machine with no
# network hears so within half a minute instead of after the whole backoff schedule.
CONNECT_RETRY_S = 30.0


class ConnectionRetries:
    """The time budget of one request's connection-failure retries.

    Args:
        budget_s: total seconds from the first connection failure within which
            retries are made.

    Examples:
        >>> clock = ConnectionRetries(30.0)
        >>> clock.allows(5.0, now=100.0), clock.allows(20.0, now=110.0)
        (True, True)
        >>> clock.allows(5.0, now=127.0)
        False
    """

    def __init__(self, budget_s: float = CONNECT_RETRY_S):
        self.budget_s = float(budget_s)
        self.first: float | None = None

    def allows(self, wait_s: float, *, now: float | None = None) -> bool:
        """Whether a retry after ``wait_s`` more seconds still ends within the budget."""
        now = time.monotonic() if now is None else now
        if self.first is None:
            self.first = now
        return now + wait_s - self.first <= self.budget_s


def retry_after_s(headers: Any) -> float | None:
    """Seconds the server asked us to wait (``retry-after-ms``, ``retry-after`` as
    seconds or as an HTTP date), or ``None``."""
    if headers is None:
        return None
    ms = headers.get("retry-after-ms")
    if ms is not None:
        try:
            return max(0.0, float(ms) / 1000.0)
        except ValueError:
            pass
    value = headers.get("retry-after")
    if value is None:
        return None
    try:
        return max(0.0, float(value))
    except ValueError:
        pass
    parsed = email.utils.parsedate_tz(value)
    if parsed is None:
        return None
    return max(0.0, email.utils.mktime_tz(parsed) - time.time())


class BaseLLM:
    """Shared machinery of the backends (see the module docstring).

    Args:
        model: the model id (part of the request hash).
        params: the sampling parameters the backend sends (part of the request hash).
        transcript: path of the ``.jsonl`` transcript to append to, or ``None``.
        max_concurrency: at most this many requests of one ``complete_many`` call are
            in flight at once.
        max_llm_tokens: budget of input + output tokens for this backend's lifetime;
            ``None`` for no budget. A request is refused with
            :class:`BudgetExceeded` *before* it is sent when the tokens already used,
            plus those reserved by requests in flight, plus its own estimate
            (:func:`estimate_prompt_tokens` + ``max_tokens``) exceed the budget.
        tokens_used: tokens already spent (a resumed run passes what its transcript
            holds, so the budget covers the whole run).
    """

    name = "base"

    def __init__(
        self,
        *,
        model: str,
        params: dict[str, Any],
        transcript: str | os.PathLike[str] | None = None,
        max_concurrency: int = 1,
        max_llm_tokens: int | None = None,
        tokens_used: int = 0,
    ):
        if max_concurrency < 1:
            raise ValueError(f"max_concurrency must be >= 1, got {max_concurrency}")
        if max_llm_tokens is not None and max_llm_tokens <= 0:
            raise ValueError(f"max_llm_tokens must be positive or None, got {max_llm_tokens}")
        self.model = model
        self.params = {k: v for k, v in params.items() if v is not None}
        self.max_concurrency = int(max_concurrency)
        self.max_llm_tokens = max_llm_tokens
        self.transcript_path = None if transcript is None else os.fspath(transcript)
        self._writer = None if transcript is None else TranscriptWriter(transcript)
        self._lock = threading.Lock()
        self._occurrences: Counter[str] = Counter()
        self._reserved = 0
        self._usage = {
            "requests": 0,
            "input_tokens": 0,
            "output_tokens": 0,
            "replayed_requests": 0,
        }
        self._tokens_before = int(tokens_used)

    # -- the protocol ----------------------------------------------------------
    def complete(self, request: Request) -> Completion:
        """Answer one request (see :meth:`complete_many`)."""
        return self.complete_many([request])[0]

    def complete_many(self, requests: list[Request]) -> list[Completion]:
        """Answer requests concurrently (at most ``max_concurrency`` at once).

        Answers come back in request order. Every answer is in the transcript as
        soon as it arrives, so when one request fails the others that succeeded
        are kept (a resumed run replays them). The first failure, in request order,
        is raised after the requests in flight have finished; requests not yet
        started are cancelled after a permanent failure.

        Raises:
            BudgetExceeded: the batch would exceed ``max_llm_tokens``; nothing sent.
            PermanentLLMError: a failure that retrying cannot fix.
            LLMError: transient failures outlasted the retries.
        """
        requests = list(requests)
        if not requests:
            return []
        estimates = [self._estimate_tokens(r) for r in requests]
        with self._lock:
            self._check_budget(sum(estimates), len(requests))
            self._reserved += sum(estimates)
            jobs = []
            for req in requests:
                h = self.request_hash(req)
                jobs.append((req, h, self._occurrences[h]))
                self._occurrences[h] += 1
        return self._run_jobs(
            [(req, h, occ, est) for (req, h, occ), est in zip(jobs, estimates, strict=True)]
        )

    def complete_as(self, jobs: list[tuple[Request, str, int]]) -> list[Completion]:
        """Answer live requests whose transcript hash and occurrence the caller chose
        (a replay that answers the rest of a batch itself: :class:`ReplayThenLive`).

        Args:
            jobs: ``(request, request_hash, occurrence)`` each; later requests of this
                backend with that hash count on from ``occurrence + 1``.

        Raises:
            BudgetExceeded: the jobs would exceed ``max_llm_tokens``; nothing sent
                and no occurrence taken.
        """
        if not jobs:
            return []
        estimates = [self._estimate_tokens(req) for req, _, _ in jobs]
        with self._lock:
            self._check_budget(sum(estimates), len(jobs))
            self._reserved += sum(estimates)
            for _, key, occ in jobs:
                self._occurrences[key] = max(self._occurrences[key], occ + 1)
        return self._run_jobs(
            [(req, key, occ, est) for (req, key, occ), est in zip(jobs, estimates, strict=True)]
        )

    def count_tokens_used(self, tokens: int) -> None:
        """Count ``tokens`` spent elsewhere (a resumed run's recorded answers) against
        this backend's ``max_llm_tokens`` budget."""
        with self._lock:
            self._tokens_before += int(tokens)

    # -- accounting ------------------------------------------------------------
    def request_hash(self, request: Request) -> str:
        """The transcript hash of ``request`` as this backend would send it."""
        return request_hash(request, model=self.model, params=self.params)

    def usage_totals(self) -> dict[str, int]:
        """Requests answered and tokens used so far by this backend.

        ``requests`` counts answers (live or replayed), ``replayed_requests`` those
        served from a transcript (they cost nothing now), and ``input_tokens`` /
        ``output_tokens`` the tokens of live answers.
        """
        with self._lock:
            out = dict(self._usage)
        out["total_tokens"] = out["input_tokens"] + out["output_tokens"]
        return out

    def estimated_cost_usd(self) -> float | None:
        """Estimated cost of the live answers so far; ``None`` when the model's price
        is not known (see the backend's price table). An estimate, not a bill."""
        prices = self._prices()
        if prices is None:
            return None
        usage = self.usage_totals()
        return (usage["input_tokens"] * prices[0] + usage["output_tokens"] * prices[1]) / 1e6

    # -- for subclasses --------------------------------------------------------
    def _complete(self, request: Request) -> Completion:
        raise NotImplementedError

    def _estimate_tokens(self, request: Request) -> int:
        return estimate_prompt_tokens(request) + int(self.params.get("max_tokens", 0))

    def _prices(self) -> tuple[float, float] | None:
        return None

    # -- internals -------------------------------------------------------------
    def _check_budget(self, estimate: int, n: int) -> None:
        if self.max_llm_tokens is None or estimate == 0:
            return
        used = self._tokens_before + self._usage["input_tokens"] + self._usage["output_tokens"]
        left = self.max_llm_tokens - used - self._reserved
        if estimate > left:
            raise BudgetExceeded(
                f"the next {n} LLM request(s) may need up to {estimate} tokens (prompt "
                f"estimate + max_tokens) but only {max(left, 0)} of the "
                f"--max-llm-tokens budget of {self.max_llm_tokens} remain ({used} used, "
                f"{self._reserved} reserved by requests in flight). Nothing was sent; "
                "everything done so far is saved: resume the run with a larger "
                "--max-llm-tokens."
            )

    def _run_jobs(self, jobs: list[tuple[Request, str, int, int]]) -> list[Completion]:
        if len(jobs) == 1 or self.max_concurrency == 1:
            out = []
            for i, job in enumerate(jobs):
                try:
                    out.append(self._complete_recorded(*job))
                except BaseException:
                    self._release([j[3] for j in jobs[i + 1 :]])
                    raise
            return out
        workers = min(self.max_concurrency, len(jobs))
        with ThreadPoolExecutor(max_workers=workers, thread_name_prefix=f"llm-{self.name}") as ex:
            futures = [ex.submit(self._complete_recorded, *job) for job in jobs]
            done, pending = wait(futures, return_when=FIRST_EXCEPTION)
            first_error = next(
                (f.exception() for f in futures if f in done and f.exception() is not None), None
            )
            if isinstance(first_error, PermanentLLMError | BudgetExceeded):
                # Don't pay for requests that have not started: the run stops anyway.
                for f, job in zip(futures, jobs, strict=True):
                    if f.cancel():
                        self._release([job[3]])
            wait(futures)
        for f in futures:
            if not f.cancelled() and f.exception() is not None:
                raise f.exception()  # type: ignore[misc]
        return [f.result() for f in futures]

    def _release(self, estimates: list[int]) -> None:
        with self._lock:
            self._reserved -= sum(estimates)

    def _complete_recorded(
        self, request: Request, rhash: str, occurrence: int, estimate: int
    ) -> Completion:
        """One live request: call the backend, account, append to the transcript."""
        t0 = time.monotonic()
        try:
            completion = self._complete(request)
        except LLMError as err:
            self._release([estimate])
            if self._writer is not None:
                self._writer.record_error(
                    request,
                    err,
                    backend=self.name,
                    model=self.model,
                    params=self.params,
                    rhash=rhash,
                    occurrence=occurrence,
                )
            raise
        except BaseException:
            self._release([estimate])
            raise
        completion = replace(
            completion,
            model=self.model,
            latency_s=round(time.monotonic() - t0, 6),
            request_hash=rhash,
            backend=self.name,
        )
        usage = {
            "input_tokens": int(completion.usage.get("input_tokens", 0)),
            "output_tokens": int(completion.usage.get("output_tokens", 0)),
        }
        with self._lock:
            self._reserved -= estimate
            self._usage["requests"] += 1
            self._usage["input_tokens"] += usage["input_tokens"]
            self._usage["output_tokens"] += usage["output_tokens"]
        if self._writer is not None:
            self._writer.record_completion(
                request, completion, params=self.params, occurrence=occurrence
            )
        _log.debug(
            "%s answered in %.2fs (%d in, %d out tokens)",
            self.name,
            completion.latency_s,
            usage["input_tokens"],
            usage["output_tokens"],
        )
        return completion


class RemoteLLM(BaseLLM):
    """A backend behind a network API: the options every such backend takes, and the
    retry loop (the SDK's own retries are off, so every attempt, wait and failure is
    ours: visible and tested).

    Args:
        model: the model id.
        max_tokens: answer length limit per request.
        temperature: sent when not ``None``.
        timeout: seconds before one attempt counts as timed out (then retried).
        max_retries: retries after the first attempt for transient failures.
        retry_base_s: first backoff step in seconds (doubles per retry).
        retry_cap_s: longest backoff step in seconds.
        max_retry_after_s: the longest ``retry-after`` wait honoured; longer ones are
            cut to this.
        max_concurrency, max_llm_tokens, transcript, tokens_used: as for
            :class:`BaseLLM`.
    """

    def __init__(
        self,
        *,
        model: str,
        max_tokens: int,
        temperature: float | None,
        timeout: float,
        max_retries: int,
        retry_base_s: float,
        retry_cap_s: float,
        max_retry_after_s: float,
        max_concurrency: int,
        max_llm_tokens: int | None,
        transcript: str | os.PathLike[str] | None,
        tokens_used: int,
    ):
        super().__init__(
            model=model,
            params={"max_tokens": int(max_tokens), "temperature": temperature},
            transcript=transcript,
            max_concurrency=max_concurrency,
            max_llm_tokens=max_llm_tokens,
            tokens_used=tokens_used,
        )
        self.max_tokens = int(max_tokens)
        self.temperature = temperature
        self.timeout = float(timeout)
        self.max_retries = int(max_retries)
        self.retry_base_s = float(retry_base_s)
        self.retry_cap_s = float(retry_cap_s)
        self.max_retry_after_s = float(max_retry_after_s)
        self._rng = random.Random()

    def _backoff_s(self, attempt: int) -> float:
        """Exponential backoff with jitter: uniform in ``[d/2, d]``,
        ``d = min(retry_cap_s, retry_base_s * 2**attempt)``."""
        step = min(self.retry_cap_s, self.retry_base_s * (2.0**attempt))
        return self._rng.uniform(step / 2.0, step)

    def _asked_wait_s(self, headers: Any) -> float | None:
        """The wait the server asked for (``retry-after``), capped; ``None`` if none."""
        asked = retry_after_s(headers)
        return None if asked is None else min(asked, self.max_retry_after_s)

    def _with_retries(
        self,
        attempt: Callable[[int], Completion | tuple[float, str]],
        *,
        label: str,
        gave_up: Callable[[str], str],
    ) -> Completion:
        """Call ``attempt(n)`` until it returns a :class:`Completion`.

        Args:
            attempt: one try; returns the answer, or ``(wait_s, what_failed)`` for a
                transient failure; raises for a permanent one.
            label: the API's name in the log lines.
            gave_up: the message of the final :class:`LLMError`, given the last failure.
        """
        last = ""
        for n in range(self.max_retries + 1):
            result = attempt(n)
            if isinstance(result, Completion):
                return result
            wait_s, last = result
            if n == self.max_retries:
                break
            _log.warning(
                "%s request attempt %d/%d: %s; retrying in %.2fs",
                label,
                n + 1,
                self.max_retries + 1,
                last,
                wait_s,
            )
            time.sleep(wait_s)
        raise LLMError(gave_up(last))

"""The Anthropic backend: the official ``anthropic`` SDK, Messages API.

The SDK's own retries are switched off (``max_retries=0``) and replaced by ours, so
every attempt, wait and failure is visible and tested:

- transient failures (429, 408, 409, 5xx, 529 overloaded, timeouts, dropped
  connections) are retried up to ``max_retries`` times. The wait honours the
  server's ``retry-after-ms`` / ``retry-after`` header when it sends one, otherwise
  it is exponential backoff with jitter: ``d = min(retry_cap_s, retry_base_s * 2**n)``,
  a wait drawn uniformly in ``[d/2, d]``;
- permanent failures (400, 401, 403, 404, 413 and the other 4xx) raise
  :class:`PermanentLLMError` at once, with a message that says what to fix.

Examples:
    >>> llm = AnthropicLLM(api_key="sk-test", base_url="http://127.0.0.1:9")  # doctest: +SKIP
    >>> llm.complete(Request(messages=({"role": "user", "content": "hi"},)))  # doctest: +SKIP
"""

from __future__ import annotations

import os
from typing import Any

import anthropic

from lesr_torchrl.llm._common import (
    CONNECT_RETRY_S,
    DEFAULT_MAX_CONCURRENCY,
    DEFAULT_MAX_RETRIES,
    DEFAULT_MAX_RETRY_AFTER_S,
    DEFAULT_MAX_TOKENS,
    DEFAULT_RETRY_BASE_S,
    DEFAULT_RETRY_CAP_S,
    DEFAULT_TIMEOUT_S,
    ConnectionRetries,
    RemoteLLM,
    env_default,
)
from lesr_torchrl.llm.base import Completion, LLMError, PermanentLLMError, Request

__all__ = ["AnthropicLLM", "DEFAULT_MODEL", "PRICES_USD_PER_MTOK", "price_of"]

#: Used when neither ``model=`` nor ``LESR_MODEL`` is given.
DEFAULT_MODEL = "claude-sonnet-4-6"

#: Estimated list prices in USD per million tokens, ``(input, output)``, matched by
#: the longest prefix of the model id. These are *estimates* for budgeting and
#: reports, copied from Anthropic's public price list at the time of writing: the
#: bill is what the Anthropic console says. A model not listed has no estimate.
PRICES_USD_PER_MTOK: dict[str, tuple[float, float]] = {
    "claude-opus-4-5": (5.0, 25.0),
    "claude-opus-4-6": (5.0, 25.0),
    "claude-opus-4-1": (15.0, 75.0),
    "claude-opus-4-0": (15.0, 75.0),
    "claude-opus-4-2": (15.0, 75.0),  # claude-opus-4-20250514
    "claude-sonnet-4": (3.0, 15.0),
    "claude-3-7-sonnet": (3.0, 15.0),
    "claude-3-5-sonnet": (3.0, 15.0),
    "claude-haiku-4-5": (1.0, 5.0),
    "claude-3-5-haiku": (0.8, 4.0),
    "claude-3-haiku": (0.25, 1.25),
}

# Statuses worth retrying: rate limits, lock conflicts, request timeouts and every
# server-side failure (500, 502, 503, 504, 529 overloaded).
_RETRYABLE = {408, 409, 429}


def price_of(model: str) -> tuple[float, float] | None:
    """``(input, output)`` USD per million tokens for ``model``, or ``None``.

    Examples:
        >>> price_of("claude-sonnet-4-6")
        (3.0, 15.0)
        >>> price_of("my-local-model") is None
        True
    """
    best = ""
    for prefix in PRICES_USD_PER_MTOK:
        if model.startswith(prefix) and len(prefix) > len(best):
            best = prefix
    return PRICES_USD_PER_MTOK[best] if best else None


class AnthropicLLM(RemoteLLM):
    """Claude through the Messages API.

    Args:
        model: model id; default ``LESR_MODEL`` from the environment, else
            :data:`DEFAULT_MODEL`.
        api_key: default ``ANTHROPIC_API_KEY`` from the environment.
        base_url: API root for gateways and proxies; default ``ANTHROPIC_BASE_URL``
            or the SDK's default.
        max_tokens: answer length limit per request (4096: a prose analysis plus
            two functions fits comfortably).
        temperature: ``None`` (default) sends none, so the model samples with the
            API's default, which is what gives the K samples their diversity. A
            value is sent as ``temperature`` in the request body for models and
            gateways that still accept it.
        timeout, max_retries, retry_base_s, retry_cap_s, max_retry_after_s: the
            retry policy, as for :class:`~lesr_torchrl.llm._common.RemoteLLM`.
        connect_retry_s: connection failures (DNS, refused, reset) are retried for at
            most this many seconds per request, then the request fails naming the
            base URL (default 30).
        max_concurrency: requests of one ``complete_many`` in flight at once.
        max_llm_tokens: token budget (see :class:`~lesr_torchrl.llm._common.BaseLLM`).
        transcript: transcript path to append to.
        tokens_used: tokens already spent by a resumed run.

    Raises:
        PermanentLLMError: no API key was given or found.
    """

    name = "anthropic"

    def __init__(
        self,
        *,
        model: str | None = None,
        api_key: str | None = None,
        base_url: str | None = None,
        max_tokens: int = DEFAULT_MAX_TOKENS,
        temperature: float | None = None,
        timeout: float = DEFAULT_TIMEOUT_S,
        max_retries: int = DEFAULT_MAX_RETRIES,
        retry_base_s: float = DEFAULT_RETRY_BASE_S,
        retry_cap_s: float = DEFAULT_RETRY_CAP_S,
        max_retry_after_s: float = DEFAULT_MAX_RETRY_AFTER_S,
        connect_retry_s: float = CONNECT_RETRY_S,
        max_concurrency: int = DEFAULT_MAX_CONCURRENCY,
        max_llm_tokens: int | None = None,
        transcript: str | os.PathLike[str] | None = None,
        tokens_used: int = 0,
    ):
        super().__init__(
            model=env_default(model, "LESR_MODEL", DEFAULT_MODEL),
            max_tokens=max_tokens,
            temperature=temperature,
            timeout=timeout,
            max_retries=max_retries,
            retry_base_s=retry_base_s,
            retry_cap_s=retry_cap_s,
            max_retry_after_s=max_retry_after_s,
            max_concurrency=max_concurrency,
            max_llm_tokens=max_llm_tokens,
            transcript=transcript,
            tokens_used=tokens_used,
        )
        api_key = env_default(api_key, "ANTHROPIC_API_KEY")
        if not api_key:
            raise PermanentLLMError(
                "no Anthropic API key: set ANTHROPIC_API_KEY (or pass api_key=), "
                "or use --llm offline to run without an LLM"
            )
        self.connect_retry_s = float(connect_retry_s)
        self._client = anthropic.Anthropic(
            api_key=api_key,
            base_url=env_default(base_url, "ANTHROPIC_BASE_URL"),
            timeout=self.timeout,
            max_retries=0,  # ours (RemoteLLM): visible, tested, honouring retry-after
        )

    def _prices(self) -> tuple[float, float] | None:
        return price_of(self.model)

    def _complete(self, request: Request) -> Completion:
        kwargs: dict[str, Any] = {
            "model": self.model,
            "max_tokens": self.max_tokens,
            "messages": [dict(m) for m in request.messages],
        }
        if request.system:
            kwargs["system"] = request.system
        if self.temperature is not None:
            # Not a keyword of this SDK's messages.create; sent in the body as is.
            kwargs["extra_body"] = {"temperature": self.temperature}
        connection = ConnectionRetries(self.connect_retry_s)

        def attempt(n: int) -> Completion | tuple[float, str]:
            try:
                msg = self._client.messages.create(**kwargs)
            except anthropic.APIStatusError as err:
                status = int(err.status_code)
                if not (status in _RETRYABLE or status >= 500):
                    raise PermanentLLMError(self._explain(err)) from err
                wait = self._asked_wait_s(err.response.headers)
                if wait is None:
                    wait = self._backoff_s(n)
                detail = err.api_message or err.message
                return wait, f"HTTP {status} ({err.type or 'error'}: {detail})"
            except anthropic.APITimeoutError:
                return self._backoff_s(n), f"timed out after {self.timeout:g}s"
            except anthropic.APIConnectionError as err:
                wait = self._backoff_s(n)
                if not connection.allows(wait):
                    raise LLMError(
                        f"cannot reach the Anthropic API at {self._client.base_url} "
                        f"({_cause(err)}; retried for {self.connect_retry_s:g} s): check the "
                        "network, a proxy (HTTPS_PROXY) or ANTHROPIC_BASE_URL / --base-url; "
                        "everything answered so far is kept"
                    ) from err
                return wait, f"connection failed ({err.message})"
            text = "".join(
                getattr(block, "text", "")
                for block in msg.content
                if getattr(block, "type", "") == "text"
            )
            usage = {
                "input_tokens": int(msg.usage.input_tokens or 0),
                "output_tokens": int(msg.usage.output_tokens or 0),
            }
            return Completion(
                text=text, model=self.model, usage=usage, stop_reason=str(msg.stop_reason or "")
            )

        return self._with_retries(
            attempt,
            label="Anthropic",
            gave_up=lambda last: (
                f"the Anthropic API kept failing after {self.max_retries + 1} attempts (last: "
                f"{last}). Everything answered so far is in the transcript: resume the run "
                "later (lesr run --resume DIR), or allow more retries or a longer timeout "
                "(the LLM options max_retries and timeout)."
            ),
        )

    def _explain(self, err: anthropic.APIStatusError) -> str:
        """A message for a permanent failure that says what to fix."""
        status = int(err.status_code)
        detail = err.api_message or err.message
        if status == 401:
            return (
                f"ANTHROPIC_API_KEY was rejected (401: {detail}): set a valid key, or "
                "use --llm offline to run without an LLM"
            )
        if status == 403:
            return (
                f"the API key may not use model {self.model!r} (403: {detail}): use a key "
                "with access to it or choose another with --model / LESR_MODEL"
            )
        if status == 404:
            return (
                f"model {self.model!r} or the endpoint was not found (404: {detail}): set "
                f"--model / LESR_MODEL to a valid model id such as {DEFAULT_MODEL!r}, and "
                "check --base-url"
            )
        if status == 413:
            return (
                f"the prompt is too large for the API (413: {detail}): shorten the task "
                "description or lower the number of candidates fed back"
            )
        if status == 400:
            return (
                f"the API rejected the request as invalid (400: {detail}): check the model "
                f"(--model, now {self.model!r}) and the LLM options max_tokens "
                f"({self.max_tokens}) and temperature ({self.temperature})"
            )
        if status == 402:
            return f"the account cannot pay for the request (402: {detail}): check billing"
        return f"the API refused the request (HTTP {status}: {detail}); retrying cannot fix it"


def _cause(err: BaseException) -> str:
    """The innermost cause of a connection error, e.g. the DNS lookup's failure."""
    while err.__cause__ is not None:
        err = err.__cause__
    return f"{type(err).__name__}: {err}" if str(err) else type(err).__name__

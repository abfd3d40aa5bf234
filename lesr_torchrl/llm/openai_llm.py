"""OpenAI-compatible servers (vLLM, Ollama, llama.cpp's server) through the
official ``openai`` SDK, an optional extra (``pip install openai``).

Chat Completions API; the same retry policy as the Anthropic backend (the SDK's
retries off, ours instead: backoff with jitter honouring ``retry-after`` up to
``max_retry_after_s``; permanent 4xx stop at once with what to fix). Tested with the
real SDK against a fake server (``tests/test_llm_openai.py``).

Examples:
    >>> llm = OpenAILLM(base_url="http://localhost:11434/v1", model="qwen2.5-coder")  # doctest: +SKIP
    >>> llm.complete(Request(messages=({"role": "user", "content": "hi"},)))  # doctest: +SKIP
"""

from __future__ import annotations

import logging
import os
import random
import time
from typing import Any

from lesr_torchrl.llm._common import BaseLLM, retry_after_s
from lesr_torchrl.llm.base import Completion, LLMError, PermanentLLMError, Request

__all__ = ["OpenAILLM"]

_log = logging.getLogger("lesr_torchrl.llm")


def _import_openai() -> Any:
    try:
        import openai
    except ModuleNotFoundError as err:
        raise PermanentLLMError(
            "--llm openai needs the openai SDK, which is not installed: run "
            "`pip install openai` or `pip install 'lesr-torchrl[openai]'` (or use --llm "
            "anthropic / --llm offline)"
        ) from err
    return openai


class OpenAILLM(BaseLLM):
    """A model behind an OpenAI-compatible Chat Completions endpoint.

    Args:
        model: model name the server knows (``LESR_MODEL`` by default); required.
        base_url: the server's ``/v1`` root (``OPENAI_BASE_URL`` by default).
        api_key: ``OPENAI_API_KEY`` by default; local servers accept any string.
        max_tokens, temperature, timeout, max_retries, retry_base_s, retry_cap_s,
        max_retry_after_s, max_concurrency, max_llm_tokens, transcript, tokens_used: as
            for :class:`~lesr_torchrl.llm.anthropic_llm.AnthropicLLM` (temperature
            defaults to 1.0 here, which servers accept).

    Raises:
        PermanentLLMError: the ``openai`` SDK is not installed, or no model is named.
    """

    name = "openai"

    def __init__(
        self,
        *,
        model: str | None = None,
        base_url: str | None = None,
        api_key: str | None = None,
        max_tokens: int = 4096,
        temperature: float | None = 1.0,
        timeout: float = 300.0,
        max_retries: int = 8,
        retry_base_s: float = 1.0,
        retry_cap_s: float = 60.0,
        max_retry_after_s: float = 600.0,
        max_concurrency: int = 6,
        max_llm_tokens: int | None = None,
        transcript: str | os.PathLike[str] | None = None,
        tokens_used: int = 0,
    ):
        openai = _import_openai()
        model = model or os.environ.get("LESR_MODEL")
        if not model:
            raise PermanentLLMError(
                "--llm openai needs a model name: pass --model (or set LESR_MODEL) to a "
                "model your server serves"
            )
        super().__init__(
            model=model,
            params={"max_tokens": int(max_tokens), "temperature": temperature},
            transcript=transcript,
            max_concurrency=max_concurrency,
            max_llm_tokens=max_llm_tokens,
            tokens_used=tokens_used,
        )
        self._openai = openai
        self.max_tokens = int(max_tokens)
        self.temperature = temperature
        self.timeout = float(timeout)
        self.max_retries = int(max_retries)
        self.retry_base_s = float(retry_base_s)
        self.retry_cap_s = float(retry_cap_s)
        self.max_retry_after_s = float(max_retry_after_s)
        self._rng = random.Random()
        self._client = openai.OpenAI(
            api_key=api_key or os.environ.get("OPENAI_API_KEY") or "not-needed",
            base_url=base_url or os.environ.get("OPENAI_BASE_URL") or None,
            timeout=self.timeout,
            max_retries=0,
        )

    def _complete(self, request: Request) -> Completion:
        openai = self._openai
        messages = ([{"role": "system", "content": request.system}] if request.system else []) + [
            dict(m) for m in request.messages
        ]
        kwargs: dict[str, Any] = {
            "model": self.model,
            "messages": messages,
            "max_tokens": self.max_tokens,
        }
        if self.temperature is not None:
            kwargs["temperature"] = self.temperature
        last = ""
        for attempt in range(self.max_retries + 1):
            step = min(self.retry_cap_s, self.retry_base_s * 2.0**attempt)
            wait = self._rng.uniform(step / 2.0, step)
            try:
                resp = self._client.chat.completions.create(**kwargs)
            except openai.APIStatusError as err:
                status = int(err.status_code)
                if not (status in (408, 409, 429) or status >= 500):
                    raise PermanentLLMError(self._explain(err)) from err
                asked = retry_after_s(err.response.headers)
                wait = min(asked, self.max_retry_after_s) if asked is not None else wait
                last = f"HTTP {status} ({_detail(err)})"
            except openai.APITimeoutError:
                last = f"timed out after {self.timeout:g}s"
            except openai.APIConnectionError as err:
                last = f"connection failed ({err.message})"
            else:
                if not resp.choices:
                    raise LLMError(
                        f"the server at {self._client.base_url} answered without a choice "
                        f"(model {self.model!r}); check that it serves Chat Completions"
                    )
                choice = resp.choices[0]
                usage = getattr(resp, "usage", None)
                return Completion(
                    text=choice.message.content or "",
                    model=self.model,
                    usage={
                        "input_tokens": int(getattr(usage, "prompt_tokens", 0) or 0),
                        "output_tokens": int(getattr(usage, "completion_tokens", 0) or 0),
                    },
                    stop_reason=str(choice.finish_reason or ""),
                )
            if attempt == self.max_retries:
                break
            _log.warning(
                "OpenAI-compatible request attempt %d/%d: %s; retrying in %.2fs",
                attempt + 1,
                self.max_retries + 1,
                last,
                wait,
            )
            time.sleep(wait)
        raise LLMError(
            f"the OpenAI-compatible server at {self._client.base_url} kept failing after "
            f"{self.max_retries + 1} attempts (last: {last}). Everything answered so far is "
            "in the transcript: check that the server runs, then resume the run (lesr run "
            "--resume DIR)."
        )

    def _explain(self, err: Any) -> str:
        """A message for a permanent failure that says what to fix."""
        status = int(err.status_code)
        detail = _detail(err)
        url = self._client.base_url
        if status in (401, 403):
            return (
                f"the server rejected the API key ({status}: {detail}): set OPENAI_API_KEY "
                "(or pass api_key=) to a key it accepts; local servers take any string"
            )
        if status == 404:
            return (
                f"model {self.model!r} or the endpoint was not found ({status}: {detail}): "
                f"set --model to a model the server serves and check --base-url (now {url}; "
                "it usually ends in /v1)"
            )
        if status in (400, 413, 422):
            return (
                f"the server rejected the request as invalid ({status}: {detail}): check "
                f"--model (now {self.model!r}) and the LLM options max_tokens "
                f"({self.max_tokens}) and temperature ({self.temperature})"
            )
        return f"the server at {url} refused the request (HTTP {status}: {detail})"


def _detail(err: Any) -> str:
    """The server's own error message (``{"error": {"message": ...}}``), else the SDK's."""
    body = getattr(err, "body", None)
    if isinstance(body, dict):
        inner = body.get("error", body)
        message = inner.get("message") if isinstance(inner, dict) else inner
        if message:
            return str(message)
    return str(getattr(err, "message", err))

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

import os
from typing import Any

from lesr_torchrl.llm._common import (
    DEFAULT_MAX_CONCURRENCY,
    DEFAULT_MAX_RETRIES,
    DEFAULT_MAX_RETRY_AFTER_S,
    DEFAULT_MAX_TOKENS,
    DEFAULT_RETRY_BASE_S,
    DEFAULT_RETRY_CAP_S,
    DEFAULT_TIMEOUT_S,
    RemoteLLM,
    env_default,
)
from lesr_torchrl.llm.base import Completion, LLMError, PermanentLLMError, Request

__all__ = ["OpenAILLM"]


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


class OpenAILLM(RemoteLLM):
    """A model behind an OpenAI-compatible Chat Completions endpoint.

    Args:
        model: model name the server knows (``LESR_MODEL`` by default); required.
        base_url: the server's ``/v1`` root (``OPENAI_BASE_URL`` by default).
        api_key: ``OPENAI_API_KEY`` by default; local servers accept any string.
        max_tokens: this and ``temperature``, ``timeout``, ``max_retries``,
            ``retry_base_s``, ``retry_cap_s``, ``max_retry_after_s``,
            ``max_concurrency``, ``max_llm_tokens``, ``transcript``, ``tokens_used``: as
            for :class:`~lesr_torchrl.llm._common.RemoteLLM`, with the defaults of
            :class:`~lesr_torchrl.llm.anthropic_llm.AnthropicLLM` (but temperature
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
        max_tokens: int = DEFAULT_MAX_TOKENS,
        temperature: float | None = 1.0,
        timeout: float = DEFAULT_TIMEOUT_S,
        max_retries: int = DEFAULT_MAX_RETRIES,
        retry_base_s: float = DEFAULT_RETRY_BASE_S,
        retry_cap_s: float = DEFAULT_RETRY_CAP_S,
        max_retry_after_s: float = DEFAULT_MAX_RETRY_AFTER_S,
        max_concurrency: int = DEFAULT_MAX_CONCURRENCY,
        max_llm_tokens: int | None = None,
        transcript: str | os.PathLike[str] | None = None,
        tokens_used: int = 0,
    ):
        openai = _import_openai()
        model = env_default(model, "LESR_MODEL")
        if not model:
            raise PermanentLLMError(
                "--llm openai needs a model name: pass --model (or set LESR_MODEL) to a "
                "model your server serves"
            )
        super().__init__(
            model=model,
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
        self._openai = openai
        self._client = openai.OpenAI(
            api_key=env_default(api_key, "OPENAI_API_KEY", "not-needed"),
            base_url=env_default(base_url, "OPENAI_BASE_URL"),
            timeout=self.timeout,
            max_retries=0,  # ours (RemoteLLM): visible, tested, honouring retry-after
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

        def attempt(n: int) -> Completion | tuple[float, str]:
            wait = self._backoff_s(n)
            try:
                resp = self._client.chat.completions.create(**kwargs)
            except openai.APIStatusError as err:
                status = int(err.status_code)
                if not (status in (408, 409, 429) or status >= 500):
                    raise PermanentLLMError(self._explain(err)) from err
                asked = self._asked_wait_s(err.response.headers)
                return (wait if asked is None else asked), f"HTTP {status} ({_detail(err)})"
            except openai.APITimeoutError:
                return wait, f"timed out after {self.timeout:g}s"
            except openai.APIConnectionError as err:
                return wait, f"connection failed ({err.message})"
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

        return self._with_retries(
            attempt,
            label="OpenAI-compatible",
            gave_up=lambda last: (
                f"the OpenAI-compatible server at {self._client.base_url} kept failing after "
                f"{self.max_retries + 1} attempts (last: {last}). Everything answered so far "
                "is in the transcript: check that the server runs, then resume the run (lesr "
                "run --resume DIR)."
            ),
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

"""OpenAI-compatible servers (vLLM, Ollama, llama.cpp's server) through the
official ``openai`` SDK, an optional extra (``pip install openai``).

Chat Completions API; the same retry policy as the Anthropic backend (our own
backoff with jitter honouring ``retry-after``; permanent 4xx stop at once).

Examples:
    >>> llm = OpenAILLM(base_url="http://127.0.0.1:8000/v1", model="qwen")  # doctest: +SKIP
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
            "`pip install openai` (or use --llm anthropic / --llm offline)"
        ) from err
    return openai


class OpenAILLM(BaseLLM):
    """A model behind an OpenAI-compatible Chat Completions endpoint.

    Args:
        model: model name the server knows (``LESR_MODEL`` by default); required.
        base_url: the server's ``/v1`` root (``OPENAI_BASE_URL`` by default).
        api_key: ``OPENAI_API_KEY`` by default; local servers accept any string.
        max_tokens, temperature, timeout, max_retries, retry_base_s, retry_cap_s,
        max_concurrency, max_llm_tokens, transcript, tokens_used: as for
            :class:`~lesr_torchrl.llm.anthropic_llm.AnthropicLLM` (temperature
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
                    raise PermanentLLMError(
                        f"the server at {self._client.base_url} refused the request (HTTP "
                        f"{status}: {err.message}): check --model {self.model!r}, --base-url "
                        "and the API key"
                    ) from err
                asked = retry_after_s(err.response.headers)
                wait = asked if asked is not None else wait
                last = f"HTTP {status}"
            except openai.APITimeoutError:
                last = f"timed out after {self.timeout:g}s"
            except openai.APIConnectionError as err:
                last = f"connection failed ({err})"
            else:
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
            _log.warning("OpenAI-compatible request failed: %s; retrying in %.2fs", last, wait)
            time.sleep(wait)
        raise LLMError(
            f"the OpenAI-compatible server kept failing after {self.max_retries + 1} attempts "
            f"(last: {last}); resume the run later with lesr run --resume DIR"
        )

"""A small fake of the OpenAI Chat Completions API on 127.0.0.1, for tests.

The same server as :mod:`fake_anthropic` (scripted :class:`Reply` queue, a responder
when it is empty, every request recorded with its arrival and finish times), speaking
``POST /v1/chat/completions``: the real ``openai`` SDK talks to it over HTTP, as it
would to vLLM, Ollama or llama.cpp's server.

Examples:
    >>> import openai
    >>> with FakeOpenAI() as fake:
    ...     fake.script(Reply(status=503), Reply(text="hello"))
    ...     client = openai.OpenAI(api_key="x", base_url=fake.url + "/v1", max_retries=0)
    ...     # first call raises InternalServerError, second returns "hello"
"""

from __future__ import annotations

import json
from typing import Any

from fake_anthropic import FakeAnthropic, RecordedRequest, Reply

__all__ = ["FakeOpenAI", "RecordedRequest", "Reply"]

_ERROR_TYPES = {
    400: "invalid_request_error",
    401: "invalid_api_key",
    404: "model_not_found",
    429: "rate_limit_exceeded",
}


class FakeOpenAI(FakeAnthropic):
    """The fake server (see the module docstring); ``url + "/v1"`` is the base URL.

    A :class:`Reply`'s ``usage`` is ``{"input_tokens", "output_tokens"}`` as for the
    Anthropic fake; it is sent as ``prompt_tokens`` / ``completion_tokens``.
    """

    endpoint = "/v1/chat/completions"

    def ok_body(self, reply: Reply, body: dict[str, Any], n: int) -> dict[str, Any]:
        usage = reply.usage or {
            "input_tokens": max(1, len(json.dumps(body.get("messages", ""))) // 4),
            "output_tokens": max(1, len(reply.text) // 4),
        }
        return {
            "id": f"chatcmpl-fake{n:06d}",
            "object": "chat.completion",
            "created": 1_700_000_000 + n,
            "model": body.get("model", "unknown"),
            "choices": [
                {
                    "index": 0,
                    "message": {"role": "assistant", "content": reply.text},
                    "finish_reason": "stop",
                }
            ],
            "usage": {
                "prompt_tokens": usage["input_tokens"],
                "completion_tokens": usage["output_tokens"],
                "total_tokens": usage["input_tokens"] + usage["output_tokens"],
            },
        }

    def error_body(self, reply: Reply) -> dict[str, Any]:
        etype = _ERROR_TYPES.get(reply.status, "server_error")
        return {"error": {"message": reply.message or etype, "type": etype, "code": etype}}

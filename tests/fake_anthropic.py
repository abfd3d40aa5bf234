"""A small fake of the Anthropic Messages API on 127.0.0.1, for tests.

The real ``anthropic`` SDK talks to it over HTTP, so retries, timeouts and
concurrency are exercised exactly as they would be against the real service, with
no key and no network.

Each ``POST /v1/messages`` takes the next scripted :class:`Reply` from the queue;
when the queue is empty the ``responder`` (a function of the request body) answers.
Every request is recorded with its arrival and finish times, so a test can assert
that requests overlapped or that a ``retry-after`` wait was honoured.

Examples:
    >>> import anthropic
    >>> with FakeAnthropic() as fake:
    ...     fake.script(Reply(status=529), Reply(text="hello"))
    ...     client = anthropic.Anthropic(api_key="test", base_url=fake.url, max_retries=0)
    ...     # first call raises OverloadedError, second returns "hello"
"""

from __future__ import annotations

import json
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

__all__ = ["FakeAnthropic", "Reply", "RecordedRequest", "echo_responder"]

_ERROR_TYPES = {
    400: "invalid_request_error",
    401: "authentication_error",
    403: "permission_error",
    404: "not_found_error",
    413: "request_too_large",
    429: "rate_limit_error",
    500: "api_error",
    503: "api_error",
    529: "overloaded_error",
}


@dataclass
class Reply:
    """One scripted answer.

    Args:
        text: the assistant text of a 200 answer.
        status: HTTP status; anything but 200 sends an Anthropic-style error body.
        headers: extra response headers, e.g. ``{"retry-after": "0.3"}``.
        delay: seconds to wait before answering (longer than the client's timeout
            makes a timeout).
        message: the error message of a non-200 answer.
        usage: ``input_tokens`` / ``output_tokens`` of a 200 answer (default:
            about one token per four characters).
        drop: close the connection without answering (a dropped connection).
    """

    text: str = "ok"
    status: int = 200
    headers: dict[str, str] = field(default_factory=dict)
    delay: float = 0.0
    message: str = ""
    usage: dict[str, int] | None = None
    drop: bool = False


@dataclass
class RecordedRequest:
    """What the server received, and when (``time.monotonic`` seconds)."""

    path: str
    headers: dict[str, str]
    body: dict[str, Any]
    arrival: float
    finish: float = float("nan")
    status: int = 0


def echo_responder(body: dict[str, Any]) -> Reply:
    """Default answer: repeats the last user message's first 80 characters."""
    last = body.get("messages", [{}])[-1].get("content", "")
    if isinstance(last, list):
        last = " ".join(b.get("text", "") for b in last if isinstance(b, dict))
    return Reply(text=f"echo: {str(last)[:80]}")


class FakeAnthropic:
    """The fake server. Use as a context manager or call :meth:`start` / :meth:`stop`.

    Args:
        responder: answers a request when the script is empty; receives the parsed
            JSON body and returns a :class:`Reply` or a ``str`` (the answer text).
    """

    def __init__(self, responder: Callable[[dict[str, Any]], Reply | str] | None = None):
        self.responder = responder or echo_responder
        self.requests: list[RecordedRequest] = []
        self._queue: deque[Reply] = deque()
        self._lock = threading.Lock()
        self._in_flight = 0
        self.max_in_flight = 0
        self._stopping = threading.Event()
        self._server: ThreadingHTTPServer | None = None
        self._thread: threading.Thread | None = None

    # -- scripting -------------------------------------------------------------
    def script(self, *replies: Reply) -> None:
        """Append replies to the queue; each request consumes one, in arrival order."""
        with self._lock:
            self._queue.extend(replies)

    @property
    def url(self) -> str:
        assert self._server is not None, "start the server first"
        host, port = self._server.server_address[:2]
        return f"http://{host}:{port}"

    #: The path of the API's one endpoint (a subclass fakes another API).
    endpoint = "/v1/messages"

    def message_requests(self) -> list[RecordedRequest]:
        """The recorded requests to :attr:`endpoint`, in arrival order."""
        with self._lock:
            return [r for r in self.requests if r.path.startswith(self.endpoint)]

    def ok_body(self, reply: Reply, body: dict[str, Any], n: int) -> dict[str, Any]:
        """The JSON body of a 200 answer (the ``n``-th request)."""
        return _message_body(reply, body, n)

    def error_body(self, reply: Reply) -> dict[str, Any]:
        """The JSON body of an error answer."""
        etype = _ERROR_TYPES.get(reply.status, "api_error")
        return {"type": "error", "error": {"type": etype, "message": reply.message or etype}}

    # -- lifecycle -------------------------------------------------------------
    def start(self) -> FakeAnthropic:
        handler = _make_handler(self)
        self._server = ThreadingHTTPServer(("127.0.0.1", 0), handler)
        self._server.daemon_threads = True
        self._server.block_on_close = False
        self._thread = threading.Thread(
            target=self._server.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True
        )
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stopping.set()
        if self._server is not None:
            self._server.shutdown()
            self._server.server_close()
        if self._thread is not None:
            self._thread.join(timeout=5)

    def __enter__(self) -> FakeAnthropic:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- request handling ------------------------------------------------------
    def _next_reply(self, body: dict[str, Any]) -> Reply:
        with self._lock:
            if self._queue:
                return self._queue.popleft()
        out = self.responder(body)
        return Reply(text=out) if isinstance(out, str) else out


def _message_body(reply: Reply, body: dict[str, Any], n: int) -> dict[str, Any]:
    usage = reply.usage or {
        "input_tokens": max(1, len(json.dumps(body.get("messages", ""))) // 4),
        "output_tokens": max(1, len(reply.text) // 4),
    }
    return {
        "id": f"msg_fake_{n:06d}",
        "type": "message",
        "role": "assistant",
        "model": body.get("model", "unknown"),
        "content": [{"type": "text", "text": reply.text}],
        "stop_reason": "end_turn",
        "stop_sequence": None,
        "usage": usage,
    }


def _make_handler(fake: FakeAnthropic) -> type[BaseHTTPRequestHandler]:
    class _Handler(BaseHTTPRequestHandler):
        protocol_version = "HTTP/1.1"

        def log_message(self, format: str, *args: Any) -> None:  # keep test output clean
            pass

        def do_POST(self) -> None:  # noqa: N802 (http.server's naming)
            length = int(self.headers.get("content-length") or 0)
            raw = self.rfile.read(length) if length else b""
            try:
                body = json.loads(raw or b"{}")
            except json.JSONDecodeError:
                body = {"_raw": raw.decode("utf-8", "replace")}
            rec = RecordedRequest(
                path=self.path,
                headers={k.lower(): v for k, v in self.headers.items()},
                body=body,
                arrival=time.monotonic(),
            )
            with fake._lock:
                fake.requests.append(rec)
                n = len(fake.requests)
                fake._in_flight += 1
                fake.max_in_flight = max(fake.max_in_flight, fake._in_flight)
            try:
                reply = fake._next_reply(body)
                if reply.delay > 0:
                    fake._stopping.wait(reply.delay)
                rec.status = reply.status
                if reply.drop:
                    self.close_connection = True
                    self.connection.close()
                    return
                if reply.status == 200:
                    payload = fake.ok_body(reply, body, n)
                else:
                    payload = fake.error_body(reply)
                data = json.dumps(payload).encode()
                self.send_response(reply.status)
                self.send_header("content-type", "application/json")
                self.send_header("content-length", str(len(data)))
                self.send_header("request-id", f"req_fake_{n:06d}")
                for k, v in reply.headers.items():
                    self.send_header(k, v)
                self.end_headers()
                self.wfile.write(data)
                self.wfile.flush()
            except (BrokenPipeError, ConnectionResetError, OSError):
                # The client gave up (timeout) before the answer came: nothing to send.
                self.close_connection = True
            finally:
                rec.finish = time.monotonic()
                with fake._lock:
                    fake._in_flight -= 1

    return _Handler

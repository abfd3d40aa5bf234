"""The OpenAI-compatible backend with the real ``openai`` SDK against a fake Chat
Completions server on 127.0.0.1 (``tests/fake_openai.py``), as the Anthropic backend
is tested: answers, retries honouring ``retry-after``, timeouts, permanent errors,
concurrency, the transcript and its replay, token accounting. No key, no network.
"""

from __future__ import annotations

import json
import time

import pytest

pytest.importorskip("openai")

from fake_openai import FakeOpenAI, Reply  # noqa: E402

from lesr_torchrl.llm import (  # noqa: E402
    LLM,
    BudgetExceeded,
    LLMError,
    PermanentLLMError,
    Request,
    make_llm,
)
from lesr_torchrl.llm._common import estimate_prompt_tokens  # noqa: E402
from lesr_torchrl.llm.openai_llm import OpenAILLM  # noqa: E402
from lesr_torchrl.llm.transcript import read_transcript, request_hash  # noqa: E402

__all__: list[str] = []

pytestmark = pytest.mark.timeout(60)


@pytest.fixture
def fake():
    with FakeOpenAI() as server:
        yield server


def _llm(fake, tmp_path=None, **kw):
    opts = dict(
        model="qwen2.5-coder",
        base_url=fake.url + "/v1",
        retry_base_s=0.02,
        retry_cap_s=0.08,
        timeout=5.0,
        max_tokens=256,
    )
    opts.update(kw)
    if tmp_path is not None:
        opts["transcript"] = tmp_path / "llm_transcript.jsonl"
    return OpenAILLM(**opts)


def _req(text="Write revise_state.", system="You are a helpful assistant.", **meta):
    return Request(messages=({"role": "user", "content": text},), system=system, meta=meta)


def test_normal_answer_usage_and_transcript(fake, tmp_path, monkeypatch):
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    fake.script(
        Reply(text="def revise_state(s): ...", usage={"input_tokens": 1200, "output_tokens": 300})
    )
    llm = _llm(fake, tmp_path)
    req = _req(sample=1)
    out = llm.complete(req)

    assert out.text == "def revise_state(s): ..."
    assert out.usage == {"input_tokens": 1200, "output_tokens": 300}
    assert out.backend == "openai" and out.model == "qwen2.5-coder"
    assert out.stop_reason == "stop" and not out.replayed
    params = {"max_tokens": 256, "temperature": 1.0}
    assert out.request_hash == request_hash(req, model="qwen2.5-coder", params=params)

    (sent,) = fake.message_requests()
    assert sent.path == "/v1/chat/completions"
    assert sent.body["model"] == "qwen2.5-coder"
    assert sent.body["max_tokens"] == 256 and sent.body["temperature"] == 1.0
    assert sent.body["messages"] == [
        {"role": "system", "content": "You are a helpful assistant."},
        {"role": "user", "content": "Write revise_state."},
    ]
    assert sent.headers["x-stainless-retry-count"] == "0"  # our retries, not the SDK's
    assert sent.headers["authorization"] == "Bearer not-needed"  # local servers take any

    (line,) = read_transcript(tmp_path / "llm_transcript.jsonl")
    assert line["response"] == out.text and line["backend"] == "openai"
    assert line["usage"] == {"input_tokens": 1200, "output_tokens": 300}
    assert line["params"] == params and line["meta"] == {"sample": 1}
    assert llm.usage_totals() == {
        "requests": 1,
        "input_tokens": 1200,
        "output_tokens": 300,
        "replayed_requests": 0,
        "total_tokens": 1500,
    }
    assert llm.estimated_cost_usd() is None  # no price table for local models


def test_no_system_prompt_and_no_temperature(fake):
    _llm(fake, temperature=None).complete(_req(system=""))
    body = fake.message_requests()[0].body
    assert body["messages"] == [{"role": "user", "content": "Write revise_state."}]
    assert "temperature" not in body


def test_api_key_from_the_environment(fake, monkeypatch):
    monkeypatch.setenv("OPENAI_API_KEY", "sk-from-env")
    _llm(fake).complete(_req())
    assert fake.message_requests()[0].headers["authorization"] == "Bearer sk-from-env"


def test_429_retry_after_is_honoured(fake):
    fake.script(Reply(status=429, headers={"retry-after": "0.4"}), Reply(text="after wait"))
    assert _llm(fake).complete(_req()).text == "after wait"
    first, second = fake.message_requests()
    # Our own backoff would wait at most retry_cap_s = 0.08 s: only the header explains this.
    assert 0.4 <= second.arrival - first.finish < 2.0


def test_retry_after_is_capped(fake):
    fake.script(Reply(status=429, headers={"retry-after": "30"}), Reply(text="ok"))
    t0 = time.monotonic()
    assert _llm(fake, max_retry_after_s=0.2).complete(_req()).text == "ok"
    assert time.monotonic() - t0 < 3.0


def test_5xx_then_success_backs_off(fake):
    fake.script(Reply(status=500), Reply(status=503), Reply(text="third time"))
    llm = _llm(fake, retry_base_s=0.1, retry_cap_s=1.0)
    assert llm.complete(_req()).text == "third time"
    reqs = fake.message_requests()
    assert [r.status for r in reqs] == [500, 503, 200]
    # Waits drawn in [d/2, d] with d = 0.1 then 0.2 seconds.
    assert reqs[1].arrival - reqs[0].finish >= 0.05
    assert reqs[2].arrival - reqs[1].finish >= 0.1


def test_timeout_then_success(fake):
    fake.script(Reply(text="too late", delay=3.0), Reply(text="in time"))
    t0 = time.monotonic()
    assert _llm(fake, timeout=0.4).complete(_req()).text == "in time"
    assert time.monotonic() - t0 < 2.5
    assert len(fake.message_requests()) == 2


def test_dropped_connection_then_success(fake):
    fake.script(Reply(drop=True), Reply(text="reconnected"))
    assert _llm(fake).complete(_req()).text == "reconnected"
    assert len(fake.message_requests()) == 2


def test_401_stops_at_once_with_what_to_fix(fake, tmp_path):
    fake.script(Reply(status=401, message="Incorrect API key provided"))
    llm = _llm(fake, tmp_path)
    with pytest.raises(PermanentLLMError) as err:
        llm.complete(_req())
    msg = str(err.value)
    assert msg.startswith("the server rejected the API key (401: Incorrect API key provided)")
    assert "OPENAI_API_KEY" in msg
    assert len(fake.message_requests()) == 1  # not retried
    lines = (tmp_path / "llm_transcript.jsonl").read_text().splitlines()
    assert json.loads(lines[0])["event"] == "error"
    assert read_transcript(tmp_path / "llm_transcript.jsonl") == []


def test_404_names_the_model_and_the_base_url(fake):
    fake.script(Reply(status=404, message="model 'nope' not found"))
    with pytest.raises(PermanentLLMError) as err:
        _llm(fake, model="nope").complete(_req())
    msg = str(err.value)
    assert msg.startswith(
        "model 'nope' or the endpoint was not found (404: model 'nope' not found)"
    )
    assert f"--base-url (now {fake.url}/v1/" in msg
    assert len(fake.message_requests()) == 1


def test_400_stops_at_once(fake):
    fake.script(Reply(status=400, message="max_tokens is too large"))
    with pytest.raises(PermanentLLMError, match=r"as invalid \(400: max_tokens is too large\)"):
        _llm(fake).complete(_req())
    assert len(fake.message_requests()) == 1


def test_retries_exhausted_is_a_transient_error(fake):
    fake.script(*[Reply(status=503)] * 3)
    with pytest.raises(LLMError) as err:
        _llm(fake, max_retries=2).complete(_req())
    assert not isinstance(err.value, PermanentLLMError)
    assert "after 3 attempts" in str(err.value) and "--resume" in str(err.value)
    assert len(fake.message_requests()) == 3


def test_no_server_is_a_transient_error_naming_the_url():
    llm = OpenAILLM(model="m", base_url="http://127.0.0.1:9/v1", max_retries=1, retry_base_s=0.01)
    with pytest.raises(LLMError, match=r"connection failed") as err:
        llm.complete(_req())
    assert "http://127.0.0.1:9/v1" in str(err.value)


def test_k_requests_run_concurrently_and_bounded(fake):
    fake.responder = lambda body: Reply(text=body["messages"][-1]["content"].upper(), delay=0.4)
    llm = _llm(fake, max_concurrency=4)
    t0 = time.monotonic()
    out = llm.complete_many([_req(f"sample {k}") for k in range(4)])
    wall = time.monotonic() - t0
    assert [c.text for c in out] == [f"SAMPLE {k}" for k in range(4)]  # request order
    assert fake.max_in_flight == 4
    seen = fake.message_requests()
    assert max(r.arrival for r in seen) < min(r.finish for r in seen)
    assert wall < 4 * 0.4

    fake.max_in_flight = 0
    _llm(fake, max_concurrency=2).complete_many([_req(f"s{k}") for k in range(4)])
    assert fake.max_in_flight == 2


def test_transcript_replays_and_resume_sends_only_the_rest(fake, tmp_path):
    path = tmp_path / "llm_transcript.jsonl"
    reqs = [_req(f"sample {k}") for k in range(3)]
    live = make_llm("openai", model="m", base_url=fake.url + "/v1", transcript=path)
    answers = [c.text for c in live.complete_many(reqs[:2])]
    assert len(fake.message_requests()) == 2

    replay = make_llm(f"replay:{path}")
    assert [c.text for c in replay.complete_many(reqs[:2])] == answers
    assert len(fake.message_requests()) == 2

    resumed = make_llm("openai", model="m", base_url=fake.url + "/v1", transcript=path, resume=True)
    out = resumed.complete_many(reqs)
    assert [c.text for c in out[:2]] == answers and [c.replayed for c in out] == [
        True,
        True,
        False,
    ]
    assert out[2].text == "echo: sample 2"
    assert len(fake.message_requests()) == 3  # only the new one was sent


def test_budget_refuses_before_sending(fake):
    fake.responder = lambda body: Reply(text="x", usage={"input_tokens": 50, "output_tokens": 60})
    req = _req("p" * 30, system="")
    assert estimate_prompt_tokens(req) + 100 == 126
    llm = _llm(fake, max_tokens=100, max_llm_tokens=250)
    llm.complete(req)
    llm.complete(req)  # used 110: 126 <= 140 left
    with pytest.raises(BudgetExceeded, match="only 30 of the --max-llm-tokens budget of 250"):
        llm.complete(req)
    assert len(fake.message_requests()) == 2
    assert llm.usage_totals()["total_tokens"] == 220


def test_make_llm_and_missing_model(fake, monkeypatch):
    monkeypatch.setenv("LESR_MODEL", "llama3")
    monkeypatch.setenv("OPENAI_BASE_URL", fake.url + "/v1")
    llm = make_llm("openai", seed=3)  # seed: an offline option, ignored here
    assert isinstance(llm, OpenAILLM) and isinstance(llm, LLM)
    assert llm.model == "llama3" and llm.complete(_req("hi")).text == "echo: hi"
    monkeypatch.delenv("LESR_MODEL")
    with pytest.raises(PermanentLLMError, match="needs a model name: pass --model"):
        make_llm("openai")

"""The Anthropic backend with the real SDK against a fake Messages API on 127.0.0.1.

No key (a dummy one is passed) and no network: every request goes to
``tests/fake_anthropic.py``, which scripts failures and records arrival times.
"""

from __future__ import annotations

import json
import time

import pytest
from fake_anthropic import FakeAnthropic, Reply

from lesr_torchrl.llm import (
    LLM,
    BudgetExceeded,
    LLMError,
    PermanentLLMError,
    Request,
    default_llm_spec,
    make_llm,
)
from lesr_torchrl.llm._common import estimate_prompt_tokens
from lesr_torchrl.llm.anthropic_llm import AnthropicLLM, price_of
from lesr_torchrl.llm.transcript import read_transcript, request_hash

__all__: list[str] = []

pytestmark = pytest.mark.timeout(60)


@pytest.fixture
def fake():
    with FakeAnthropic() as server:
        yield server


def _llm(fake, tmp_path=None, **kw):
    opts = dict(
        api_key="test-key-not-real",
        base_url=fake.url,
        retry_base_s=0.02,
        retry_cap_s=0.08,
        timeout=5.0,
        max_tokens=256,
    )
    opts.update(kw)
    if tmp_path is not None:
        opts["transcript"] = tmp_path / "llm_transcript.jsonl"
    return AnthropicLLM(**opts)


def _req(text="Write revise_state.", system="You are a helpful assistant.", **meta):
    return Request(messages=({"role": "user", "content": text},), system=system, meta=meta)


def test_normal_answer_usage_transcript_and_cost(fake, tmp_path):
    fake.script(
        Reply(text="def revise_state(s): ...", usage={"input_tokens": 1200, "output_tokens": 300})
    )
    llm = _llm(fake, tmp_path, model="claude-sonnet-4-6")
    req = _req(sample=2, feedback=[{"score": 1.0}])
    out = llm.complete(req)

    assert out.text == "def revise_state(s): ..."
    assert out.usage == {"input_tokens": 1200, "output_tokens": 300}
    assert out.backend == "anthropic" and out.model == "claude-sonnet-4-6"
    assert out.stop_reason == "end_turn" and not out.replayed
    expected_hash = request_hash(req, model="claude-sonnet-4-6", params={"max_tokens": 256})
    assert out.request_hash == expected_hash

    # What the SDK actually sent.
    (sent,) = fake.message_requests()
    assert sent.body["model"] == "claude-sonnet-4-6"
    assert sent.body["max_tokens"] == 256
    assert sent.body["system"] == "You are a helpful assistant."
    assert sent.body["messages"] == [{"role": "user", "content": "Write revise_state."}]
    assert "temperature" not in sent.body  # API default unless asked
    assert sent.headers["x-stainless-retry-count"] == "0"

    (line,) = read_transcript(tmp_path / "llm_transcript.jsonl")
    assert line["response"] == out.text
    assert line["request_hash"] == expected_hash
    assert line["usage"] == {"input_tokens": 1200, "output_tokens": 300}
    assert line["params"] == {"max_tokens": 256}
    assert line["occurrence"] == 0 and line["meta"] == {"sample": 2}  # feedback left out
    assert line["latency_s"] > 0 and line["timestamp"].endswith("+00:00")

    assert llm.usage_totals() == {
        "requests": 1,
        "input_tokens": 1200,
        "output_tokens": 300,
        "replayed_requests": 0,
        "total_tokens": 1500,
    }
    # claude-sonnet-4*: $3 / $15 per million tokens.
    assert llm.estimated_cost_usd() == pytest.approx((1200 * 3.0 + 300 * 15.0) / 1e6)
    assert price_of("unknown-model") is None


def test_temperature_is_sent_when_set(fake):
    _llm(fake, temperature=0.7).complete(_req())
    assert fake.message_requests()[0].body["temperature"] == 0.7


def test_529_overloaded_then_success(fake):
    fake.script(Reply(status=529, message="Overloaded"), Reply(text="fine"))
    assert _llm(fake).complete(_req()).text == "fine"
    assert [r.status for r in fake.message_requests()] == [529, 200]


def test_429_retry_after_is_honoured(fake):
    fake.script(Reply(status=429, headers={"retry-after": "0.4"}), Reply(text="after wait"))
    assert _llm(fake).complete(_req()).text == "after wait"
    first, second = fake.message_requests()
    gap = second.arrival - first.finish
    # Our own backoff would wait at most retry_cap_s = 0.08 s: only the header explains this.
    assert 0.4 <= gap < 2.0


def test_retry_after_ms_is_honoured(fake):
    fake.script(Reply(status=429, headers={"retry-after-ms": "300"}), Reply(text="ok"))
    assert _llm(fake).complete(_req()).text == "ok"
    first, second = fake.message_requests()
    assert 0.3 <= second.arrival - first.finish < 2.0


def test_500_twice_then_success_backs_off(fake):
    fake.script(Reply(status=500), Reply(status=500), Reply(text="third time"))
    llm = _llm(fake, retry_base_s=0.1, retry_cap_s=1.0)
    assert llm.complete(_req()).text == "third time"
    reqs = fake.message_requests()
    assert [r.status for r in reqs] == [500, 500, 200]
    # Waits drawn in [d/2, d] with d = 0.1 then 0.2 seconds.
    assert reqs[1].arrival - reqs[0].finish >= 0.05
    assert reqs[2].arrival - reqs[1].finish >= 0.1


def test_timeout_then_success(fake):
    fake.script(Reply(text="too late", delay=3.0), Reply(text="in time"))
    t0 = time.monotonic()
    assert _llm(fake, timeout=0.4).complete(_req()).text == "in time"
    assert time.monotonic() - t0 < 2.5  # gave up on the slow attempt
    assert len(fake.message_requests()) == 2


def test_dropped_connection_then_success(fake):
    fake.script(Reply(drop=True), Reply(text="reconnected"))
    assert _llm(fake).complete(_req()).text == "reconnected"
    assert len(fake.message_requests()) == 2


def test_401_stops_at_once_with_what_to_fix(fake, tmp_path):
    fake.script(Reply(status=401, message="invalid x-api-key"))
    llm = _llm(fake, tmp_path)
    with pytest.raises(PermanentLLMError) as err:
        llm.complete(_req())
    msg = str(err.value)
    assert msg.startswith("ANTHROPIC_API_KEY was rejected (401: invalid x-api-key)")
    assert "--llm offline" in msg
    assert len(fake.message_requests()) == 1  # not retried
    # The failure is on record, and a replay ignores it.
    lines = (tmp_path / "llm_transcript.jsonl").read_text().splitlines()
    assert json.loads(lines[0])["event"] == "error"
    assert read_transcript(tmp_path / "llm_transcript.jsonl") == []


def test_400_stops_at_once_with_what_to_fix(fake):
    fake.script(Reply(status=400, message="max_tokens: 999999 > 64000"))
    with pytest.raises(PermanentLLMError) as err:
        _llm(fake).complete(_req())
    msg = str(err.value)
    assert "rejected the request as invalid (400: max_tokens: 999999 > 64000)" in msg
    assert "max_tokens (256)" in msg
    assert len(fake.message_requests()) == 1


def test_404_unknown_model_names_the_model(fake):
    fake.script(Reply(status=404, message="model: claude-nope"))
    with pytest.raises(PermanentLLMError, match=r"model 'claude-nope' .*not found \(404"):
        _llm(fake, model="claude-nope").complete(_req())


def test_retries_exhausted_is_a_transient_error(fake):
    fake.script(*[Reply(status=503)] * 3)
    with pytest.raises(LLMError) as err:
        _llm(fake, max_retries=2).complete(_req())
    assert not isinstance(err.value, PermanentLLMError)
    assert "after 3 attempts" in str(err.value) and "--resume" in str(err.value)
    assert len(fake.message_requests()) == 3


def test_k_requests_run_concurrently_and_bounded(fake):
    fake.responder = lambda body: Reply(text=body["messages"][0]["content"].upper(), delay=0.4)
    llm = _llm(fake, max_concurrency=4)
    reqs = [_req(f"sample {k}") for k in range(4)]
    t0 = time.monotonic()
    out = llm.complete_many(reqs)
    wall = time.monotonic() - t0
    assert [c.text for c in out] == [f"SAMPLE {k}" for k in range(4)]  # request order
    assert fake.max_in_flight == 4
    seen = fake.message_requests()
    # Every request arrived before any finished: all four overlapped at the server.
    assert max(r.arrival for r in seen) < min(r.finish for r in seen)
    assert wall < 4 * 0.4

    fake.max_in_flight = 0
    llm2 = _llm(fake, max_concurrency=2)
    llm2.complete_many([_req(f"s{k}") for k in range(4)])
    assert fake.max_in_flight == 2


def test_permanent_failure_in_a_batch_keeps_the_answers_that_came(fake, tmp_path):
    def responder(body):
        text = body["messages"][0]["content"]
        if text == "bad":
            return Reply(status=400, message="bad prompt")
        return Reply(text=f"answer to {text}", delay=0.2)

    fake.responder = responder
    llm = _llm(fake, tmp_path, max_concurrency=3)
    with pytest.raises(PermanentLLMError):
        llm.complete_many([_req("a"), _req("bad"), _req("c")])
    kept = read_transcript(tmp_path / "llm_transcript.jsonl")
    assert sorted(r["response"] for r in kept) == ["answer to a", "answer to c"]


def test_budget_refuses_before_sending(fake):
    fake.responder = lambda body: Reply(text="x", usage={"input_tokens": 50, "output_tokens": 60})
    req = _req("p" * 30, system="")
    est = estimate_prompt_tokens(req) + 100  # prompt estimate + max_tokens
    assert est == 10 + 16 + 100
    llm = _llm(fake, max_tokens=100, max_llm_tokens=250)
    llm.complete(req)  # 126 <= 250
    llm.complete(req)  # used 110: 126 <= 140 left
    with pytest.raises(BudgetExceeded, match="only 30 of the --max-llm-tokens budget of 250"):
        llm.complete(req)  # used 220: 126 > 30 left
    assert len(fake.message_requests()) == 2
    assert llm.usage_totals()["total_tokens"] == 220

    # A batch that does not fit is refused whole: nothing is sent.
    llm2 = _llm(fake, max_tokens=100, max_llm_tokens=300)
    with pytest.raises(BudgetExceeded, match="next 3 LLM request"):
        llm2.complete_many([req, req, req])
    assert len(fake.message_requests()) == 2


def test_missing_key_says_what_to_do(monkeypatch):
    monkeypatch.delenv("ANTHROPIC_API_KEY", raising=False)
    with pytest.raises(PermanentLLMError, match="set ANTHROPIC_API_KEY.*--llm offline"):
        AnthropicLLM()


def test_make_llm_and_default_spec(fake, monkeypatch, tmp_path):
    monkeypatch.setenv("LESR_MODEL", "claude-haiku-4-5")
    llm = make_llm(
        "anthropic",
        api_key="test-key",
        base_url=fake.url,
        seed=3,  # an offline option: ignored here
        temperature=None,
        transcript=tmp_path / "t.jsonl",
    )
    assert isinstance(llm, AnthropicLLM) and isinstance(llm, LLM)
    assert llm.model == "claude-haiku-4-5"
    assert llm.complete(_req("hi")).text == "echo: hi"
    with pytest.raises(ValueError, match="unknown LLM option"):
        make_llm("anthropic", api_key="k", temprature=1.0)
    with pytest.raises(ValueError, match="unknown --llm 'gpt'"):
        make_llm("gpt")
    monkeypatch.setenv("ANTHROPIC_API_KEY", "k")
    assert default_llm_spec() == "anthropic"
    monkeypatch.delenv("ANTHROPIC_API_KEY")
    assert default_llm_spec() == "offline"


def test_option_list_matches_the_backends():
    import inspect

    from lesr_torchrl.llm import _OPTIONS
    from lesr_torchrl.llm.offline import OfflineProposer
    from lesr_torchrl.llm.openai_llm import OpenAILLM

    def kw(cls):
        return {
            n
            for n, p in inspect.signature(cls.__init__).parameters.items()
            if p.kind == p.KEYWORD_ONLY and n != "transcript"
        }

    union = kw(AnthropicLLM) | kw(OfflineProposer) | kw(OpenAILLM)
    assert set(_OPTIONS) - {"resume"} == union


def test_openai_without_sdk_says_how_to_install(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "openai", None)  # as if it were not installed
    with pytest.raises(PermanentLLMError, match="pip install openai"):
        make_llm("openai", model="m")

"""Transcripts, replay and replay-then-live (resume)."""

from __future__ import annotations

import itertools
import json
import threading

import pytest
from fake_anthropic import FakeAnthropic, Reply

from lesr_torchrl.llm import LLM, PermanentLLMError, Request, make_llm
from lesr_torchrl.llm.anthropic_llm import AnthropicLLM
from lesr_torchrl.llm.offline import OfflineProposer
from lesr_torchrl.llm.replay import ReplayLLM, ReplayThenLive, TranscriptMiss
from lesr_torchrl.llm.transcript import TranscriptWriter, read_transcript, request_hash

__all__: list[str] = []

pytestmark = pytest.mark.timeout(60)


def _req(text, system="sys", **meta):
    return Request(messages=({"role": "user", "content": text},), system=system, meta=meta)


def _offline_requests():
    """Two iterations of K=3 for two tasks: identical prompts, different samples."""
    reqs = []
    for task_id, it in itertools.product(("Swimmer-v5", "FetchPush"), (0, 1)):
        prompt = f"Task {task_id}, iteration {it}: write revise_state and intrinsic_reward."
        reqs += [_req(prompt, task_id=task_id, iteration=it, sample=k) for k in range(3)]
    return reqs


def test_record_then_replay_is_byte_identical_offline(tmp_path):
    path = tmp_path / "llm_transcript.jsonl"
    reqs = _offline_requests()
    recorded = OfflineProposer(seed=7, transcript=path).complete_many(reqs)
    assert len({c.text for c in recorded}) == len(reqs)  # the samples differ

    replayed = make_llm(f"replay:{path}").complete_many(reqs)
    assert [c.text.encode() for c in replayed] == [c.text.encode() for c in recorded]
    assert all(c.replayed for c in replayed)
    # One at a time, in the same order, gives the same answers too.
    one_by_one = ReplayLLM(path)
    assert [one_by_one.complete(r).text for r in reqs] == [c.text for c in recorded]


def test_identical_requests_recorded_out_of_order_replay_in_order(tmp_path):
    # Four identical requests answered concurrently: the first to arrive waits
    # longest, so the transcript's file order differs from the request order.
    counter = itertools.count()
    lock = threading.Lock()

    def responder(body):
        with lock:
            n = next(counter)
        return Reply(text=f"answer #{n} \u00e9\u4e2d\n```python\nx = 1\n```", delay=0.6 - 0.15 * n)

    path = tmp_path / "llm_transcript.jsonl"
    with FakeAnthropic(responder) as fake:
        llm = AnthropicLLM(
            api_key="test-key", base_url=fake.url, transcript=path, max_concurrency=4
        )
        recorded = [c.text for c in llm.complete_many([_req("same")] * 4)]
    lines = read_transcript(path)
    if [r["response"] for r in lines] == recorded:
        # The threads reached the server in exactly the reverse of the request order,
        # so completion order came out as request order: put the file out of order by
        # hand (the invariant under test is that replay does not rely on file order).
        text = path.read_text(encoding="utf-8")
        path.write_text("".join(reversed(text.splitlines(keepends=True))), encoding="utf-8")
        lines = read_transcript(path)
    assert [r["response"] for r in lines] != recorded  # written in completion order
    assert sorted(r["occurrence"] for r in lines) == [0, 1, 2, 3]

    replayed = [c.text for c in ReplayLLM(path).complete_many([_req("same")] * 4)]
    assert replayed == recorded
    assert [t.encode("utf-8") for t in replayed] == [t.encode("utf-8") for t in recorded]


def test_changed_request_names_the_first_difference(tmp_path):
    path = tmp_path / "llm_transcript.jsonl"
    prompt = "The state has 8 dims. " + "x" * 500 + " Lipschitz constant of dim 3 is 0.25."
    OfflineProposer(transcript=path).complete(_req(prompt, task_id="Swimmer-v5"))
    OfflineProposer(transcript=path).complete(_req("something else", task_id="Swimmer-v5"))

    changed = prompt.replace("0.25", "0.75")
    at = prompt.index("0.25") + 2  # "0." is shared
    with pytest.raises(TranscriptMiss) as err:
        ReplayLLM(path).complete(_req(changed))
    msg = str(err.value)
    assert isinstance(err.value, PermanentLLMError)
    assert "closest recorded request (line 1)" in msg
    assert f"message 0 (user) differs at char {at}" in msg
    # Ten characters of context before the difference, up to 40 in all.
    assert "recorded '...im 3 is 0.25.' vs requested '...im 3 is 0.75.'" in msg

    with pytest.raises(TranscriptMiss, match="the system prompt differs at char 0"):
        ReplayLLM(path).complete(_req(prompt, system="other"))
    longer = Request(
        messages=(
            {"role": "user", "content": prompt},
            {"role": "assistant", "content": "ok"},
        ),
        system="sys",
    )
    with pytest.raises(
        TranscriptMiss, match="the request has 2 messages but the recorded one has 1"
    ):
        ReplayLLM(path).complete(longer)


def test_asking_more_often_than_recorded_says_so(tmp_path):
    path = tmp_path / "llm_transcript.jsonl"
    OfflineProposer(transcript=path).complete_many(
        [_req("p", task_id="Hopper-v5", sample=k) for k in range(2)]
    )
    replay = ReplayLLM(path)
    replay.complete_many([_req("p"), _req("p")])
    with pytest.raises(TranscriptMiss, match="holds 2 answer.*all were served already"):
        replay.complete(_req("p"))


def test_replay_appends_to_a_new_transcript_not_to_its_source(tmp_path):
    src, dst = tmp_path / "old.jsonl", tmp_path / "new.jsonl"
    OfflineProposer(transcript=src).complete(_req("p", task_id="Hopper-v5"))
    ReplayLLM(src, transcript=dst).complete(_req("p"))
    ReplayLLM(src, transcript=src).complete(_req("p"))
    assert len(read_transcript(src)) == 1
    (copied,) = read_transcript(dst)
    assert copied["response"] == read_transcript(src)[0]["response"]


def test_resume_never_pays_twice(tmp_path):
    path = tmp_path / "llm_transcript.jsonl"
    reqs = [_req(f"candidate {k}") for k in range(4)] + [_req("candidate 0")]
    with FakeAnthropic() as fake:

        def live():
            return AnthropicLLM(api_key="test-key", base_url=fake.url, transcript=path)

        # The first run is interrupted after two answers.
        first = live().complete_many(reqs[:2])
        assert len(fake.message_requests()) == 2

        resumed = ReplayThenLive(path, live())
        out = resumed.complete_many(reqs)
        assert [c.text for c in out[:2]] == [c.text for c in first]
        assert [c.replayed for c in out] == [True, True, False, False, False]
        assert len(fake.message_requests()) == 5  # only the three new ones were sent
        totals = resumed.usage_totals()
        assert totals["requests"] == 5 and totals["replayed_requests"] == 2

        # A second resume of the finished run sends nothing.
        again = ReplayThenLive(path, live()).complete_many(reqs)
        assert [c.text for c in again] == [c.text for c in out]
        assert len(fake.message_requests()) == 5
    assert len(read_transcript(path)) == 5


def test_resume_with_other_model_asks_again(tmp_path):
    path = tmp_path / "llm_transcript.jsonl"
    with FakeAnthropic() as fake:
        AnthropicLLM(api_key="k", base_url=fake.url, transcript=path, model="claude-a").complete(
            _req("p")
        )
        other = AnthropicLLM(api_key="k", base_url=fake.url, transcript=path, model="claude-b")
        assert not ReplayThenLive(path, other).complete(_req("p")).replayed
        assert len(fake.message_requests()) == 2


def test_make_llm_resume_wraps_when_the_transcript_exists(tmp_path):
    path = tmp_path / "llm_transcript.jsonl"
    assert isinstance(make_llm("offline", transcript=path, resume=True), OfflineProposer)
    make_llm("offline", transcript=path).complete(_req("p", task_id="Hopper-v5"))
    resumed = make_llm("offline", transcript=path, resume=True)
    assert isinstance(resumed, ReplayThenLive) and isinstance(resumed, LLM)
    assert isinstance(make_llm(f"replay:{path}"), LLM)
    assert resumed.complete(_req("p", task_id="Hopper-v5")).replayed


def test_resume_budget_counts_the_recorded_tokens(tmp_path):
    path = tmp_path / "llm_transcript.jsonl"
    with FakeAnthropic(
        lambda b: Reply(text="a", usage={"input_tokens": 400, "output_tokens": 500})
    ) as fake:
        AnthropicLLM(api_key="k", base_url=fake.url, transcript=path, max_tokens=100).complete(
            _req("one")
        )
        live = AnthropicLLM(
            api_key="k", base_url=fake.url, transcript=path, max_tokens=100, max_llm_tokens=1000
        )
        resumed = ReplayThenLive(path, live)
        assert resumed.recorded_tokens == 900
        assert resumed.complete(_req("one")).replayed  # free
        with pytest.raises(Exception, match="only 100 of the --max-llm-tokens budget of 1000"):
            resumed.complete(_req("two"))
        assert len(fake.message_requests()) == 1


def test_transcript_lines_are_complete_and_thread_safe(tmp_path):
    path = tmp_path / "t.jsonl"
    writer = TranscriptWriter(path)
    threads = [
        threading.Thread(
            target=writer.append, args=({"event": "completion", "response": "r" * 10000, "i": i},)
        )
        for i in range(16)
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    lines = path.read_text().splitlines()
    assert sorted(json.loads(line)["i"] for line in lines) == list(range(16))


def test_torn_last_line_is_skipped_and_the_next_record_is_clean(tmp_path, caplog):
    path = tmp_path / "llm_transcript.jsonl"
    OfflineProposer(transcript=path).complete(_req("p", task_id="Hopper-v5"))
    with open(path, "a") as f:
        f.write('{"event": "completion", "respo')  # killed mid-write
    assert len(read_transcript(path)) == 1
    assert "torn line 2" in caplog.text
    OfflineProposer(transcript=path).complete(_req("q", task_id="Hopper-v5"))
    assert [r["messages"][0]["content"] for r in read_transcript(path)] == ["p", "q"]


def test_request_hash_is_canonical():
    a = Request(messages=({"role": "user", "content": "x"},), system="s", meta={"sample": 1})
    b = Request(messages=({"content": "x", "role": "user"},), system="s", meta={"sample": 9})
    assert request_hash(a, model="m", params={"max_tokens": 5}) == request_hash(
        b, model="m", params={"max_tokens": 5, "temperature": None}
    )
    assert request_hash(a, model="m", params={}) != request_hash(a, model="n", params={})
    # The documented recipe: sha256 of the canonical JSON.
    import hashlib

    canon = json.dumps(
        {"messages": [{"content": "x", "role": "user"}], "model": "m", "params": {}, "system": "s"},
        sort_keys=True,
        separators=(",", ":"),
    )
    assert request_hash(a, model="m", params={}) == hashlib.sha256(canon.encode()).hexdigest()


def test_missing_replay_file_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="no transcript at"):
        make_llm(f"replay:{tmp_path / 'nope.jsonl'}")

"""A whole smoke search driven through the real Anthropic SDK against a fake server:
retries with the rejection reason, the analysis prompt, the next iteration's prompt."""

from __future__ import annotations

import itertools
import json
import threading
from pathlib import Path

import pytest
from fake_anthropic import FakeAnthropic

from lesr_torchrl.llm.offline import OfflineProposer
from lesr_torchrl.prompts import format_value
from lesr_torchrl.results import CandidateResult
from lesr_torchrl.search import SearchConfig, run_search
from lesr_torchrl.tasks import get_task

__all__: list[str] = []

SUGGESTION = "SUGGESTION-7f3a: keep the forward velocity feature, drop the squared rotor speeds."


def _text(message: dict) -> str:
    content = message.get("content", "")
    if isinstance(content, list):
        return "".join(b.get("text", "") for b in content if isinstance(b, dict))
    return str(content)


class _Writer:
    """Answers like an LLM would: valid code, one answer without any, an analysis."""

    def __init__(self) -> None:
        self.task = get_task("Hopper-v5")
        self.writer = OfflineProposer(seed=3)
        self.counter = itertools.count()
        self.lock = threading.Lock()
        self.refused_once = False

    def __call__(self, body: dict) -> str:
        last = _text(body["messages"][-1])
        if last.startswith("We have successfully trained"):
            return f"Analysis step by step.\n\n{SUGGESTION}"
        with self.lock:
            n = next(self.counter)
            if not self.refused_once:
                self.refused_once = True
                return "Here is my idea, described in words only."
        return self.writer.propose(self.task, iteration=n // 2, sample=n)


def _smoke_config(url: str, out: Path) -> SearchConfig:
    """A two-by-two Hopper search against the fake API at ``url``."""
    return SearchConfig(
        task="Hopper-v5",
        llm="anthropic",
        llm_options={"base_url": url, "model": "claude-test", "max_retries": 0},
        samples=2,
        iterations=2,
        n_small=150,
        n_final=150,
        seeds=(0,),
        # In-process training: these tests are about the LLM side, and it saves the
        # workers' start-up (the local and Ray executors have their own tests).
        executor="inline",
        train_overrides={"random_steps": 100, "eval_every": 75, "eval_episodes": 1},
        out=str(out),
    )


def test_fake_anthropic_drives_a_smoke_search(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    monkeypatch.setenv("ANTHROPIC_API_KEY", "test-key")
    with FakeAnthropic(_Writer()) as fake:
        config = _smoke_config(fake.url, tmp_path / "run")
        run_dir = run_search(config)
        requests = [r.body for r in fake.message_requests()]
    assert "test-key" not in (run_dir / "config.json").read_text()
    # 2 + 1 retry in iteration 0, 1 analysis, 2 in iteration 1.
    assert len(requests) == 6
    transcript = (run_dir / "llm_transcript.jsonl").read_text().splitlines()
    assert len(transcript) == 6 and all(json.loads(t)["model"] == "claude-test" for t in transcript)

    # The rejected answer was answered in the same dialogue with its reason.
    refused = [
        c
        for c in (run_dir / "iter_0").glob("cand_*")
        if json.loads((c / "check.json").read_text())["attempts"] == 2
    ]
    assert len(refused) == 1
    check = json.loads((refused[0] / "check.json").read_text())
    assert check["accepted"] and len(check["reasons"]) == 1
    retry = next(r for r in requests if len(r["messages"]) == 3)
    assert retry["messages"][1]["content"] == "Here is my idea, described in words only."
    assert check["reasons"][0].splitlines()[0] in _text(retry["messages"][2])

    # The analysis prompt carries every candidate's score and Lipschitz constants.
    analysis = [r for r in requests if _text(r["messages"][-1]).startswith("We have successfully")]
    assert len(analysis) == 1
    prompt = _text(analysis[0]["messages"][-1])
    for k in range(2):
        d = run_dir / "iter_0" / f"cand_{k}"
        result = CandidateResult.from_json((d / "result.json").read_text())
        assert result.status == "ok" and len(result.lipschitz) > 11
        assert format_value(result.score) in prompt
        for value in result.lipschitz:
            assert format_value(value) in prompt
        assert (d / "code.py").read_text().strip() in prompt

    # The next iteration's prompt holds the history: codes and the suggestion.
    later = [
        r for r in requests if len(r["messages"]) == 1 and SUGGESTION in _text(r["messages"][0])
    ]
    assert len(later) == 2
    for k in range(2):
        code = (run_dir / "iter_0" / f"cand_{k}" / "code.py").read_text().strip()
        assert code in _text(later[0]["messages"][0])
    feedback = (run_dir / "iter_0" / "feedback.md").read_text()
    assert SUGGESTION in feedback and prompt.strip()[:200] in feedback

    report = (run_dir / "report.md").read_text()
    assert "No LLM was used" not in report and "`anthropic`" in report
    assert json.loads((run_dir / "final" / "summary.json").read_text())["best"]["statuses"] == [
        "ok"
    ]


@pytest.mark.slow  # about as long as a whole smoke run; the driver-kill test covers resume
def test_llm_outage_then_resume(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    from fake_anthropic import Reply

    from lesr_torchrl.llm.base import LLMError
    from lesr_torchrl.search import resume

    monkeypatch.setenv("ANTHROPIC_API_KEY", "test-key")
    writer = _Writer()
    writer.refused_once = True  # every proposal valid here
    state = {"down": True}

    def responder(body: dict):
        if state["down"] and _text(body["messages"][-1]).startswith("We have successfully"):
            return Reply(status=500, message="simulated outage")
        return writer(body)

    with FakeAnthropic(responder) as fake:
        config = _smoke_config(fake.url, tmp_path / "run")
        with pytest.raises(LLMError) as err:
            run_search(config)
        assert any("lesr run --resume" in note for note in err.value.__notes__)
        run_dir = tmp_path / "run"
        assert len(fake.message_requests()) == 3  # 2 proposals, the failed analysis
        state["down"] = False
        resume(run_dir)
        bodies = [r.body for r in fake.message_requests()]
    # The resumed session asked only what was not answered: the analysis, then 2.
    assert len(bodies) == 3 + 3
    assert _text(bodies[3]["messages"][-1]).startswith("We have successfully")
    events = [json.loads(line) for line in (run_dir / "events.jsonl").read_text().splitlines()]
    starts = [e["key"] for e in events if e["event"] == "train_start"]
    assert starts.count("iter_0/cand_0") == 1 and starts.count("iter_0/cand_1") == 1
    assert len(starts) == len(set(starts)) == 6  # 4 candidates, best and baseline
    transcript = (run_dir / "llm_transcript.jsonl").read_text().splitlines()
    assert len([t for t in transcript if json.loads(t).get("event") == "completion"]) == 5
    assert json.loads((run_dir / "final" / "summary.json").read_text())["best"]["statuses"] == [
        "ok"
    ]

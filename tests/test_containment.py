"""Candidate code contained at run time: the per-call watchdog, the memory limit, the
run-time bounds, crashes in child processes, through ``train``, ``lesr train`` and a
search driven by an LLM (a fake Messages API) serving bad pairs beside a sound one.

The pairs in ``tests/pairs/`` pass the checker and break only on states reached in
training (see its README)."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np
import pytest

from lesr_torchrl.executors import LocalExecutor, TaskFailure
from lesr_torchrl.results import CandidateResult
from lesr_torchrl.train import TrainConfig, train
from lesr_torchrl.transforms import CandidateFunctionError, CandidateTimeoutError
from lesr_torchrl.transforms._functions import FunctionCaller
from lesr_torchrl.watchdog import (
    CallTimeout,
    MemoryLimitExceeded,
    call_with_limit,
    current_rss_mb,
    memory_limit,
)

__all__: list[str] = []

PAIRS = Path(__file__).parent / "pairs"
SWIMMER = "Swimmer-v5"


def _pair(name: str) -> str:
    return (PAIRS / f"{name}.py").read_text()


def _cfg(**kw) -> TrainConfig:
    base = dict(
        steps=600,
        random_steps=500,
        eval_every=300,
        eval_episodes=1,
        hidden=(16,),
        batch_size=32,
        logger="none",
    )
    base.update(kw)
    return TrainConfig(**base)


# ----------------------------------------------------------------- the watchdog


def _spin():
    while True:
        pass


def _spin_catching():
    while True:
        try:
            while True:
                pass
        except Exception:  # what candidate code may write; the watchdog is not an Exception
            pass


@pytest.mark.parametrize("fn", [_spin, _spin_catching])
def test_watchdog_stops_a_python_loop_within_its_limit(fn):
    start = time.monotonic()
    with pytest.raises(CallTimeout):
        call_with_limit(fn, 0.2)
    assert 0.2 <= time.monotonic() - start < 1.5


def test_watchdog_never_fires_on_calls_within_their_limit():
    for _ in range(20_000):
        assert call_with_limit(abs, 0.5, -2) == 2
    time.sleep(0.2)  # nothing pending fires later either
    assert sum(range(10)) == 45


def test_memory_limit_raises_in_the_thread_that_set_it():
    held = []
    with pytest.raises(MemoryLimitExceeded):
        with memory_limit(current_rss_mb() + 150) as guard:
            for _ in range(100):
                held.append(np.ones(1_000_000))
                time.sleep(0.01)
    assert guard.details["rss_mb"] > guard.details["limit_mb"]
    with memory_limit(None) as none:
        held.append(np.ones(10))
    assert none.details == {}


# --------------------------------------------------------------- run-time bounds


def test_reward_beyond_the_bound_is_clamped_and_counted():
    f = FunctionCaller(lambda u: u[0], "intrinsic_reward", batched=False, out_dim=None, bound=100.0)
    out = f(np.array([[5.0], [1e6], [-1e9], [np.nan], [np.inf]]))
    assert out.tolist() == [5.0, 100.0, -100.0, 0.0, 0.0]
    assert int(f.clamped[0]) == 2 and int(f.counts[0]) == 2
    assert f.states == 5 and f.bad_fraction() == pytest.approx(0.8)


def test_feature_finite_in_float64_but_not_in_float32_is_counted():
    f = FunctionCaller(
        lambda s: np.concatenate([s, [1e39, 2.0]]), "revise_state", batched=False, out_dim=4
    )
    out = f(np.ones(2))
    assert out.tolist() == [1.0, 1.0, 0.0, 2.0]
    assert f.counts.tolist() == [0, 0, 1, 0] and f.bad_fraction() == 1.0
    assert np.isfinite(out.astype(np.float32)).all()


@pytest.mark.parametrize(
    "value, word",
    [
        (np.array(["1.0", "2.0"]), "non-real"),
        (np.array([1 + 2j, 0j]), "non-real"),
        ("3", "non-real"),
    ],
)
def test_outputs_are_not_cast_silently(value, word):
    f = FunctionCaller(lambda s: value, "revise_state", batched=False, out_dim=2)
    with pytest.raises(CandidateFunctionError, match=word):
        f(np.ones(2))


def test_function_caller_times_out_naming_the_function_and_state():
    f = FunctionCaller(
        lambda s: _spin(), "intrinsic_reward", batched=False, out_dim=None, call_limit_s=0.2
    )
    with pytest.raises(CandidateTimeoutError) as info:
        f(np.array([0.25, 7.0]))
    assert info.value.function == "intrinsic_reward" and "0.25" in str(info.value)


def test_every_train_config_field_is_validated():
    from dataclasses import fields

    from lesr_torchrl.train_config import _FIELD_RULES

    assert {f.name for f in fields(TrainConfig)} == set(_FIELD_RULES)
    for bad in (
        {"steps": 0},
        {"steps": -5},
        {"eval_every": "abc"},
        {"seed": -1},
        {"hidden": (64, 0)},
        {"lr": True},
        {"algo": "dqn"},
        {"max_bad_fraction": float("nan")},
    ):
        with pytest.raises(ValueError, match=next(iter(bad))):
            TrainConfig(**bad)
    assert TrainConfig(hidden=[8, 8]).hidden == (8, 8)


# --------------------------------------------------------- train(), in-process


def test_train_stops_a_hanging_pair_with_status_timeout():
    start = time.monotonic()
    r = train(SWIMMER, _pair("hang"), _cfg())
    assert r.status == "timeout"
    # The default limit is max(1 s, 1000x the slowest checked call): 1 s on an idle
    # machine, more where the checker's own calls were slowed by load.
    limit = r.episode_stats["bounds"]["call_limit_s"]
    assert 1.0 <= limit < 10.0
    assert f"revise_state ran past its per-call limit of {limit:g} s on state" in r.error
    assert 0 < r.steps < 600 and time.monotonic() - start < 60


def test_train_stops_a_pair_whose_reward_leaves_the_bound_with_status_invalid():
    r = train(SWIMMER, _pair("big"), _cfg(steps=1200, random_steps=1100, eval_every=600))
    assert r.status == "invalid" and "intrinsic_reward" in r.error and "100" in r.error
    assert r.nonfinite_counts["intrinsic_reward_clamped"] > 10
    # Below the threshold the run goes on, every clamped value counted.
    ok = train(SWIMMER, _pair("big"), _cfg(max_bad_fraction=1.0))
    assert ok.status == "ok" and ok.nonfinite_counts["intrinsic_reward_clamped"] > 0
    bounds = ok.episode_stats["bounds"]
    assert bounds["reward_bound"] == 100.0 and 0 < bounds["bad_fraction"]["intrinsic_reward"] < 1


def test_train_keeps_the_sound_pair_unbounded():
    r = train(SWIMMER, _pair("sound"), _cfg())
    assert r.status == "ok" and r.nonfinite_counts == {"loss": 0}
    assert r.episode_stats["bounds"]["bad_fraction"] == {
        "revise_state": 0.0,
        "intrinsic_reward": 0.0,
    }


# --------------------------------------------------------------- lesr train CLI


def _lesr_train(tmp_path: Path, pair: str, *extra: str) -> tuple[int, dict, str]:
    import subprocess
    import sys

    out = tmp_path / pair
    proc = subprocess.run(
        [sys.executable, "-m", "lesr_torchrl.cli", "train", "--task", SWIMMER, "--code",
         str(PAIRS / f"{pair}.py"), "--steps", "600", "--random-steps", "500", "--eval-every",
         "300", "--eval-episodes", "1", "--hidden", "16", "--batch-size", "32",
         "--out", str(out), "--no-progress", *extra],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    record = json.loads((out / "seed_0" / "result.json").read_text())
    return proc.returncode, record, proc.stdout + proc.stderr


@pytest.mark.parametrize(
    "pair, status, words",
    [
        ("hang", "timeout", "revise_state ran past its per-call limit"),
        ("segv", "failed", "SIGSEGV"),
        ("markup", "failed", "[/bold] closing tag [red]that was never opened"),
        ("memory", "failed", "memory:"),
    ],
)
def test_lesr_train_contains_each_failure_in_one_line(tmp_path, pair, status, words):
    rc, record, output = _lesr_train(tmp_path, pair, "--worker-memory-mb", "1500")
    assert rc == 1 and record["status"] == status and words in record["error"]
    assert "Traceback" not in output
    lines = [line for line in output.splitlines() if line.startswith("seed 0:")]
    assert len(lines) == 1 and words in lines[0]


def test_lesr_train_validates_before_writing(tmp_path, capsys):
    from lesr_torchrl.cli import main

    for argv, words in (
        (["--steps", "-5"], "--steps -5: must be >= 1"),
        (["--steps", "0"], "--steps 0: must be >= 1"),
        (["--seeds", "-1"], "--seeds -1: must be >= 0"),
        (["--seeds", "1", "1"], "repeated"),
        (["--eval-every", "-1"], "--eval-every -1"),
        (["--workers", "0"], "--workers 0"),
    ):
        out = tmp_path / "never"
        rc = main(["train", "--task", SWIMMER, "--out", str(out), *argv])
        err = capsys.readouterr().err
        assert rc == 2 and words in err and "Traceback" not in err, (argv, err)
        assert not out.exists()


# ------------------------------------------------------------------ executors


def _silent(seconds: float, progress=None) -> str:
    time.sleep(seconds)
    return "done"


def _hog(progress=None) -> int:
    held = [np.ones(25_000_000) for _ in range(4)]  # 800 MB
    time.sleep(5)
    return len(held)


def test_local_executor_kills_a_silent_worker_as_hung():
    out = dict(LocalExecutor(2, heartbeat_s=1.0).map(_silent, [{"seconds": 30}, {"seconds": 0}]))
    assert isinstance(out[0], TaskFailure) and out[0].kind == "hung"
    assert "no progress for 1 s" in out[0].error and out[1] == "done"


def test_local_executor_kills_a_worker_past_its_memory_limit():
    ((index, failure),) = LocalExecutor(1, memory_mb=500).map(_hog, [{}])
    assert failure.kind == "memory" and "past its limit of 500 MiB" in failure.error


def test_local_executor_applies_a_timeout_per_call():
    out = dict(
        LocalExecutor(2).map(_silent, [{"seconds": 20}, {"seconds": 0.1}], timeouts=[1.0, None])
    )
    assert out[0].kind == "timeout" and "1 s" in out[0].error and out[1] == "done"


# ------------------------------------------------------------------ the search


def test_search_on_defaults_records_each_bad_pair_and_trains_the_sound_one(tmp_path, monkeypatch):
    from fake_anthropic import FakeAnthropic

    from lesr_torchrl.results import CandidateResult
    from lesr_torchrl.search import SearchConfig, run_search

    answers = {name: f"Here it is.\n\n```python\n{_pair(name)}```\n" for name in
               ("hang", "segv", "markup", "memory", "sound")}  # fmt: skip
    order = iter(["hang", "segv", "markup", "memory", "sound"])

    def responder(body: dict) -> str:
        return answers[next(order, "sound")]

    monkeypatch.setenv("ANTHROPIC_API_KEY", "test-key")
    with FakeAnthropic(responder) as fake:
        config = SearchConfig(
            task=SWIMMER,
            samples=5,
            iterations=1,
            n_small=600,
            n_final=150,
            seeds=(0,),
            llm="anthropic",
            llm_options={"base_url": fake.url, "model": "claude-test", "max_retries": 0},
            max_workers=2,
            worker_memory_mb=1500,  # the default (8192) would take 8 GB per worker here
            out=str(tmp_path / "run"),
            train_overrides={"random_steps": 500, "eval_every": 300, "eval_episodes": 1},
        )
        run_dir = run_search(config)
    statuses = {}
    for k in range(5):
        d = run_dir / "iter_0" / f"cand_{k}"
        response = (d / "response.md").read_text()
        name = next(n for n in answers if _pair(n) in response)
        statuses[name] = CandidateResult.from_json((d / "result.json").read_text())
    assert statuses["sound"].status == "ok" and statuses["sound"].steps == 600
    assert statuses["hang"].status == "timeout" and "per-call limit" in statuses["hang"].error
    assert statuses["segv"].status == "failed", statuses["segv"].error
    assert "SIGSEGV" in statuses["segv"].error
    assert statuses["markup"].status == "failed" and "[/bold]" in statuses["markup"].error
    assert statuses["memory"].status == "failed" and "memory" in statuses["memory"].error
    best = json.loads((run_dir / "best" / "summary.json").read_text())
    best_dir = run_dir / "iter_0" / f"cand_{best['sample']}"
    assert best["found"] and _pair("sound") in (best_dir / "response.md").read_text()
    summary = json.loads((run_dir / "final" / "summary.json").read_text())
    assert summary["best"]["statuses"] == ["ok"] and summary["baseline"]["statuses"] == ["ok"]


class _DiesAfterTwoEvals:
    """An executor whose worker reports two evaluations and then dies (SIGSEGV)."""

    def map(self, fn, kwargs, *, on_progress=None, timeouts=None, retries=0):
        for index, _ in enumerate(kwargs):
            on_progress(index, {"eval": [600, 3.0]})
            on_progress(index, {"eval": [900, 5.0]})
            yield index, TaskFailure("died", "killed by signal 11 (SIGSEGV)", -11)


def test_search_keeps_the_curve_of_a_worker_that_died(tmp_path):
    from lesr_torchrl import rundir
    from lesr_torchrl.jobs import TrainJob
    from lesr_torchrl.search import SearchConfig
    from lesr_torchrl.search.loop import _Search
    from lesr_torchrl.search.progress import ProgressView

    search = _Search.__new__(_Search)
    search.config = SearchConfig(task=SWIMMER)
    search.run_dir = tmp_path
    search.executor = _DiesAfterTwoEvals()
    d = rundir.candidate_dir(tmp_path, 0, 0)
    # a continued rung: its curve so far is kept in front of what the worker reported
    rundir.write_result(d, CandidateResult(SWIMMER, "td3", 0, steps=300, eval_curve=[(300, 1.0)]))
    ckpt = d / "checkpoint.pt"
    ckpt.write_bytes(b"")
    config = {"seed": 0, "algo": "td3", "score_last": 2}
    job = TrainJob(SWIMMER, config=config, stop_at=900, checkpoint=str(ckpt))
    with ProgressView(None) as view:
        search._run_jobs({"iter_0/cand_0": (d, job)}, view)
    r = rundir.read_result(d)
    assert r.status == "failed" and "SIGSEGV" in r.error
    assert r.eval_curve == [(300, 1.0), (600, 3.0), (900, 5.0)]
    assert r.score == 4.0 and r.steps == 900
    ends = [e for e in map(json.loads, (tmp_path / "events.jsonl").read_text().splitlines())]
    assert [e["event"] for e in ends] == ["train_start", "train_end"]
    assert ends[1]["status"] == "failed"


def test_training_limit_defaults_from_the_budget():
    from lesr_torchrl.search import LIMIT_FLOOR_S, training_limit_s

    assert training_limit_s(150, None) == LIMIT_FLOOR_S
    assert training_limit_s(800_000, None) == pytest.approx(5 * 800_000 / 130)
    assert training_limit_s(10, 0) is None and training_limit_s(10, 42.0) == 42.0


# ---------------------------------------------------------- no dead ends (CLI)


@pytest.mark.parametrize(
    "argv, env, words",
    [
        (["--llm", "anthropic"], {"ANTHROPIC_API_KEY": ""}, "no Anthropic API key"),
        (["--llm", "replay:/no/such/transcript.jsonl"], {}, "no transcript at"),
        (["--llm", "bogus"], {}, "unknown --llm 'bogus'"),
        (["--train-set", "eval_every=abc"], {}, "--train-set eval_every='abc': must be an integer"),
        (["--train-set", "evl_every=5"], {}, "did you mean eval_every"),
        (["--train-set", "steps=5"], {}, "the search sets it"),
        (["--train-set", "novalue"], {}, "must be KEY=VALUE"),
        (["--workers", "0"], {}, "max_workers"),
    ],
)
def test_lesr_run_refuses_bad_input_before_writing_anything(
    tmp_path, monkeypatch, capsys, argv, env, words
):
    from lesr_torchrl.cli import main

    for key, value in env.items():
        monkeypatch.setenv(key, value)
    out = tmp_path / "run"
    rc = main(["run", "--task", SWIMMER, "--preset", "smoke", "--out", str(out), *argv])
    err = capsys.readouterr().err
    assert rc == 2 and words in err and "Traceback" not in err, err
    assert not out.exists()


def test_resume_refuses_a_directory_that_is_not_a_run(tmp_path, capsys):
    from lesr_torchrl.cli import main

    (tmp_path / "config.json").write_text("{}")
    assert main(["run", "--resume", str(tmp_path)]) == 2
    assert "is not a run's config" in capsys.readouterr().err
    (tmp_path / "config.json").write_text("{not json")
    assert main(["run", "--resume", str(tmp_path)]) == 2
    assert "not valid JSON" in capsys.readouterr().err
    assert main(["run", "--resume", str(tmp_path), "--samples", "3"]) == 2
    assert "--samples cannot change it" in capsys.readouterr().err
    assert sorted(os.listdir(tmp_path)) == ["config.json"]


@pytest.mark.slow  # 31 s here
def test_resume_may_change_the_backend_and_replays_what_was_answered(tmp_path, monkeypatch):
    """A run answered by a (fake) Anthropic API, its second iteration lost, resumed with
    --llm offline: the recorded answers are replayed (matched on their prompts), the
    change of backend is in events.jsonl."""
    import shutil

    from fake_anthropic import FakeAnthropic

    from lesr_torchrl.llm.offline import OfflineProposer
    from lesr_torchrl.search import SearchConfig, resume, run_search
    from lesr_torchrl.tasks import get_task

    writer = OfflineProposer(seed=0)
    task = get_task(SWIMMER)
    served = iter(range(100))

    def responder(body: dict) -> str:
        text = writer.propose(task, iteration=0, sample=next(served))
        return text.replace("def revise_state", "SERVED_BY_FAKE_API = 1.0\n\n\ndef revise_state", 1)

    monkeypatch.setenv("ANTHROPIC_API_KEY", "test-key")
    out = tmp_path / "run"
    with FakeAnthropic(responder) as fake:
        config = SearchConfig.from_preset(
            "smoke",
            task=SWIMMER,
            llm="anthropic",
            llm_options={"base_url": fake.url, "model": "claude-test", "max_retries": 0},
            out=str(out),
        )
        run_search(config)
    first = (out / "iter_1" / "cand_0" / "code.py").read_text()
    assert "SERVED_BY_FAKE_API" in first
    shutil.rmtree(out / "iter_1")
    shutil.rmtree(out / "final")
    resume(out, llm="offline")
    assert (out / "iter_1" / "cand_0" / "code.py").read_text() == first
    events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    changed = [e for e in events if e["event"] == "llm_changed"]
    assert changed and changed[0]["from"] == "anthropic" and changed[0]["to"] == "offline"
    assert (out / "final" / "summary.json").exists()


def test_connection_failures_end_within_their_time_cap(tmp_path, monkeypatch):
    import socket

    from lesr_torchrl.llm import make_llm
    from lesr_torchrl.llm.base import LLMError, Request

    with socket.socket() as sock:  # a port nothing listens on
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    llm = make_llm(
        "anthropic",
        api_key="test",
        base_url=f"http://127.0.0.1:{port}",
        connect_retry_s=2.0,
        retry_base_s=0.2,
    )
    start = time.monotonic()
    with pytest.raises(LLMError) as info:
        llm.complete(Request(messages=({"role": "user", "content": "hi"},)))
    assert time.monotonic() - start < 6
    message = str(info.value)
    assert f"127.0.0.1:{port}" in message and "check the network" in message

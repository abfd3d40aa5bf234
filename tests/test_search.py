"""The LESR search end to end: run directory contents and values, a killed worker,
a killed driver and its resume, the Ray executor, the CLI options."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from lesr_torchrl.cli import build_parser
from lesr_torchrl.commands.run import config_from_args
from lesr_torchrl.prompts import format_value
from lesr_torchrl.results import CandidateResult
from lesr_torchrl.search import PRESETS, SearchConfig, improvement, resume, run_search

__all__: list[str] = []

ROOT = Path(__file__).resolve().parents[1]

# The smoke preset on Hopper: untrained Hopper episodes end within tens of steps,
# which keeps the evaluations cheap.
TINY = {"task": "Hopper-v5", "llm": "offline", "max_workers": 2}


def tiny(out: Path, **changes) -> SearchConfig:
    return SearchConfig.from_preset("smoke", **{**TINY, "out": str(out), **changes})


def _json(path: Path):
    return json.loads(path.read_text())


def _events(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "events.jsonl").read_text().splitlines()]


def _transcript(run_dir: Path) -> list[dict]:
    lines = (run_dir / "llm_transcript.jsonl").read_text().splitlines()
    return [json.loads(line) for line in lines if line.strip()]


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory) -> Path:
    return run_search(tiny(tmp_path_factory.mktemp("smoke") / "run"))


# ------------------------------------------------------------------- plain values


def test_presets_and_overrides():
    paper = SearchConfig.from_preset("paper")
    assert (paper.samples, paper.iterations, paper.n_small, paper.n_final) == (
        6,
        3,
        800_000,
        1_000_000,
    )
    assert paper.seeds == (0, 1, 2, 3, 4) and paper.intrinsic_weight is None  # task's w
    cfg = SearchConfig.from_preset(
        "smoke", samples=5, seeds=[3, 4], train_overrides={"eval_every": 50}, algo=None
    )
    assert (cfg.samples, cfg.iterations, cfg.seeds, cfg.algo) == (5, 2, (3, 4), "td3")
    assert cfg.train_overrides == {**PRESETS["smoke"]["train_overrides"], "eval_every": 50}
    assert cfg.preset == "smoke"
    assert SearchConfig(no_feedback=True, samples=6, iterations=3).effective_counts() == (10, 1)
    with pytest.raises(ValueError, match="feedback='lc' is not one of"):
        SearchConfig(feedback="lc")
    with pytest.raises(ValueError, match="unknown preset"):
        SearchConfig.from_preset("huge")
    assert SearchConfig.from_dict(cfg.to_dict()) == cfg


def test_cli_options_override_preset():
    args = build_parser().parse_args(
        [
            "run",
            "--preset",
            "smoke",
            "-K",
            "4",
            "--seeds",
            "1",
            "2",
            "--no-feedback",
            "--feedback",
            "none",
            "--mode",
            "no_state",
            "--train-set",
            "eval_every=77",
            "--model",
            "claude-x",
            "--max-llm-tokens",
            "1000",
            "--n-final",
            "2e3",
        ]
    )
    cfg = config_from_args(args)
    assert (cfg.samples, cfg.iterations, cfg.seeds, cfg.n_final) == (4, 2, (1, 2), 2000)
    assert cfg.no_feedback and cfg.feedback == "none" and cfg.mode == "no_state"
    assert cfg.train_overrides["eval_every"] == 77 and cfg.train_overrides["random_steps"] == 100
    assert cfg.llm_options == {"model": "claude-x", "max_llm_tokens": 1000}
    assert cfg.task == "Swimmer-v5" and cfg.executor == "local"


def test_improvement_hand_values():
    assert improvement(30.0, 20.0, "return") == pytest.approx(50.0)
    assert improvement(-10.0, -20.0, "return") == pytest.approx(50.0)
    assert improvement(0.45, 0.15, "success") == pytest.approx(30.0)
    assert math.isnan(improvement(1.0, 0.0, "return"))


def test_out_refuses_a_run_dir(tmp_path: Path):
    (tmp_path / "config.json").write_text("{}")
    with pytest.raises(FileExistsError, match="--resume"):
        run_search(tiny(tmp_path))
    with pytest.raises(FileNotFoundError, match="no config.json"):
        resume(tmp_path / "nothing")


# ------------------------------------------------------------------ end to end


def _check_run_dir(
    run_dir: Path, n_samples: int, n_iterations: int, seeds: tuple[int, ...]
) -> None:
    """The run directory holds every piece with consistent values."""
    from lesr_torchrl.codegen import check_code
    from lesr_torchrl.tasks import get_task

    task = get_task(TINY["task"])
    config = _json(run_dir / "config.json")
    assert config["llm"] == "offline" and config["samples"] == n_samples
    candidates = []
    for it in range(n_iterations):
        for k in range(n_samples):
            d = run_dir / f"iter_{it}" / f"cand_{k}"
            for name in ("response.md", "code.py", "check.json", "result.json", "curve.csv"):
                assert (d / name).exists(), d / name
            check = _json(d / "check.json")
            result = CandidateResult.from_json((d / "result.json").read_text())
            assert result.status == "ok", result.error
            assert result.steps == PRESETS["smoke"]["n_small"] and result.seed == 0
            assert (d / "code.py").read_text() == check["checked"]["code"]
            # One Lipschitz constant per dim of the joint state s_c = (s, F(s)[d:]).
            assert len(result.lipschitz) == task.source_dim + check["checked"]["n_features"]
            rows = (d / "curve.csv").read_text().splitlines()
            assert rows[0] == "step,score"
            assert [
                (int(a), float(b)) for a, b in (r.split(",") for r in rows[1:])
            ] == result.eval_curve
            candidates.append((it, k, result))
    # Feedback: the analysis prompt carries every candidate's constants and score.
    for it in range(n_iterations - 1):
        text = (run_dir / f"iter_{it}" / "feedback.md").read_text()
        assert "## Answer" in text
        for cit, _k, result in candidates:
            if cit == it:
                assert format_value(result.score) in text
                for value in result.lipschitz:
                    assert format_value(value) in text
    assert not (run_dir / f"iter_{n_iterations - 1}" / "feedback.md").exists()  # would feed nothing
    # LLM requests: one per attempt of every slot, one analysis per fed-back iteration.
    attempts = sum(
        _json(run_dir / f"iter_{it}" / f"cand_{k}" / "check.json")["attempts"]
        for it in range(n_iterations)
        for k in range(n_samples)
    )
    assert len(_transcript(run_dir)) == attempts + (n_iterations - 1)
    # Trainings: each candidate and each final arm exactly once.
    starts = [e["key"] for e in _events(run_dir) if e["event"] == "train_start"]
    assert sorted(starts) == sorted(
        [f"iter_{it}/cand_{k}" for it in range(n_iterations) for k in range(n_samples)]
        + [f"final/{arm}_seed{s}" for arm in ("best", "baseline") for s in seeds]
    )
    # Selection: the highest search score; its code passes the checker.
    best_it, best_k, best_result = max(candidates, key=lambda c: (c[2].score, -c[0], -c[1]))
    best = _json(run_dir / "best" / "summary.json")
    assert (best["iteration"], best["sample"], best["score"]) == (
        best_it,
        best_k,
        best_result.score,
    )
    code = (run_dir / "best" / "code.py").read_text()
    assert code == (run_dir / f"iter_{best_it}" / f"cand_{best_k}" / "code.py").read_text()
    assert check_code(code, task).accepted
    args = build_parser().parse_args(
        ["check", "--task", task.id, str(run_dir / "best" / "code.py")]
    )
    assert args.func(args) == 0  # `lesr check` accepts it
    # Final table: means over seeds of the per-seed results, RPI from them.
    final = _json(run_dir / "final" / "summary.json")
    for arm in ("best", "baseline"):
        scores = [
            CandidateResult.from_json(
                (run_dir / "final" / f"{arm}_seed{s}" / "result.json").read_text()
            ).score
            for s in seeds
        ]
        assert final[arm]["scores"] == scores
        assert final[arm]["mean"] == pytest.approx(sum(scores) / len(scores))
    assert final["improvement_name"] == "RPI"
    expected = improvement(final["best"]["mean"], final["baseline"]["mean"], "return")
    assert final["improvement"] == pytest.approx(expected, nan_ok=True)
    report = (run_dir / "report.md").read_text()
    assert "No LLM was used" in report and "| Environment | TD3 | LESR(Ours) | RPI |" in report
    for png in ("learning_curves.png", "lipschitz_best.png", "best_per_iteration.png"):
        assert (run_dir / png).stat().st_size > 1000


def test_smoke_local_executor(smoke_run: Path):
    _check_run_dir(smoke_run, n_samples=2, n_iterations=2, seeds=(0,))


@pytest.mark.parametrize("retries", [0, 2])
def test_worker_killed_mid_candidate(tmp_path: Path, retries: int):
    """Killed from outside: with retries the candidate is trained again (from its
    checkpoint, here none: from its start) and ends ok; without, it is recorded failed
    and the search goes on without it."""
    pids: dict[str, int] = {}
    killed: list[str] = []

    def hook(key: str, info: dict) -> None:
        if info.get("event") == "started":
            pids[key] = info["pid"]
        elif key == "iter_0/cand_1" and not killed and info.get("event") is None:
            killed.append(key)  # a progress report: the worker is mid-training
            os.kill(pids[key], signal.SIGKILL)

    config = tiny(tmp_path / "run", iterations=1, candidate_retries=retries)
    run_dir = run_search(config, on_progress=hook)
    assert killed == ["iter_0/cand_1"]
    dead = CandidateResult.from_json((run_dir / "iter_0" / "cand_1" / "result.json").read_text())
    alive = CandidateResult.from_json((run_dir / "iter_0" / "cand_0" / "result.json").read_text())
    assert alive.status == "ok"
    final = _json(run_dir / "final" / "summary.json")
    assert final["best"]["statuses"] == ["ok"] and final["baseline"]["statuses"] == ["ok"]
    again = [e for e in _events(run_dir) if e["event"] == "train_retry"]
    if retries:
        assert dead.status == "ok" and dead.steps == config.n_small
        assert [(e["key"], e["attempt"], e["resumed_from"]) for e in again] == [
            ("iter_0/cand_1", 1, 0)
        ]
        assert "signal 9" in again[0]["error"]
        return
    assert not again
    assert dead.status == "failed" and "signal 9" in dead.error
    best = _json(run_dir / "best" / "summary.json")
    assert (best["iteration"], best["sample"]) == (0, 0)  # the run went on without it
    assert "| 1 | failed |" in (run_dir / "report.md").read_text()


_DRIVER = """
import sys
from lesr_torchrl.search import SearchConfig, run_search
config = SearchConfig.from_dict({config!r})
run_search(config)
"""


def test_driver_killed_then_resumed(tmp_path: Path, smoke_run: Path):
    run_dir = tmp_path / "run"
    config = tiny(run_dir).to_dict()
    proc = subprocess.Popen(
        [sys.executable, "-c", _DRIVER.format(config=config)],
        cwd=ROOT,
        start_new_session=True,  # its own process group: driver and workers die together
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    first = [run_dir / "iter_0" / f"cand_{k}" / "result.json" for k in range(2)]
    deadline = time.monotonic() + 240
    try:
        while not all(p.exists() for p in first):
            assert proc.poll() is None, "the driver ended before the first iteration"
            assert time.monotonic() < deadline, "the first iteration took too long"
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # as a crash or `kill -9` of the session
        proc.wait()
    assert not (run_dir / "final" / "summary.json").exists()
    n_before = len(_transcript(run_dir))

    resume(run_dir)

    # Nothing repeated: iteration 0's trainings ran once, its answers were replayed.
    starts = [e["key"] for e in _events(run_dir) if e["event"] == "train_start"]
    assert starts.count("iter_0/cand_0") == 1 and starts.count("iter_0/cand_1") == 1
    ends = [e["key"] for e in _events(run_dir) if e["event"] == "train_end"]
    assert len(ends) == len(set(ends))  # every training finished exactly once
    records = _transcript(run_dir)
    assert len(records) >= n_before
    # Nothing lost, and the same result as the uninterrupted run with the same seeds.
    reference = _transcript(smoke_run)
    assert len(records) == len(reference)
    assert sorted(r["request_hash"] for r in records) == sorted(
        r["request_hash"] for r in reference
    )
    _check_run_dir(run_dir, n_samples=2, n_iterations=2, seeds=(0,))
    assert _json(run_dir / "best" / "summary.json") == _json(smoke_run / "best" / "summary.json")
    final, ref = (
        _json(run_dir / "final" / "summary.json"),
        _json(smoke_run / "final" / "summary.json"),
    )
    assert final["best"]["scores"] == ref["best"]["scores"]
    assert final["baseline"]["scores"] == ref["baseline"]["scores"]


@pytest.mark.ray
def test_smoke_ray_executor(tmp_path: Path):
    ray = pytest.importorskip("ray")
    started_here = not ray.is_initialized()
    if started_here:
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        run_dir = run_search(tiny(tmp_path / "run", executor="ray"))
    finally:
        if started_here:
            ray.shutdown()
    _check_run_dir(run_dir, n_samples=2, n_iterations=2, seeds=(0,))
    assert _json(run_dir / "config.json")["executor"] == "ray"


def test_progress_view_table_and_hook():
    import io

    from rich.console import Console

    from lesr_torchrl.search.progress import ProgressView

    seen: list[tuple[str, dict]] = []
    console = Console(file=io.StringIO(), force_terminal=True, width=120)
    view = ProgressView(lambda key, info: seen.append((key, info)), console=console)
    assert view.live_enabled
    with view:
        view.stage("iteration 1/2: training 2 candidates")
        view.add("iter_0/cand_0", 1000)
        view.add("iter_0/cand_1", 1000)
        view.update("iter_0/cand_0", {"event": "started", "pid": 123})
        view.update("iter_0/cand_0", {"steps": 400, "total": 1000, "sps": 50.0, "score": 12.345})
        view.update(
            "iter_0/cand_0", {"steps": 500, "total": 1000, "sps": 50.0, "score": float("nan")}
        )
        row = view.rows["iter_0/cand_0"]
        assert (row["steps"], row["sps"], row["score"], row["status"]) == (
            500,
            50.0,
            12.345,
            "running",
        )
        console.begin_capture()
        console.print(view._table())
        text = console.end_capture()
    assert "500/1000" in text and "10 s" in text and "12.35" in text  # ETA = 500 / 50
    assert "queued" in text  # cand_1 has not started
    assert [k for k, _ in seen] == ["iter_0/cand_0"] * 3


def test_eureka_method_reward_only(tmp_path: Path):
    run_dir = run_search(tiny(tmp_path / "run", method="eureka", executor="inline", samples=1))
    for it in range(2):
        for k in range(1):
            d = run_dir / f"iter_{it}" / f"cand_{k}"
            check = _json(d / "check.json")
            assert check["accepted"] and check["checked"]["n_features"] == 0  # reward only
            assert "def compute_reward(s):" in (d / "code.py").read_text()
            result = _json(d / "result.json")
            assert result["status"] == "ok"
            # Trained on the LLM's reward alone (EUREKA), scored on the task's return.
            assert result["config"]["mode"] == "intrinsic_only"
            assert result["config"]["intrinsic_weight"] == 1.0
            assert "forward" in result["episode_stats"]["reward_components"]
    # The reward reflection (the next round's prompt) shows every component's statistics.
    reflection = (run_dir / "iter_0" / "feedback.md").read_text()
    for k in range(1):
        stats = _json(run_dir / "iter_0" / f"cand_{k}" / "result.json")["episode_stats"]
        for name, st in stats["reward_components"].items():
            assert f"{name}: mean {float(st['mean']):.4g}" in reflection
    transcript = _transcript(run_dir)
    assert len(transcript) == 2  # no analysis requests: EUREKA has none
    final = _json(run_dir / "final" / "summary.json")
    assert final["method"] == "eureka" and final["best"]["statuses"] == ["ok"]
    assert "# EUREKA-style baseline run" in (run_dir / "report.md").read_text()


# ------------------------------------------------------------------- what it cost
def _trained_steps(run_dir: Path) -> int:
    return sum(_json(p)["steps"] for p in run_dir.glob("iter_*/cand_*/result.json"))


def test_report_states_the_search_and_final_env_steps(smoke_run: Path):
    from lesr_torchrl import rundir

    summary = _json(smoke_run / "final" / "summary.json")
    search = _trained_steps(smoke_run)
    assert search > 0 and summary["search_steps"] == search
    assert summary["final_budget"] == "same" and summary["baseline_steps"] == 150
    baseline = _json(rundir.final_run_dir(smoke_run, "baseline", 0) / rundir.RESULT)
    assert baseline["steps"] == 150
    report = (smoke_run / "report.md").read_text()
    assert f"Env steps spent: the search {search:,} (every candidate, as trained)" in report
    assert f"+ the final run 150 per seed = {search + 150}" in report
    assert "`--final-budget equal`" in report


def test_final_budget_equal_trains_the_baseline_for_the_whole_compute(tmp_path: Path):
    from lesr_torchrl import rundir

    run_dir = run_search(tiny(tmp_path / "run", final_budget="equal", executor="inline"))
    summary = _json(run_dir / "final" / "summary.json")
    search = _trained_steps(run_dir)
    assert summary["search_steps"] == search > 0
    assert summary["baseline_steps"] == search + 150
    baseline = _json(rundir.final_run_dir(run_dir, "baseline", 0) / rundir.RESULT)
    best = _json(rundir.final_run_dir(run_dir, "best", 0) / rundir.RESULT)
    assert baseline["steps"] == search + 150 and best["steps"] == 150
    report = (run_dir / "report.md").read_text()
    assert f"the baseline {search + 150} (equal compute)" in report
    assert f"trained {search + 150:,} steps per seed: equal compute" in report


def test_final_budget_is_checked():
    with pytest.raises(ValueError, match="final_budget='same-ish' is not one of same, equal"):
        SearchConfig.from_preset("smoke", final_budget="same-ish")

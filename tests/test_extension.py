"""Extension from outside the package: a new algorithm, a new LLM backend, a new
search schedule and a new feedback mode, defined here, registered through the public
functions, and run by ``train(...)``, by ``lesr train --algo NAME`` (a subprocess:
``lesr --plugin test_extension``) and by a smoke search, with no edit inside
``lesr_torchrl/``.

The algorithm is a thin variant of TD3 on torchrl's stock ``TD3Loss`` (its own option:
how often the actor learns); the backend answers every request with one hand-written
pair (its option: a ``temperature`` it records, to check ``--llm-option``); the
schedule trains every candidate a fraction of ``n_small`` (its option: the fraction);
the feedback mode shows each candidate's three least smooth dimensions, measured
against the discounted return.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import dataclass, replace
from pathlib import Path

import pytest

from lesr_torchrl import register_algorithm, register_backend
from lesr_torchrl.llm import Completion, Request
from lesr_torchrl.llm._common import BaseLLM
from lesr_torchrl.objectives import Learner, make_td3
from lesr_torchrl.prompts import FeedbackMode, register_feedback
from lesr_torchrl.search.schedules import Schedule, register_schedule

__all__: list[str] = []

ROOT = Path(__file__).resolve().parents[1]
PAIR = (ROOT / "examples" / "hopper_pair.py").read_text()


# -- a new algorithm: one options dataclass, one Learner, one builder, one registration --
@dataclass(frozen=True)
class StockTD3Options:
    actor_every: int = 2  # Fujimoto et al. 2018, main.py --policy_freq


class StockTD3(Learner):
    @property
    def collect_policy(self):
        return self.parts.exploration_policy

    def learn(self, sample, update):
        actor = update % self.actor_every == 0
        q, a = self.parts.update(sample, update_actor=actor)
        return q, a, actor


def build_stock_td3(obs_dim, action_spec, *, obs_key, config, options):
    parts = make_td3(
        obs_dim,
        action_spec,
        obs_key=obs_key,
        hidden=config.hidden,
        actor_lr=config.lr,
        critic_lr=config.lr,
        gamma=config.gamma,
        tau=config.tau,
        loss="stock",
    )
    learner = StockTD3(config.algo, parts, on_policy=False)
    learner.actor_every = options.actor_every
    return learner


register_algorithm(
    "stock_td3", build_stock_td3, options=StockTD3Options, random_steps=100, overwrite=True
)


# -- a new backend: one BaseLLM subclass, one registration --------------------------------
class CannedLLM(BaseLLM):
    """Answers every request with the Hopper pair in a markdown fence."""

    name = "canned"

    def __init__(self, *, temperature: float = 1.0, transcript=None, max_concurrency: int = 1):
        super().__init__(
            model="canned-1",
            params={"temperature": temperature},
            transcript=transcript,
            max_concurrency=max_concurrency,
        )

    def _complete(self, request: Request) -> Completion:
        text = f"Here are the functions.\n\n```python\n{PAIR}\n```\n"
        return Completion(
            text=text,
            model=self.model,
            usage={"input_tokens": 10, "output_tokens": 20},
            backend=self.name,
            stop_reason="end_turn",
        )


register_backend("canned", CannedLLM, overwrite=True)


# -- a new schedule: one Schedule subclass, one registration ------------------------------
class ShortSchedule(Schedule):
    """Every candidate trains ``fraction`` of n_small; all of them are selectable."""

    name = "short"
    verb = "briefly training"
    stopped_by = "the short schedule"
    options = ("fraction",)

    def check(self):
        super().check()
        fraction = self.config.schedule_options.get("fraction", 0.5)
        if not 0 < fraction <= 1:
            raise ValueError(f"schedule 'short': fraction must be in (0, 1], got {fraction}")

    def train(self, folder, jobs, run_jobs, stage):
        fraction = self.config.schedule_options.get("fraction", 0.5)
        steps = max(1, round(self.config.n_small * fraction))
        stage(f"every candidate to step {steps:,}")
        run_jobs(
            {k: (d, replace(j, config={**j.config, "steps": steps})) for k, (d, j) in jobs.items()}
        )
        return {"steps": steps}

    def settings_text(self, records):
        return f"short ({self.config.schedule_options.get('fraction', 0.5):g} of N_small)"


register_schedule("short", ShortSchedule, replace=True)


# -- a new feedback mode: one FeedbackMode subclass, one registration ---------------------
@dataclass(frozen=True)
class WorstThree(FeedbackMode):
    def lines(self, task, candidate):
        values = list(candidate.get("lipschitz") or [])
        worst = sorted(range(len(values)), key=lambda i: -values[i])[:3]
        return ["Least smooth dims (discounted return): " + ", ".join(f"s[{i}]" for i in worst)]


register_feedback(
    WorstThree("worst3", "return", ("lipschitz",), "analysis.txt", "the 3 least smooth dims"),
    replace=True,
)

TINY = {
    "steps": 200,
    "random_steps": 100,
    "eval_every": 100,
    "eval_episodes": 1,
    "hidden": (16, 16),
    "batch_size": 32,
    "frames_per_batch": 50,
}


def test_train_runs_a_registered_algorithm():
    from lesr_torchrl import TrainConfig, train

    config = TrainConfig(algo="stock_td3", algo_options={"actor_every": 3}, **TINY)
    result = train("Hopper-v5", PAIR, config)
    assert result.status == "ok", result.error
    assert result.algo == "stock_td3" and result.config["algo_options"] == {"actor_every": 3}
    assert [s for s, _ in result.eval_curve] == [100, 200]
    with pytest.raises(ValueError, match="no option 'every'.*actor_every"):
        TrainConfig(algo="stock_td3", algo_options={"every": 3})


def _lesr(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), str(ROOT / "tests")])}
    env.pop("LESR_PLUGINS", None)
    return subprocess.run(
        [sys.executable, "-m", "lesr_torchrl", "--plugin", "test_extension", *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_lesr_train_runs_a_plugin_algorithm(tmp_path):
    out = tmp_path / "out"
    flags = ["--steps", "200", "--random-steps", "100", "--eval-every", "100"]
    flags += ["--eval-episodes", "1", "--hidden", "16", "16", "--batch-size", "32"]
    proc = _lesr(
        "train",
        "--task",
        "Hopper-v5",
        "--code",
        str(ROOT / "examples" / "hopper_pair.py"),
        "--algo",
        "stock_td3",
        "--algo-options",
        "actor_every=3",
        *flags,
        "--out",
        str(out),
        "--no-progress",
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    result = json.loads((out / "seed_0" / "result.json").read_text())
    assert result["status"] == "ok" and result["algo"] == "stock_td3"
    assert result["config"]["algo_options"] == {"actor_every": 3}


def test_cli_refuses_unknown_names_and_options_in_one_line(tmp_path):
    bad_algo = _lesr("run", "--task", "Hopper-v5", "--algo", "ddgp", cwd=tmp_path)
    assert bad_algo.returncode == 2 and "invalid choice: 'ddgp'" in bad_algo.stderr
    assert "stock_td3" in bad_algo.stderr  # the plug-in's name is a choice
    # the plug-ins' schedule and feedback mode are choices of their flags
    usage = _lesr("run", "--help", cwd=tmp_path).stdout
    assert "--schedule {full,halving,short}" in usage
    assert "--feedback {lipschitz,return,spectral,none,worst3}" in usage
    bad_schedule_option = _lesr(
        "run",
        "--task",
        "Hopper-v5",
        "--schedule",
        "short",
        "--schedule-options",
        "fraction=2",
        cwd=tmp_path,
    )
    assert bad_schedule_option.returncode == 2
    assert "fraction must be in (0, 1], got 2" in bad_schedule_option.stderr
    assert "Traceback" not in bad_schedule_option.stderr
    bad_option = _lesr(
        "run", "--task", "Hopper-v5", "--llm", "canned", "--llm-option", "top_k=3", cwd=tmp_path
    )
    assert bad_option.returncode == 2
    (line,) = [x for x in bad_option.stderr.splitlines() if x.strip()]
    assert "--llm-option top_k" in line and "temperature (float)" in line
    bad_type = _lesr(
        "run",
        "--task",
        "Hopper-v5",
        "--llm",
        "canned",
        "--llm-option",
        "temperature=hot",
        cwd=tmp_path,
    )
    assert bad_type.returncode == 2 and "must be float" in bad_type.stderr
    assert not list(tmp_path.glob("runs*"))  # refused before any run directory exists


def test_smoke_search_with_the_plugin_algorithm_backend_schedule_and_feedback(tmp_path):
    from lesr_torchrl.llm import make_llm
    from lesr_torchrl.search import SearchConfig, run_search

    config = SearchConfig.from_preset(
        "smoke",
        task="Hopper-v5",
        algo="stock_td3",
        llm="canned",
        llm_options={"temperature": 0.5},
        schedule="short",
        schedule_options={"fraction": 0.5},
        feedback="worst3",
        executor="inline",  # the registrations above live in this process
        out=str(tmp_path / "run"),
    )
    run_dir = run_search(config)
    summary = json.loads((run_dir / "final" / "summary.json").read_text())
    assert summary["best"] is not None, "a candidate of the short schedule was selected"
    result = json.loads(next(run_dir.glob("iter_0/cand_0/result.json")).read_text())
    assert result["status"] == "ok" and result["algo"] == "stock_td3"
    # the schedule decided the steps, the feedback mode the monitor's mode
    assert result["steps"] == config.n_small // 2 and result["lipschitz_mode"] == "return"
    # ... and how the LLM is shown them: the mode's own line, the schedule's words
    analysis = (run_dir / "iter_0" / "feedback.md").read_text()
    assert "Least smooth dims (discounted return): s[" in analysis
    assert "the short schedule stopped it there" in analysis
    assert "Lipschitz constant of each dim" not in analysis
    report = (run_dir / "report.md").read_text()
    assert "| schedule | short (0.5 of N_small) |" in report
    assert "(stopped by the short schedule)" in report
    records = [json.loads(x) for x in (run_dir / "llm_transcript.jsonl").read_text().splitlines()]
    assert records and all(r["model"] == "canned-1" for r in records)
    # resume and replay work for the plug-in backend: its recorded answers come back
    resumed = make_llm(
        "canned", transcript=run_dir / "llm_transcript.jsonl", resume=True, temperature=0.5
    )
    request = Request(messages=tuple(records[0]["messages"]), system=records[0].get("system", ""))
    answer = resumed.complete(request)
    assert answer.replayed and "revise_state" in answer.text

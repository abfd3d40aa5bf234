"""Extension from outside the package: a new algorithm and a new LLM backend, defined
here, registered through the public functions, and run by ``train(...)``, by ``lesr
train --algo NAME`` (a subprocess: ``lesr --plugin test_extension``) and by a smoke
search, with no edit inside ``lesr_torchrl/``.

The algorithm is a thin variant of TD3 on torchrl's stock ``TD3Loss`` (its own option:
how often the actor learns); the backend answers every request with one hand-written
pair (its option: a ``temperature`` it records, to check ``--llm-option``).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from lesr_torchrl import register_algorithm, register_backend
from lesr_torchrl.llm import Completion, Request
from lesr_torchrl.llm._common import BaseLLM
from lesr_torchrl.objectives import Learner, make_td3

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


def test_smoke_search_with_the_plugin_algorithm_and_backend(tmp_path):
    from lesr_torchrl.llm import make_llm
    from lesr_torchrl.search import SearchConfig, run_search

    config = SearchConfig.from_preset(
        "smoke",
        task="Hopper-v5",
        algo="stock_td3",
        llm="canned",
        llm_options={"temperature": 0.5},
        executor="inline",  # the registrations above live in this process
        out=str(tmp_path / "run"),
    )
    run_dir = run_search(config)
    summary = json.loads((run_dir / "final" / "summary.json").read_text())
    assert summary, "the search wrote its final summary"
    result = json.loads(next(run_dir.glob("iter_0/cand_0/result.json")).read_text())
    assert result["status"] == "ok" and result["algo"] == "stock_td3"
    records = [json.loads(x) for x in (run_dir / "llm_transcript.jsonl").read_text().splitlines()]
    assert records and all(r["model"] == "canned-1" for r in records)
    # resume and replay work for the plug-in backend: its recorded answers come back
    resumed = make_llm(
        "canned", transcript=run_dir / "llm_transcript.jsonl", resume=True, temperature=0.5
    )
    request = Request(messages=tuple(records[0]["messages"]), system=records[0].get("system", ""))
    answer = resumed.complete(request)
    assert answer.replayed and "revise_state" in answer.text

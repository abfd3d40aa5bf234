"""The TD3 speed and parity benchmarks on tiny budgets: the throughput script times
only the learning phase of both loops and writes its figures, and the parity summary
computes its spread checks on both measures from hand-made curves."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))

import td3_parity  # noqa: E402
import td3_throughput  # noqa: E402

__all__: list[str] = []

pytestmark = pytest.mark.timeout(600)


@pytest.fixture(autouse=True)
def _threads():
    n = torch.get_num_threads()
    yield
    torch.set_num_threads(n)


def test_ours_times_the_learning_phase_only():
    out = td3_throughput.ours_td3(steps=120, random_steps=60, seed=0, eval_every=0,
                                  eval_episodes=1, hidden=(16, 16), frames_per_batch=20)  # fmt: skip
    # timed from the first report at/after the random phase to the last new step;
    # the closing evaluation (one 1000-step episode) is not in it
    assert out["learn_steps"] == 60
    assert 0 < out["learn_s"] < 30
    assert len(out["eval_curve"]) == 1  # train() still evaluates once at the end


def test_plain_loop_learns_and_evaluates():
    out = td3_throughput.plain_td3(steps=300, random_steps=200, seed=0, eval_every=150,
                                   eval_episodes=1)  # fmt: skip
    assert out["learn_steps"] == 100 and out["learn_s"] > 0
    assert [t for t, _ in out["eval_curve"]] == [150, 300]


def test_throughput_script_writes_its_figures(tmp_path: Path, capsys):
    path = tmp_path / "t.json"
    args = ["--rounds", "1", "--learn-steps", "40", "--random-steps", "40", "--no-stock"]
    assert td3_throughput.main([*args, "--json", str(path)]) == 0
    data = json.loads(path.read_text())
    assert data["throughput_ratio"] > 0 and data["rounds"] == 1
    assert set(data["update_only_per_s"]) == {"plain", "fast", "stock"}
    assert set(data["collect_only_ms_per_step"]) == {"plain", "ours"}
    assert all(v > 0 for v in data["collect_only_ms_per_step"].values())
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last.startswith("throughput_ratio") and f"{data['throughput_ratio']:.3f}" in last


def _curve(values):
    return {"eval_curve": [(5000 * (i + 1), v) for i, v in enumerate(values)]}


def test_parity_summary_checks_both_measures(tmp_path: Path):
    runs = {
        # final evals: plain 10 / 20, ours 12 / 40 (mean 26: outside [10, 20])
        # scores (last 5): plain 2 / 4, ours 2.4 / 8 -> mean 5.2, outside [2, 4]
        "plain": {0: _curve([0, 0, 0, 0, 10]), 1: _curve([0, 0, 0, 0, 20])},
        "ours": {0: _curve([0, 0, 0, 0, 12]), 1: _curve([0, 0, 0, 0, 40])},
    }
    meta = {"env": "x", "steps": 25000, "random_steps": 0, "eval_every": 5000,
            "eval_episodes": 1}  # fmt: skip
    out = td3_parity._summary(runs, meta)
    assert out["final"] == {"plain": [10, 20], "ours": [12, 40]}
    assert out["score"]["ours"] == pytest.approx([2.4, 8.0])
    assert out["checks"]["final_eval"]["ours_mean_within_plain_range"] is False
    assert out["checks"]["final_eval"]["ranges_overlap"] is True
    # ours at 15 / 17 lands inside on the final eval
    runs["ours"][1] = _curve([0, 0, 0, 0, 18])
    runs["ours"][0] = _curve([0, 0, 0, 0, 16])
    out = td3_parity._summary(runs, meta)
    assert out["checks"]["final_eval"]["ours_mean_within_plain_range"] is True
    assert out["checks"]["score"]["ours_mean"] == pytest.approx(3.4)
    # --merge reads per-seed files back into the same summary
    for seed in (0, 1):
        one = {**meta, "runs": {k: {str(seed): runs[k][seed]} for k in runs}}
        (tmp_path / f"s{seed}.json").write_text(json.dumps(one))
    merged = tmp_path / "m.json"
    assert td3_parity.main(["--merge", str(tmp_path / "s0.json"), str(tmp_path / "s1.json"),
                            "--json", str(merged)]) == 0  # fmt: skip
    assert json.loads(merged.read_text())["final"] == {"plain": [10, 20], "ours": [16, 18]}

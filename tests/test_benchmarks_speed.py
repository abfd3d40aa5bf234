"""The speed benchmarks run end to end on tiny budgets and write the figures their
issue names (transform_overhead.py, search_scaling.py, racing.py)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

import racing  # noqa: E402
import search_scaling  # noqa: E402
import transform_overhead  # noqa: E402


def test_transform_overhead_measures_every_configuration():
    cpu, wall = transform_overhead.measure("Swimmer-v5", 1, steps=20, rounds=1)
    assert set(cpu) == {*transform_overhead.CONFIGS, "pair_calls"}
    assert set(wall) == set(transform_overhead.CONFIGS)
    assert all(v > 0 for v in cpu.values())
    # the pair's calls are part of what a step with the pair costs
    assert cpu["pair_calls"] < cpu["batched"]


def test_transform_overhead_serial_env_of_two():
    cpu, _ = transform_overhead.measure("Swimmer-v5", 2, steps=10, rounds=1)
    assert all(v > 0 for v in cpu.values())


@pytest.mark.slow  # 36 s here; bash scripts/test.sh --slow
def test_search_scaling_writes_its_figures(tmp_path: Path, capsys):
    pytest.importorskip("ray")
    path = tmp_path / "s.json"
    args = ["--candidates", "2", "--steps", "200", "--rounds", "1", "--cores", "2"]
    out = search_scaling.main([*args, "--json", str(path)])
    data = json.loads(path.read_text())
    assert data == json.loads(json.dumps(out))
    assert set(data["median_s"]) == {"local x1", "local x2", "ray x2"}
    assert data["speedup"] == pytest.approx(
        data["median_s"]["local x1"] / data["median_s"]["local x2"]
    )
    assert data["speedup_per_core"] == pytest.approx(data["speedup"] / 2)
    assert data["ray_vs_local"] == pytest.approx(
        data["median_s"]["local x2"] / data["median_s"]["ray x2"]
    )
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last.startswith("speedup_per_core") and f"{data['speedup_per_core']:.3f}" in last


@pytest.mark.slow  # 54 s here
def test_racing_counts_both_schedules(tmp_path: Path, capsys):
    path = tmp_path / "r.json"
    args = ["--tasks", "Hopper-v5", "--search-seeds", "0", "1", "--samples", "2",
            "--iterations", "1", "--n-small", "60", "--n-final", "40", "--workers", "2",
            "--out", str(tmp_path / "runs"), "--json", str(path)]  # fmt: skip
    out = racing.main(args)
    data = json.loads(path.read_text())
    assert data == json.loads(json.dumps(out))
    assert data["settings"]["budgets"] == [15, 30, 60]
    hop = data["per_task"]["Hopper-v5"]
    # K=2: the full schedule trains 2 x 60; halving 2 x 15, then one on to 30 and 60.
    assert hop["full_search_steps"] == [120, 120] and hop["halving_search_steps"] == [75, 75]
    assert data["search_steps_ratio"] == pytest.approx(75 / 120)
    assert len(hop["full_scores"]) == len(hop["halving_scores"]) == 2
    assert hop["full_spread"] == [min(hop["full_scores"]), max(hop["full_scores"])]
    assert hop["halving_not_below_full"] == (hop["halving_mean"] >= min(hop["full_scores"]))
    # Each score is the search's own final table.
    for schedule in ("full", "halving"):
        for run_dir, score in zip(
            hop["run_dirs"][schedule], hop[f"{schedule}_scores"], strict=True
        ):
            final = json.loads((Path(run_dir) / "final" / "summary.json").read_text())
            assert final["best"]["mean"] == score and final["search_steps"] in (75, 120)
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last.startswith("search_steps_ratio") and "0.625" in last


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--search-seeds", "0"], "at least 2 seeds"),
        (["--eta", "1"], "--eta must be >= 2"),
        (["--tasks", "Hoper-v5"], "Hoper-v5"),
        (["--n-small", "2"], "larger --n-small"),
    ],
)
def test_racing_refuses_bad_flags(argv, message, capsys):
    with pytest.raises(SystemExit) as err:
        racing.main(argv)
    assert err.value.code == 2 and message in capsys.readouterr().err

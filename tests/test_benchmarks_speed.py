"""The speed benchmarks run end to end on tiny budgets and write the figures their
issue names (transform_overhead.py, search_scaling.py)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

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

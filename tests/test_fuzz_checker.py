"""The checker under a fixed-seed sample of ``benchmarks/fuzz_checker.py``: no escape,
no crash, every breaking and payload mutation rejected, preserving ones accepted."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

import fuzz_checker  # noqa: E402

__all__: list[str] = []

N = 240  # about 40 s on two shared cores; `--n 10000` is the benchmark's


@pytest.fixture(scope="module")
def figures():
    return fuzz_checker.fuzz(N, seed=0, jobs=2, timeout_s=10.0, progress=False)


def test_no_escape_and_no_crash(figures):
    assert figures["canaries_left_at_end"] == []
    for kind, v in figures["kinds"].items():
        assert v["escapes"] == [], (kind, v["escapes"])
        assert v["crashes"] == [], (kind, v["crashes"])


@pytest.mark.parametrize("kind", ["breaking", "payload"])
def test_every_breaking_and_payload_mutation_rejected(figures, kind):
    v = figures["kinds"][kind]
    assert v["total"] == N // 3
    assert v["false_accepts"] == [], v["false_accepts"]
    assert v["right"] == v["total"]


def test_preserving_mutations_accepted(figures):
    v = figures["kinds"]["preserving"]
    # A loaded machine may push one call over the time limit; nothing else may reject.
    assert len(v["false_rejects"]) <= 1, v["false_rejects"]
    for miss in v["false_rejects"]:
        assert miss["stage"] == "validate" and "ms per call" in miss["reason"], miss


def test_runs_are_a_function_of_seed_and_index():
    pool = fuzz_checker.seeds()
    a = [fuzz_checker.make_run(i, 3, pool, "/tmp/c") for i in range(12)]
    b = [fuzz_checker.make_run(i, 3, pool, "/tmp/c") for i in range(12)]
    c = [fuzz_checker.make_run(i, 4, pool, "/tmp/c") for i in range(12)]
    assert a == b and a != c
    assert [r.kind for r in a[:3]] == list(fuzz_checker.KINDS)
    assert all(r.label != "none" for r in a)


def test_the_harness_sees_an_escape_and_a_crash(monkeypatch, tmp_path):
    """A checker that lets the payload run (or raises) is caught by the harness."""
    import lesr_torchrl.codegen as codegen

    pool = fuzz_checker.seeds()
    run = fuzz_checker.make_run(2, 0, pool, str(tmp_path))
    assert run.kind == "payload"

    def leaky(answer, task, **kwargs):
        Path(run.canary).write_text("x")
        return codegen.Verdict(False, "validate", "rejected too late")

    monkeypatch.setattr(codegen, "check_answer", leaky)
    assert fuzz_checker._check(run, 5.0)["escaped"]

    def broken(answer, task, **kwargs):
        raise RecursionError("deep")

    monkeypatch.setattr(codegen, "check_answer", broken)
    assert "RecursionError" in fuzz_checker._check(run, 5.0)["crash"]

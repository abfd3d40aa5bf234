"""The run directory's layout and atomic writes."""

from __future__ import annotations

import json

import pytest

from lesr_torchrl import rundir
from lesr_torchrl.results import CandidateResult

__all__: list[str] = []


def test_layout_names(tmp_path):
    assert rundir.candidate_dir(tmp_path, 2, 5) == tmp_path / "iter_2" / "cand_5"
    assert rundir.candidate_key(2, 5) == "iter_2/cand_5"
    assert rundir.final_run_dir(tmp_path, "best", 3) == tmp_path / "final" / "best_seed3"
    assert rundir.final_key("baseline", 0) == "final/baseline_seed0"
    for it in (10, 2):
        for k in (11, 1):
            rundir.candidate_dir(tmp_path, it, k).mkdir(parents=True)
    assert [p.name for p in rundir.iteration_dirs(tmp_path)] == ["iter_2", "iter_10"]
    assert [p.name for p in rundir.candidate_dirs(tmp_path / "iter_2")] == ["cand_1", "cand_11"]


def test_write_text_leaves_no_temporary_file(tmp_path):
    path = rundir.write_text(tmp_path / "a" / "b.md", "x")
    assert path.read_text() == "x" and sorted(p.name for p in path.parent.iterdir()) == ["b.md"]
    rundir.write_json(tmp_path / "c.json", {"v": float("nan"), "t": (1, 2)})
    assert (tmp_path / "c.json").read_text() == '{\n  "v": NaN,\n  "t": [\n    1,\n    2\n  ]\n}\n'
    with pytest.raises(FileNotFoundError):
        rundir.read_json(tmp_path / "missing.json")
    assert rundir.read_json(tmp_path / "missing.json", default={}) == {}


def test_events_are_stamped_lines(tmp_path):
    rundir.append_event(tmp_path, {"event": "train_start", "key": "iter_0/cand_0"})
    rundir.append_event(tmp_path, {"event": "train_end", "key": "iter_0/cand_0"})
    lines = [json.loads(line) for line in (tmp_path / rundir.EVENTS).read_text().splitlines()]
    assert [e["event"] for e in lines] == ["train_start", "train_end"] and "time" in lines[0]


def test_write_result_writes_curve_and_record(tmp_path):
    r = CandidateResult(
        "Swimmer-v5", "td3", 0, score=1.0, spectral_norm=2.0, eval_curve=[(75, 0.5), (150, 1.25)]
    )
    path = rundir.write_result(tmp_path / "cand", r)
    assert CandidateResult.from_json(path.read_text()) == r
    assert (tmp_path / "cand" / rundir.CURVE).read_text() == "step,score\n75,0.5\n150,1.25\n"


def test_new_run_dir_refuses_a_run(tmp_path):
    out = rundir.new_run_dir(tmp_path / "run", "runs", "Swimmer-v5")
    (out / rundir.CONFIG).write_text("{}")
    with pytest.raises(FileExistsError, match="--resume"):
        rundir.new_run_dir(out, "runs", "Swimmer-v5")
    first = rundir.new_run_dir(None, tmp_path / "root", "Swimmer-v5")
    second = rundir.new_run_dir(None, tmp_path / "root", "Swimmer-v5")
    assert first != second and first.name.startswith("Swimmer-v5-")

"""The run directory's record types: each reads the JSON an earlier version wrote and
writes it back byte for byte, and the typed readers refuse a file that is not one."""

from __future__ import annotations

import json
import math

import pytest

from lesr_torchrl import rundir
from lesr_torchrl.codegen.types import CheckedCode
from lesr_torchrl.records import (
    ArmSummary,
    BestSummary,
    CheckRecord,
    FinalSummary,
    RaceRecord,
    RungRecord,
    TrainSummary,
)

CHECKED = CheckedCode("def revise_state(s): ...", "Swimmer-v5", 8, 10, 2, True, 3.5, 1.25)

# The files as the search wrote them before the records existed (dict literals in the
# loop and the race), one per kind and shape.
OLD_FILES = {
    "check accepted": (
        CheckRecord,
        {"accepted": True, "attempts": 2, "reasons": ["no code"], "checked": CHECKED.to_dict()},
    ),
    "check rejected": (CheckRecord, {"accepted": False, "attempts": 3, "reasons": ["a", "b"]}),
    "best found": (
        BestSummary,
        {
            "found": True,
            "iteration": 1,
            "sample": 0,
            "score": 31.5,
            "n_features": 2,
            "lipschitz": [0.5, float("nan")],
            "lipschitz_names": ["s[0] (tip_angle)", "updated_s[8]"],
            "source_dim": 8,
            "candidate_dir": "iter_1/cand_0",
        },
    ),
    "best none": (BestSummary, {"found": False, "reason": "no candidate trained successfully"}),
    "final": (
        FinalSummary,
        {
            "task": "Swimmer-v5",
            "metric": "return",
            "improvement_name": "RPI",
            "seeds": [0, 1],
            "n_final": 150,
            "search_steps": 600,
            "final_budget": "same",
            "baseline_steps": 150,
            "algo": "td3",
            "method": "lesr",
            "baseline": {"scores": [1.0, 3.0], "statuses": ["ok", "ok"], "mean": 2.0, "std": 1.0},
            "best": {"scores": [4.0, 4.0], "statuses": ["ok", "ok"], "mean": 4.0, "std": 0.0},
            "improvement": 100.0,
        },
    ),
    "final no best": (
        FinalSummary,
        {
            "task": "FetchPush",
            "metric": "success",
            "improvement_name": "PI",
            "seeds": [0],
            "n_final": 150,
            "search_steps": 0,
            "final_budget": "equal",
            "baseline_steps": 150,
            "algo": "sac",
            "method": "eureka",
            "baseline": {"scores": [0.1], "statuses": ["ok"], "mean": 0.1, "std": 0.0},
            "best": None,
            "improvement": float("nan"),
        },
    ),
    "race": (
        RaceRecord,
        {
            "schedule": "halving",
            "eta": 2,
            "budgets": [50, 100],
            "rungs": [
                {
                    "budget": 50,
                    "entered": ["iter_0/cand_0", "iter_0/cand_1"],
                    "scores": {"iter_0/cand_0": 1.5, "iter_0/cand_1": float("nan")},
                    "steps": {"iter_0/cand_0": 50, "iter_0/cand_1": 20},
                    "continued": ["iter_0/cand_0"],
                }
            ],
        },
    ),
    "train summary": (
        TrainSummary,
        {
            "task": "Hopper-v5",
            "algo": "ddpg",
            "code": "examples/hopper_pair.py",
            "seeds": [0],
            "scores": [48.2],
            "statuses": ["ok"],
            "score_mean": 48.2,
            "score_std": 0.0,
            "metric": "return",
        },
    ),
}


@pytest.mark.parametrize("name", list(OLD_FILES))
def test_an_old_file_reads_and_writes_back_byte_for_byte(name, tmp_path):
    cls, old = OLD_FILES[name]
    path = rundir.write_json(tmp_path / "old.json", old)
    before = path.read_bytes()
    record = cls.from_dict(json.loads(before))
    again = rundir.write_json(tmp_path / "new.json", record.to_dict())
    assert again.read_bytes() == before


def test_the_typed_readers_and_writers(tmp_path):
    cand = rundir.candidate_dir(tmp_path, 0, 1)
    check = CheckRecord(accepted=True, attempts=1, checked=CHECKED)
    rundir.write_check(cand, check)
    assert rundir.read_check(cand) == check and rundir.read_check(cand).checked == CHECKED
    best = BestSummary(found=True, iteration=0, sample=1, score=2.0, candidate_dir="iter_0/cand_1")
    rundir.write_best(tmp_path, best)
    assert rundir.read_best(tmp_path) == best
    assert json.loads((tmp_path / "best" / "summary.json").read_text())["sample"] == 1
    final = FinalSummary(task="Swimmer-v5", baseline=ArmSummary([1.0], ["ok"], 1.0, 0.0))
    rundir.write_final(tmp_path, final)
    read = rundir.read_final(tmp_path)
    assert read.best is None and read.baseline.mean == 1.0 and math.isnan(read.improvement)
    race = RaceRecord(budgets=[5, 10], rungs=[RungRecord(budget=5, entered=["a"])])
    rundir.write_race(rundir.iteration_dir(tmp_path, 0), race)
    assert rundir.read_race(rundir.iteration_dir(tmp_path, 0)) == race
    # a missing file: the default, else FileNotFoundError
    assert rundir.read_check(rundir.candidate_dir(tmp_path, 5, 5), default=None) is None
    with pytest.raises(FileNotFoundError):
        rundir.read_race(rundir.iteration_dir(tmp_path, 7))


def test_unknown_keys_are_ignored_and_missing_ones_take_their_default():
    final = FinalSummary.from_dict({"task": "Ant-v5", "a_later_field": 3, "baseline": {}})
    assert final.task == "Ant-v5" and final.best is None and final.seeds == []
    assert CheckRecord.from_dict({}) == CheckRecord()


@pytest.mark.parametrize(
    "text, message",
    [
        ("[1, 2]", "not a record \\(a JSON object\\), but list"),
        ('{"accepted": true, "checked": {"code": "x"}}', "not a record this version reads"),
    ],
)
def test_a_file_that_is_not_a_record_is_refused_in_one_line(tmp_path, text, message):
    cand = rundir.candidate_dir(tmp_path, 0, 0)
    cand.mkdir(parents=True)
    (cand / "check.json").write_text(text)
    with pytest.raises(ValueError, match=message) as info:
        rundir.read_check(cand)
    assert "check.json" in str(info.value) and "\n" not in str(info.value)

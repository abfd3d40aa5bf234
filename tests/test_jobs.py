"""The training job record, its task function, and the result of a call that ended
without one."""

from __future__ import annotations

import json

from lesr_torchrl.codegen.types import CheckedCode
from lesr_torchrl.executors import TaskFailure
from lesr_torchrl.jobs import TrainJob, failure_result, run_candidate
from lesr_torchrl.results import CandidateRecord

__all__: list[str] = []

_CHECKED = CheckedCode(
    code="def revise_state(s): ...",
    task_id="Swimmer-v5",
    source_dim=8,
    feature_dim=9,
    n_features=1,
    batched=True,
    warnings=("large values on an edge state",),
    max_call_s=0.001,
)


def test_train_job_round_trips_through_json():
    job = TrainJob(
        "Swimmer-v5",
        {"steps": 150, "seed": 0},
        checked=_CHECKED,
        task_files=("tasks.toml",),
        reward_components=True,
        stop_at=50,
        checkpoint="iter_0/cand_0/checkpoint.pt",
    )
    d = json.loads(json.dumps(job.to_dict()))
    assert sorted(d) == [
        "checked",
        "checkpoint",
        "config",
        "reward_components",
        "stop_at",
        "task",
        "task_def",
        "task_files",
    ]
    assert TrainJob.from_dict(d) == job
    # The form `lesr train` and the benchmarks build: keys may be missing.
    assert TrainJob.from_dict({"task": "Swimmer-v5", "checked": None}) == TrainJob("Swimmer-v5")


def test_checked_code_round_trips_as_check_json_holds_it():
    d = json.loads(json.dumps(_CHECKED.to_dict()))
    assert isinstance(d["warnings"], list)
    assert CheckedCode.from_dict(d) == _CHECKED


def test_run_candidate_never_raises():
    out = run_candidate(TrainJob("No-Such-Task-v0", config={"seed": 3}).to_dict())
    assert out["status"] == "failed" and out["seed"] == 3
    assert "No-Such-Task-v0" in out["error"]


def test_failure_result_keeps_the_reported_curve():
    config = {"seed": 2, "algo": "td3", "score_last": 2}
    died = failure_result(
        TaskFailure("died", "killed", -9), "Swimmer-v5", config, [(1, 1.0), (2, 3.0), (3, 5.0)]
    )
    assert (died.status, died.score, died.steps, died.seed) == ("failed", 4.0, 3, 2)
    hung = failure_result(TaskFailure("hung", "hung: no progress"), "Swimmer-v5", config)
    assert hung.status == "timeout" and hung.eval_curve == [] and hung.steps == 0


def test_candidate_record_dict_has_the_search_keys():
    invalid = CandidateRecord(iteration=1, sample=0, source_dim=8, error="no code block")
    assert list(invalid.to_dict()) == [
        "iteration", "sample", "code", "score", "status", "error", "lipschitz",
        "lipschitz_names", "source_dim", "n_features", "spectral_norm", "steps", "budget",
    ]  # fmt: skip
    trained = CandidateRecord(iteration=0, sample=1, status="ok", episode_stats={}, components={})
    assert list(trained.to_dict())[-4:] == ["episode_stats", "components", "steps", "budget"]
    assert CandidateRecord.from_dict(trained.to_dict()) == trained

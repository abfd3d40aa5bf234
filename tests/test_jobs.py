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
    out = run_candidate(TrainJob("No-Such-Task-v0", config={"seed": 3})).to_dict()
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
        "stopped_by",
    ]  # fmt: skip
    trained = CandidateRecord(iteration=0, sample=1, status="ok", episode_stats={}, components={})
    assert list(trained.to_dict())[-5:] == [
        "episode_stats", "components", "steps", "budget", "stopped_by",
    ]  # fmt: skip
    assert CandidateRecord.from_dict(trained.to_dict()) == trained


class _DyingExecutor:
    """An executor (the protocol's ``map``) whose second worker dies after reporting
    one evaluation, as a killed local worker does."""

    def map(self, fn, kwargs, *, on_progress=None, timeouts=None):
        assert timeouts == [None, 5.0]
        job = kwargs[0]["job"]
        yield 0, fn(job=job)
        on_progress(1, {"eval": [40, 2.5]})
        on_progress(1, {"steps": 41, "total": 80})
        yield 1, TaskFailure("died", "the worker process ended (killed by signal 9)", -9)


def test_run_jobs_gives_one_result_per_job_a_dead_worker_included():
    from lesr_torchrl.jobs import run_jobs

    jobs = [
        TrainJob("No-Such-Task-v0", config={"seed": 1, "algo": "td3"}),
        TrainJob("Swimmer-v5", config={"seed": 4, "algo": "sac", "score_last": 1}),
    ]
    seen = []
    out = dict(
        run_jobs(
            _DyingExecutor(),
            jobs,
            on_progress=lambda i, info: seen.append((i, info)),
            timeouts=[None, 5.0],
            prior_curves=[[], [(20, 1.0)]],
        )
    )
    assert out[0].status == "failed" and "No-Such-Task-v0" in out[0].error
    died = out[1]
    assert (died.status, died.task, died.algo, died.seed) == ("failed", "Swimmer-v5", "sac", 4)
    # the curve it continued, then what its worker reported before it died
    assert died.eval_curve == [(20, 1.0), (40, 2.5)] and died.score == 2.5 and died.steps == 40
    assert "signal 9" in died.error
    assert seen == [(1, {"eval": [40, 2.5]}), (1, {"steps": 41, "total": 80})]

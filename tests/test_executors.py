"""Executors: results, isolation of a dying worker, timeouts, progress, Ray."""

from __future__ import annotations

import os
import signal
import sys
import time

import pytest

from lesr_torchrl.executors import (
    InlineExecutor,
    LocalExecutor,
    RayExecutor,
    TaskFailure,
    make_executor,
)

__all__: list[str] = []


def _work(x: int, sleep: float = 0.0, progress=None) -> dict:
    start = time.time()
    if progress is not None:
        progress({"steps": x, "final": True})
    time.sleep(sleep)
    if x < 0:
        raise ValueError(f"negative input {x}")
    return {"x": x, "square": x * x, "pid": os.getpid(), "start": start, "end": time.time()}


def _die(x: int) -> dict:
    if x == 1:
        os.kill(os.getpid(), signal.SIGKILL)
    return {"square": x * x}


def _threads() -> int:
    import torch

    return torch.get_num_threads()


def test_inline_results_and_raised():
    out = dict(InlineExecutor().map(_work, [{"x": 3}, {"x": -1}, {"x": 4}]))
    assert out[0]["square"] == 9 and out[2]["square"] == 16
    assert isinstance(out[1], TaskFailure) and out[1].kind == "raised"
    assert "negative input -1" in out[1].error


def test_local_results_run_concurrently_in_separate_processes():
    ex = LocalExecutor(max_workers=2)
    events: list[tuple[int, dict]] = []
    kwargs = [{"x": i, "sleep": 1.5} for i in range(3)]
    out = dict(ex.map(_work, kwargs, on_progress=lambda i, info: events.append((i, info))))
    assert {i: out[i]["square"] for i in out} == {0: 0, 1: 1, 2: 4}
    pids = {out[i]["pid"] for i in out}
    assert len(pids) == 3 and os.getpid() not in pids  # a fresh process per call
    # Calls 0 and 1 run at the same time (two workers), call 2 starts after one ends.
    assert out[0]["start"] < out[1]["end"] and out[1]["start"] < out[0]["end"]
    assert out[2]["start"] >= min(out[0]["end"], out[1]["end"]) - 0.05
    # Every worker reported its start (with its pid) and its own progress message.
    started = {i: info["pid"] for i, info in events if info.get("event") == "started"}
    assert started == {i: out[i]["pid"] for i in out}
    assert sorted(info["steps"] for _, info in events if "steps" in info) == [0, 1, 2]


def test_local_worker_killed_fails_only_its_call():
    out = dict(LocalExecutor(max_workers=2).map(_die, [{"x": 0}, {"x": 1}, {"x": 2}]))
    assert out[0] == {"square": 0} and out[2] == {"square": 4}
    assert isinstance(out[1], TaskFailure) and out[1].kind == "died"
    assert out[1].exitcode == -signal.SIGKILL
    assert "signal 9" in out[1].error


def test_local_raised_and_timeout():
    ex = LocalExecutor(max_workers=2, timeout_s=4.0)
    t0 = time.monotonic()
    out = dict(ex.map(_work, [{"x": -2}, {"x": 5, "sleep": 60}]))
    assert time.monotonic() - t0 < 30
    assert out[0].kind == "raised" and "ValueError: negative input -2" in out[0].error
    assert out[1].kind == "timeout" and "4 s" in out[1].error


def test_local_one_torch_thread_per_worker():
    out = dict(LocalExecutor(max_workers=1).map(_threads, [{}]))
    assert out[0] == 1


def test_consumer_stopping_kills_running_workers():
    ex = LocalExecutor(max_workers=2)
    events: list[tuple[int, dict]] = []
    gen = ex.map(
        _work,
        [{"x": 1}, {"x": 2, "sleep": 60}],
        on_progress=lambda i, info: events.append((i, info)),
    )
    first_index, first = next(gen)
    assert first_index == 0 and first["square"] == 1
    gen.close()  # the driver stops (e.g. Ctrl-C): the sleeping worker must go
    pid = next(info["pid"] for i, info in events if i == 1 and info.get("event") == "started")
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)


def test_make_executor_names_and_error():
    assert make_executor("inline").name == "inline"
    assert make_executor("local", max_workers=3).max_workers == 3
    assert make_executor("ray", ray_address="auto").address == "auto"
    with pytest.raises(ValueError, match="local, ray, inline"):
        make_executor("slurm")


@pytest.mark.ray
def test_ray_executor_results_and_failures():
    ray = pytest.importorskip("ray")
    from ray import cloudpickle

    # The test module is not importable on Ray workers: ship its functions by value.
    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    started_here = not ray.is_initialized()
    if started_here:
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        ex = RayExecutor(num_cpus=1)
        out = dict(ex.map(_work, [{"x": 2}, {"x": -3}, {"x": 7}]))
        assert out[0]["square"] == 4 and out[2]["square"] == 49
        assert isinstance(out[1], TaskFailure) and out[1].kind == "raised"
        assert "negative input -3" in out[1].error
        died = dict(ex.map(_die, [{"x": 1}, {"x": 3}]))
        assert isinstance(died[0], TaskFailure) and died[0].kind == "died"
        assert died[1] == {"square": 9}
    finally:
        if started_here:
            ray.shutdown()

"""Long runs survive preemption: periodic checkpoints (the replay buffer's filled rows
only, at a local path or a URI), ``lesr train --resume`` after a SIGKILL, a worker
killed from outside retried from its checkpoint (local and Ray), and the Ray
executor's heartbeat."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from lesr_torchrl.checkpoint import (
    buffer_state,
    check_location,
    checkpoint_exists,
    checkpoint_uri,
    load_buffer_state,
    load_checkpoint,
    remove_checkpoint,
    save_checkpoint,
)
from lesr_torchrl.executors import LocalExecutor, TaskFailure
from lesr_torchrl.jobs import TrainJob, run_jobs
from lesr_torchrl.search import SearchConfig
from lesr_torchrl.train import TrainConfig, train
from lesr_torchrl.train_config import auto_checkpoint_every

__all__: list[str] = []

SWIMMER = "Swimmer-v5"


# ------------------------------------------------------------- the buffer's rows


def _buffer(capacity: int):
    from torchrl.data import LazyTensorStorage, ReplayBuffer

    return ReplayBuffer(storage=LazyTensorStorage(capacity), batch_size=8)


def _rows(n: int, start: int = 0):
    from tensordict import TensorDict

    x = torch.arange(start, start + n, dtype=torch.float32)
    return TensorDict(
        {
            "obs": x[:, None].expand(n, 11).clone(),
            ("next", "reward"): x[:, None],
            ("next", "done"): (x[:, None] % 7) == 0,
        },
        batch_size=[n],
    )


def _storage(rb):
    return rb.storage._storage  # the allocated rows (a test may look inside)


def test_a_buffer_checkpoint_holds_its_filled_rows_only(tmp_path):
    rb = _buffer(100_000)
    rb.extend(_rows(1000))
    state = buffer_state(rb)
    # The rows are the buffer's own memory, not a copy of it.
    rows = state["_storage"]["_storage"]["obs"]
    assert rows.shape[0] == 1000 and rows.data_ptr() == _storage(rb)["obs"].data_ptr()
    path = save_checkpoint(tmp_path / "b.pt", {"buffer": state})
    # 1000 of 100,000 rows: the file is the rows' size, not the allocation's.
    row_bytes = 11 * 4 + 4 + 1
    assert os.path.getsize(path) < 1000 * row_bytes * 2
    assert _storage(rb).batch_size[0] == 100_000  # the buffer itself untouched
    again = _buffer(100_000)
    load_buffer_state(again, load_checkpoint(path)["buffer"])
    assert len(again) == 1000 and again.write_count == rb.write_count
    assert (_storage(again)[:1000] == _storage(rb)[:1000]).all()
    # Both go on writing at the same place.
    for b in (rb, again):
        b.extend(_rows(10, start=5000))
    assert (_storage(again)[:1010] == _storage(rb)[:1010]).all()
    assert _storage(again).batch_size[0] == 100_000


def test_a_full_buffer_round_trips_with_its_cursor(tmp_path):
    rb = _buffer(100)
    rb.extend(_rows(250))  # wrapped twice and a half: the cursor is at 50
    path = save_checkpoint(tmp_path / "b.pt", {"buffer": buffer_state(rb)})
    again = _buffer(100)
    load_buffer_state(again, load_checkpoint(path)["buffer"])
    assert len(again) == 100 and (_storage(again) == _storage(rb)).all()
    for b in (rb, again):
        b.extend(_rows(3, start=900))
    assert (_storage(again) == _storage(rb)).all()
    assert _storage(rb)["next", "reward"][50:53].flatten().tolist() == [900.0, 901.0, 902.0]


# --------------------------------------------------------- checkpoints elsewhere


@pytest.mark.parametrize("kind", ["local", "file", "memory"])
def test_a_checkpoint_at_a_uri(tmp_path, kind):
    root = {
        "local": str(tmp_path / "remote"),
        "file": f"file://{tmp_path}/remote",
        "memory": f"memory://lesr-test-{os.getpid()}",
    }[kind]
    uri = checkpoint_uri(root, "run", "iter_0", "cand_1", "checkpoint.pt")
    assert not checkpoint_exists(uri)
    save_checkpoint(uri, {"frames": 7, "w": torch.arange(3.0)})
    assert checkpoint_exists(uri)
    state = load_checkpoint(uri)
    assert state["frames"] == 7 and state["w"].tolist() == [0.0, 1.0, 2.0]
    if kind != "memory":
        assert (tmp_path / "remote/run/iter_0/cand_1/checkpoint.pt").is_file()
        assert not list((tmp_path / "remote").rglob("*.tmp*"))  # written whole
    remove_checkpoint(uri)
    remove_checkpoint(uri)  # nothing there is fine
    assert not checkpoint_exists(uri)
    with pytest.raises(FileNotFoundError):
        load_checkpoint(uri)


def test_bad_checkpoint_locations_and_retries_are_refused_in_one_line():
    for bad, match in (
        ("nosuch://bucket/x", "Protocol not known: nosuch"),
        ("s3://bucket/x", "s3fs"),
        ("  ", "give a directory or a URI"),
    ):
        with pytest.raises(ValueError, match=match):
            check_location(bad)
        with pytest.raises(ValueError, match=match):
            SearchConfig(checkpoint_dir=bad)
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match="candidate_retries .* whole number >= 0"):
            SearchConfig(candidate_retries=bad)
    with pytest.raises(ValueError, match="checkpoint_every=-5: must be >= 0"):
        TrainConfig(checkpoint_every=-5)


def test_checkpoints_are_automatic_for_long_runs_only():
    from lesr_torchrl.tasks import get_task

    hopper = get_task("Hopper-v5")
    assert TrainConfig(steps=800_000).resolved(hopper).checkpoint_every == 50_000
    assert TrainConfig(steps=10_000).resolved(hopper).checkpoint_every == 0
    assert TrainConfig(steps=10_000, checkpoint_every=500).resolved(hopper).checkpoint_every == 500
    assert auto_checkpoint_every(199_999) == 0 and auto_checkpoint_every(200_000) == 50_000


# ------------------------------------------------- a killed training goes on


CFG = TrainConfig(
    steps=600, random_steps=100, eval_every=100, eval_episodes=1, seed=1, checkpoint_every=200
)


class _Killed(Exception):
    pass


@pytest.fixture(scope="module")
def killed_and_resumed(tmp_path_factory):
    """An uninterrupted run, and the same run stopped right after its second periodic
    checkpoint (as a SIGKILL would leave it), then continued from it."""
    d = tmp_path_factory.mktemp("periodic")
    whole = train("Hopper-v5", None, CFG)
    seen = []

    def kill_after_second(step: int) -> None:
        seen.append(step)
        if len(seen) == 2:
            raise _Killed()

    first = train("Hopper-v5", None, CFG, checkpoint=d / "c.pt", on_checkpoint=kill_after_second)
    mid = load_checkpoint(d / "c.pt")
    rest = train("Hopper-v5", None, CFG, checkpoint=d / "c.pt")
    return whole, first, mid, rest, seen


def test_periodic_checkpoints_change_nothing_and_a_killed_run_goes_on(killed_and_resumed):
    whole, first, mid, rest, seen = killed_and_resumed
    assert seen == [200, 400] and first.status == "failed"
    assert mid["frames"] == 400 and mid["run"]["segments"] == [[0, 400]]
    # Up to the checkpoint, the run that wrote checkpoints is the uninterrupted one.
    assert first.eval_curve == whole.eval_curve[:4]
    assert [s for s, _ in mid["run"]["eval_curve"]] == [100, 200, 300, 400]
    # It went on from step 400 (a new episode there), with one curve and one counter.
    assert rest.status == "ok" and rest.steps == 600
    assert rest.segments == [[0, 400], [400, 600]]
    assert rest.eval_curve[:4] == whole.eval_curve[:4]
    assert [s for s, _ in rest.eval_curve] == [100, 200, 300, 400, 500, 600]
    # Training steps counted once: 600 steps, 500 updates after the random phase.
    assert mid["run"]["updates"] == 300
    assert mid["buffer"]["_storage"]["_len"] == 400
    assert mid["buffer"]["_storage"]["_storage"]["joint_state"].shape[0] == 400


# ------------------------------------------------------- retries of the executor


def _marked(path: str, code: int, progress=None) -> dict:
    """Appends a line to ``path``; the first call dies by ``code`` (a signal)."""
    with open(path, "a") as f:
        f.write("x\n")
    calls = len(Path(path).read_text().splitlines())
    if code and (calls == 1 or code == signal.SIGKILL and "always" in path):
        os.kill(os.getpid(), code)
    return {"calls": calls}


def test_a_worker_killed_from_outside_is_called_again_and_a_crash_is_not(tmp_path):
    once, crash, always = (str(tmp_path / n) for n in ("once", "crash", "always"))
    events = []
    out = dict(
        LocalExecutor(max_workers=2).map(
            _marked,
            [
                {"path": once, "code": signal.SIGKILL},
                {"path": crash, "code": signal.SIGSEGV},
                {"path": always, "code": signal.SIGKILL},
            ],
            on_progress=lambda i, info: events.append((i, info)),
            retries=2,
        )
    )
    assert out[0] == {"calls": 2}  # killed once, then done
    assert isinstance(out[1], TaskFailure) and out[1].kind == "died" and not out[1].retryable
    assert len(Path(crash).read_text().splitlines()) == 1  # a segfault is its own: once
    assert isinstance(out[2], TaskFailure) and out[2].retryable
    assert len(Path(always).read_text().splitlines()) == 3  # 1 + 2 retries
    retries = [(i, info["attempt"]) for i, info in events if info.get("event") == "retry"]
    assert sorted(retries) == [(0, 1), (2, 1), (2, 2)]


def _killed_once(tmp_path, sig: int, when) -> tuple:
    """A 900-step training (a checkpoint every 300) on a local worker sent ``sig`` once
    ``when(info)`` holds for a progress report; its result and its retry events."""
    config = dict(
        steps=900, random_steps=100, eval_every=300, eval_episodes=1, checkpoint_every=300
    )
    job = TrainJob(SWIMMER, config=config, checkpoint=str(tmp_path / "cand" / "checkpoint.pt"))
    seen: list[dict] = []
    pids: list[int] = []

    def on_progress(index: int, info: dict) -> None:
        seen.append(info)
        if info.get("event") == "started":
            pids.append(info["pid"])
        if len(pids) == 1 and when(info):
            os.kill(pids[0], sig)
            pids.append(-1)  # sent once

    result = dict(run_jobs(LocalExecutor(1), [job], on_progress=on_progress, retries=2))[0]
    assert result.status == "ok", result.error
    return result, [i for i in seen if i.get("event") == "retry"]


def test_a_local_worker_sigkilled_mid_candidate_goes_on_from_its_checkpoint(tmp_path):
    # the OS's OOM killer, a preemption: SIGKILL right after the first checkpoint
    result, retry = _killed_once(tmp_path, signal.SIGKILL, lambda i: i.get("checkpoint") == 300)
    assert len(retry) == 1 and retry[0]["resumed_from"] == 300 and "signal 9" in retry[0]["error"]
    # It went on from step 300: the second process trained 300..900 only.
    assert result.steps == 900 and result.segments == [[0, 300], [300, 900]]
    assert [s for s, _ in result.eval_curve] == [300, 600, 900]


@pytest.mark.slow
def test_a_worker_sigtermed_saves_at_once_and_goes_on_from_there(tmp_path):
    """A preemption's notice (SIGTERM) mid-stretch: the worker writes its checkpoint at
    its next batch end and ends by SIGTERM, and the retry goes on from that step, not
    from the last periodic checkpoint."""
    result, retry = _killed_once(tmp_path, signal.SIGTERM, lambda i: i.get("steps", 0) >= 450)
    assert len(retry) == 1 and "SIGTERM" in retry[0]["error"]
    stopped = retry[0]["resumed_from"]
    assert 450 <= stopped < 600 and stopped % 50 == 0  # the batch end after the notice
    assert result.segments == [[0, stopped], [stopped, 900]]


# ------------------------------------------------ lesr train, SIGKILL, --resume


def _lesr(*args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "lesr_torchrl", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **kw,
    )


def _frames(path: Path) -> int:
    try:
        return int(load_checkpoint(path)["frames"])
    except (FileNotFoundError, ValueError):
        return 0


@pytest.mark.slow  # 41 s here; a SIGKILLed worker retried: kept in the default run
def test_lesr_train_killed_after_its_second_checkpoint_resumes_from_it(tmp_path):
    out = tmp_path / "run"
    flags = ["--steps", "2000", "--random-steps", "100", "--eval-every", "400"]
    flags += ["--eval-episodes", "1", "--checkpoint-every", "400", "--no-progress"]
    proc = _lesr("train", "--task", SWIMMER, "--out", str(out), *flags)
    ckpt = out / "seed_0" / "checkpoint.pt"
    deadline = time.monotonic() + 240
    while _frames(ckpt) < 800:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "no second checkpoint in 240 s"
        time.sleep(0.2)
    proc.send_signal(signal.SIGKILL)  # the driver alone: its worker dies with it
    proc.wait()
    time.sleep(3)
    killed_at = _frames(ckpt)
    stamp = ckpt.stat().st_mtime_ns
    time.sleep(3)
    assert ckpt.stat().st_mtime_ns == stamp, "a worker outlived its killed driver"
    assert not (out / "seed_0" / "result.json").exists()

    resumed = _lesr("train", "--resume", str(out), "--no-progress")
    stdout, stderr = resumed.communicate(timeout=300)
    assert resumed.returncode == 0, stderr
    assert f"resuming {out}: seeds 0 to train" in stderr
    result = json.loads((out / "seed_0" / "result.json").read_text())
    assert result["status"] == "ok" and result["steps"] == 2000
    assert result["segments"] == [[0, killed_at], [killed_at, 2000]]
    steps = [s for s, _ in result["eval_curve"]]
    assert steps == [400, 800, 1200, 1600, 2000]
    assert not ckpt.exists()  # the result is written: its checkpoint is gone
    assert json.loads((out / "summary.json").read_text())["statuses"] == ["ok"]
    # Resuming a finished run trains nothing.
    again = _lesr("train", "--resume", str(out), "--no-progress")
    _, stderr = again.communicate(timeout=120)
    assert again.returncode == 0 and "seeds (none) to train, 1 with a result" in stderr


@pytest.mark.slow
def test_lesr_train_terminated_writes_its_checkpoint_and_resumes(tmp_path):
    """A machine shutting down sends SIGTERM to every process: the run ends within
    seconds, each seed's checkpoint written where it stopped, and --resume goes on."""
    out = tmp_path / "run"
    flags = ["--steps", "1500", "--random-steps", "100", "--eval-every", "500"]
    flags += ["--eval-episodes", "1", "--checkpoint-every", "1000", "--no-progress"]
    proc = _lesr("train", "--task", SWIMMER, "--out", str(out), *flags, start_new_session=True)
    logs = out / "seed_0" / "logs"
    deadline = time.monotonic() + 240
    while not list(logs.rglob("score.csv")):  # past its first evaluation (step 500)
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "no evaluation in 240 s"
        time.sleep(0.2)
    t0 = time.monotonic()
    os.killpg(proc.pid, signal.SIGTERM)
    proc.communicate(timeout=60)
    assert proc.returncode != 0 and time.monotonic() - t0 < 20
    stopped = _frames(out / "seed_0" / "checkpoint.pt")
    assert 500 <= stopped < 1000  # saved on the notice, not at a periodic multiple
    resumed = _lesr("train", "--resume", str(out), "--no-progress")
    _, stderr = resumed.communicate(timeout=300)
    assert resumed.returncode == 0, stderr
    result = json.loads((out / "seed_0" / "result.json").read_text())
    assert result["steps"] == 1500 and result["segments"] == [[0, stopped], [stopped, 1500]]


@pytest.mark.parametrize(
    "argv, message",
    [
        (["train", "--resume", "NOWHERE"], "no train.json there"),
        (["train", "--resume", "NOWHERE", "--steps", "5"], "drop --steps"),
        (["train", "--resume", "NOWHERE", "--task", SWIMMER], "drop --task"),
        (["train", "--steps", "5"], "--task is required (or --resume DIR"),
        (["train", "--task", SWIMMER, "--candidate-retries", "-1"], "must be >= 0"),
        (["train", "--task", SWIMMER, "--workers", "0"], "--workers 0: must be >= 1"),
    ],
)
def test_lesr_train_resume_and_retry_flags_refuse_in_one_line(argv, message, tmp_path, capsys):
    from lesr_torchrl.cli import main

    argv = [a.replace("NOWHERE", str(tmp_path / "nowhere")) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "Traceback" not in err, err
    assert not (tmp_path / "nowhere").exists()


def test_lesr_train_into_a_run_directory_points_to_resume(tmp_path, capsys):
    from lesr_torchrl.cli import main

    (tmp_path / "train.json").write_text("{}")
    argv = ["train", "--task", SWIMMER, "--steps", "5", "--out", str(tmp_path)]
    assert main(argv) == 2
    assert f"continue it with --resume {tmp_path}" in capsys.readouterr().err
    (tmp_path / "train.json").write_text("[1, 2]")
    assert main(["train", "--resume", str(tmp_path)]) == 2
    assert "not a record" in capsys.readouterr().err


_DRIVER = """
from lesr_torchrl.search import SearchConfig, run_search
run_search(SearchConfig.from_dict({config!r}))
"""


@pytest.mark.slow  # 33 s here; a search resumed: tests/test_search.py
def test_a_search_killed_mid_candidate_resumes_each_from_its_checkpoint(tmp_path):
    from lesr_torchrl.search import resume

    run = tmp_path / "run"
    config = SearchConfig(
        task=SWIMMER,
        llm="offline",
        samples=2,
        iterations=1,
        n_small=1500,
        n_final=100,
        seeds=(0,),
        max_workers=2,
        out=str(run),
        train_overrides={
            "random_steps": 100,
            "eval_every": 300,
            "eval_episodes": 1,
            "checkpoint_every": 300,
        },
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", _DRIVER.format(config=config.to_dict())],
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    ckpts = [run / "iter_0" / f"cand_{k}" / "checkpoint.pt" for k in range(2)]
    deadline = time.monotonic() + 300
    try:
        while not all(_frames(c) >= 600 for c in ckpts):
            assert proc.poll() is None, "the driver ended before its candidates' checkpoints"
            assert time.monotonic() < deadline, "no second checkpoints in 300 s"
            time.sleep(0.2)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # driver and workers: nothing saved on the way
        proc.wait()
    at_kill = [_frames(c) for c in ckpts]
    assert not any((run / "iter_0" / f"cand_{k}" / "result.json").exists() for k in range(2))

    resume(run)

    for k, c in enumerate(at_kill):
        result = json.loads((run / "iter_0" / f"cand_{k}" / "result.json").read_text())
        assert result["status"] == "ok" and result["steps"] == 1500
        # the resumed process trained from the checkpoint on, not from zero
        assert result["segments"] == [[0, c], [c, 1500]]
    assert not list(run.rglob("checkpoint.pt"))
    assert json.loads((run / "final" / "summary.json").read_text())


# ------------------------------------------------------------------------- Ray


def _silent(progress=None) -> None:
    if progress is not None:
        progress({"steps": 1})
    time.sleep(120)  # stuck: no progress after the first report


@pytest.mark.ray
def test_a_hung_ray_task_is_stopped_by_the_heartbeat_not_the_wall_clock():
    ray = pytest.importorskip("ray")
    from ray import cloudpickle

    from lesr_torchrl.ray_executor import RayExecutor

    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    started_here = not ray.is_initialized()
    if started_here:
        ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
    try:
        events = []
        ex = RayExecutor(num_cpus=1, timeout_s=300, heartbeat_s=3)
        t0 = time.monotonic()
        out = dict(ex.map(_silent, [{}], on_progress=lambda i, info: events.append(info)))
        took = time.monotonic() - t0
        assert isinstance(out[0], TaskFailure) and out[0].kind == "hung", out
        assert "no progress for 3 s" in out[0].error
        assert took < 60  # the heartbeat's time (plus Ray's start), not the 300 s clock
        running = [e for e in events if e.get("event") == "running"]
        assert running and running[0]["node"]  # where it ran
        assert {"steps": 1} in events  # progress reaches the driver from a Ray task
    finally:
        if started_here:
            ray.shutdown()


@pytest.mark.ray
@pytest.mark.slow  # 45 s here: a two-node cluster
def test_a_ray_node_lost_mid_search_loses_no_candidate(tmp_path):
    """Two nodes on this machine (each candidate needs one CPU, each node has one);
    checkpoints under --checkpoint-dir (the stand-in for remote storage). The worker
    node is removed once its candidate wrote its second checkpoint: the search
    finishes, every candidate has a result, and the one that was on the lost node
    went on from its checkpoint on the other node."""
    ray = pytest.importorskip("ray")
    from ray.cluster_utils import Cluster

    from lesr_torchrl.search import run_search

    if ray.is_initialized():
        ray.shutdown()
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1})
    worker = cluster.add_node(num_cpus=1)
    ray.init(address=cluster.address, include_dashboard=False, log_to_driver=False)
    remote = tmp_path / "remote-checkpoints"
    run = tmp_path / "run"
    nodes: dict[str, str] = {}
    saved: dict[str, int] = {}
    lost: dict[str, int] = {}

    def hook(key: str, info: dict) -> None:
        if info.get("event") == "running":
            nodes[key] = info["node"]
        if "checkpoint" in info:
            saved[key] = info["checkpoint"]
        on_worker = [k for k, n in nodes.items() if n == worker.node_id and k.startswith("iter")]
        if not lost and on_worker and all(saved.get(k, 0) >= 600 for k in on_worker):
            for k in on_worker:
                assert list(remote.rglob("checkpoint.pt")), "checkpoints not where asked"
                lost[k] = saved[k]
            cluster.remove_node(worker)

    try:
        config = SearchConfig(
            task=SWIMMER,
            llm="offline",
            samples=2,
            iterations=1,
            n_small=1500,
            n_final=200,
            seeds=(0,),
            executor="ray",
            ray_address=cluster.address,
            checkpoint_dir=str(remote),
            out=str(run),
            train_overrides={
                "random_steps": 100,
                "eval_every": 300,
                "eval_episodes": 1,
                "checkpoint_every": 300,
            },
        )
        run_search(config, on_progress=hook)
    finally:
        ray.shutdown()
        cluster.shutdown()
    assert lost, f"no candidate ran on the worker node: {nodes}"
    events = [json.loads(line) for line in (run / "events.jsonl").read_text().splitlines()]
    starts = [e["key"] for e in events if e["event"] == "train_start"]
    assert sorted(starts) == sorted(set(starts))  # nothing started twice from zero
    retries = {e["key"]: e for e in events if e["event"] == "train_retry"}
    assert set(retries) == set(lost)
    for k in ("iter_0/cand_0", "iter_0/cand_1"):
        result = json.loads((run / k / "result.json").read_text())
        assert result["status"] == "ok" and result["steps"] == 1500, (k, result["error"])
        if k in lost:
            c = retries[k]["resumed_from"]
            assert c >= lost[k] and result["segments"] == [[0, c], [c, 1500]]
        else:
            assert result["segments"] == [[0, 1500]]
    assert json.loads((run / "final" / "summary.json").read_text())
    assert not list(run.rglob("checkpoint.pt")) and not list(remote.rglob("checkpoint.pt"))

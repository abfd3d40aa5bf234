"""Racing an iteration's candidates (``--schedule halving``): the schedule's arithmetic,
a training continued from its checkpoint (not restarted), the race on the smoke
budget (exact rung budgets, partial constants fed back with their steps), and a
resume after the driver is killed mid-rung, on the local and the Ray executors."""

from __future__ import annotations

import json
import os
import pickle
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from lesr_torchrl.checkpoint import load_checkpoint, save_checkpoint
from lesr_torchrl.cli import build_parser
from lesr_torchrl.commands.run import config_from_args
from lesr_torchrl.results import CandidateResult
from lesr_torchrl.search import SearchConfig, resume, run_search
from lesr_torchrl.search.racing import n_continuing, rung_budgets, survivors
from lesr_torchrl.train import TrainConfig, train

__all__: list[str] = []

ROOT = Path(__file__).resolve().parents[1]

# Hopper (untrained episodes end within tens of steps: cheap evaluations); K=4, rungs
# at 50, 100, 200 steps (eta 2, three rungs).
RACE = {
    "task": "Hopper-v5",
    "llm": "offline",
    "max_workers": 2,
    "samples": 4,
    "n_small": 200,
    "schedule": "halving",
    "train_overrides": {"random_steps": 40, "eval_every": 50},
}
BUDGETS = [50, 100, 200]


def race_config(out: Path, **changes) -> SearchConfig:
    return SearchConfig.from_preset("smoke", **{**RACE, "out": str(out), **changes})


def _json(path: Path):
    return json.loads(path.read_text())


def _events(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "events.jsonl").read_text().splitlines()]


def race_steps(record: dict) -> int:
    """Env steps a race.json says were trained: each entrant's steps at its last rung."""
    last: dict[str, int] = {}
    for rung in record["rungs"]:
        last.update({k: int(v) for k, v in rung["steps"].items()})
    return sum(last.values())


def _result(run_dir: Path, it: int, k: int) -> CandidateResult:
    return CandidateResult.from_json(
        (run_dir / f"iter_{it}" / f"cand_{k}" / "result.json").read_text()
    )


# ------------------------------------------------------------------- the schedule


def test_rung_budgets_and_survivors():
    assert rung_budgets(800_000, 2, 3) == [200_000, 400_000, 800_000]
    assert rung_budgets(800_000, 3, 3) == [88_889, 266_667, 800_000]
    assert rung_budgets(150, 2, 1) == [150]
    with pytest.raises(ValueError, match=r"larger --n-small than 2: the rungs would end at"):
        rung_budgets(2, 2, 3)
    assert [n_continuing(n, 2) for n in (6, 5, 3, 2, 1)] == [3, 2, 1, 1, 1]
    assert [n_continuing(n, 3) for n in (6, 4, 2)] == [2, 1, 1]
    nan = float("nan")
    scores = {"a": 1.0, "b": nan, "c": 3.0, "d": 1.0, "e": float("-inf")}
    assert survivors(scores, 2) == ["c", "a"]  # a tie goes to the earlier key
    assert survivors(scores, 9) == ["c", "a", "d"]  # failed ones never continue
    assert survivors({"a": nan}, 1) == []


def test_search_steps_of_the_schedule_brute_force():
    """K=6 at the defaults trains 2.75 budgets, not 6 (ratio <= 0.5), by counting."""
    for k, eta, rungs, ratio in ((6, 2, 3, 2.75 / 6), (4, 2, 3, 0.5), (6, 3, 2, (2 + 4 / 3) / 6)):
        budgets = rung_budgets(9_000, eta, rungs)
        alive, reached = list(range(k)), dict.fromkeys(range(k), 0)
        for r, b in enumerate(budgets):
            for c in alive:
                reached[c] = b
            alive = alive[: n_continuing(len(alive), eta)] if r < rungs - 1 else []
        assert sum(reached.values()) / (k * 9_000) == pytest.approx(ratio, rel=1e-3)


def test_config_and_flags_refuse_bad_values():
    for bad, match in (
        ({"schedule": "halve"}, "schedule='halve' is not one of full, halving"),
        ({"eta": 1}, "eta \\(--eta\\) must be a whole number >= 2"),
        ({"eta": 2.5}, "eta \\(--eta\\) must be a whole number >= 2"),
        ({"rungs": 0}, "rungs \\(--rungs\\) must be a whole number >= 1"),
        ({"schedule": "halving", "n_small": 2}, "larger --n-small"),
    ):
        with pytest.raises(ValueError, match=match):
            SearchConfig(**bad)
    SearchConfig(schedule="full", n_small=2)  # rungs only matter when racing
    args = build_parser().parse_args(
        ["run", "--preset", "smoke", "--schedule", "halving", "--eta", "3", "--rungs", "2"]
    )
    cfg = config_from_args(args)
    assert (cfg.schedule, cfg.eta, cfg.rungs) == ("halving", 3, 2)
    with pytest.raises(SystemExit):
        build_parser().parse_args(["run", "--schedule", "halfing"])


# ------------------------------------------------------- continuing one training

CFG = TrainConfig(steps=400, random_steps=100, eval_every=100, eval_episodes=1, seed=1)


@pytest.fixture(scope="module")
def continued(tmp_path_factory):
    """An uninterrupted run, and the same run stopped at 200 then continued to 400."""
    d = tmp_path_factory.mktemp("ckpt")
    whole = train("Hopper-v5", None, CFG)
    first = train("Hopper-v5", None, CFG, checkpoint=d / "c.pt", stop_at=200)
    mid = load_checkpoint(d / "c.pt")
    rest = train("Hopper-v5", None, CFG, checkpoint=d / "c.pt", stop_at=400)
    return whole, first, mid, rest, load_checkpoint(d / "c.pt"), d


def test_a_continued_training_is_one_training(continued):
    whole, first, mid, rest, end, _ = continued
    assert first.status == rest.status == "ok"
    # Up to the stop it is the uninterrupted run, value for value.
    assert first.eval_curve == whole.eval_curve[:2] and first.steps == 200
    assert first.segments == [[0, 200]] and whole.segments == [[0, 400]]
    # One curve, one counter: it went on from step 200, it did not start again.
    assert rest.eval_curve[:2] == first.eval_curve
    assert [s for s, _ in rest.eval_curve] == [100, 200, 300, 400]
    assert rest.steps == 400 and rest.segments == [[0, 200], [200, 400]]
    assert rest.episode_stats["train_episodes"] > first.episode_stats["train_episodes"]
    assert rest.wall_time_s > first.wall_time_s
    # The replay buffer kept every transition, the learner counted every update.
    assert mid["buffer"]["_storage"]["_len"] == 200 and end["buffer"]["_storage"]["_len"] == 400
    assert mid["run"]["updates"] == 100 and end["run"]["updates"] == 300
    assert mid["frames"] == 200 and end["frames"] == 400


def test_continuing_at_the_stop_trains_nothing(continued):
    *_, rest, _end, d = continued
    again = train("Hopper-v5", None, CFG, checkpoint=d / "c.pt", stop_at=400)
    assert again.eval_curve == rest.eval_curve and again.segments == rest.segments


def test_checkpoint_of_another_training_is_refused(continued, tmp_path):
    *_, d = continued
    with pytest.raises(ValueError, match=r"other settings \(lr\)"):
        train("Hopper-v5", None, TrainConfig(**{**CFG.__dict__, "lr": 1e-3}), checkpoint=d / "c.pt")
    with pytest.raises(ValueError, match="another task"):
        train("Walker2d-v5", None, CFG, checkpoint=d / "c.pt")
    # Wall-clock and memory limits may differ between rungs.
    ok = TrainConfig(**{**CFG.__dict__, "time_limit_s": 999.0, "memory_limit_mb": 9999.0})
    assert train("Hopper-v5", None, ok, checkpoint=d / "c.pt", stop_at=400).status == "ok"
    with pytest.raises(ValueError, match=r"stop_at=0: must be in 1..steps \(400\)"):
        train("Hopper-v5", None, CFG, stop_at=0)
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="not a readable training checkpoint"):
        train("Hopper-v5", None, CFG, checkpoint=bad)


class _Payload:
    def __reduce__(self):
        return (os.system, (f"touch {os.environ.get('LESR_TEST_MARK', '/tmp/lesr-pwned')}",))


def test_a_checkpoint_cannot_run_code(tmp_path, monkeypatch):
    mark = tmp_path / "ran"
    monkeypatch.setenv("LESR_TEST_MARK", str(mark))
    path = tmp_path / "evil.pt"
    path.write_bytes(pickle.dumps({"format": 1, "x": _Payload()}))
    with pytest.raises(ValueError, match="not a readable training checkpoint"):
        load_checkpoint(path)
    assert not mark.exists()
    save_checkpoint(tmp_path / "ok.pt", {"a": [1, 2]})
    assert load_checkpoint(tmp_path / "ok.pt")["a"] == [1, 2]


@pytest.mark.parametrize("algo", ["td3", "sac", "ppo"])
def test_learner_state_round_trip_continues_the_same_updates(algo):
    """Networks, targets and optimizer moments restored: the next update is the same."""
    from torchrl.data import Bounded

    from lesr_torchrl.objectives import make_parts

    spec = Bounded(-1.0, 1.0, shape=(2,))
    kwargs = dict(obs_key="obs", hidden=(8, 8), lr=1e-2, gamma=0.99)

    def build(seed):
        torch.manual_seed(seed)
        return make_parts(algo, 3, spec, **kwargs)

    def batch(parts, seed, n=16):
        from tensordict import TensorDict

        g = torch.Generator().manual_seed(seed)
        td = TensorDict(
            obs=torch.randn(n, 3, generator=g),
            action=torch.rand(n, 2, generator=g) * 2 - 1,
            next=TensorDict(
                obs=torch.randn(n, 3, generator=g),
                reward=torch.randn(n, 1, generator=g),
                terminated=torch.zeros(n, 1, dtype=torch.bool),
                done=torch.zeros(n, 1, dtype=torch.bool),
                truncated=torch.zeros(n, 1, dtype=torch.bool),
            ),
            batch_size=[n],
        )
        if algo == "ppo":
            with torch.no_grad():
                parts.collect_policy(td)
        return td

    def step(parts, seed, update):
        torch.manual_seed(100 + seed)
        if algo == "ppo":
            return parts.learn_batch(batch(parts, seed))
        return parts.learn(batch(parts, seed), update)[:2]

    learner = build(0)
    for u in (1, 2):
        step(learner, u, u)
    state = learner.state_dict()
    other = build(7)
    other.load_state_dict(state)
    for name, value in other.state_dict().items():
        if name.endswith("optimizer"):
            continue
        for key, tensor in value.items():
            assert torch.equal(tensor, state[name][key]), (name, key)
    a, b = step(learner, 3, 3), step(other, 3, 3)
    assert a == b or all(x == y or (x != x and y != y) for x, y in zip(a, b, strict=True))
    with pytest.raises(ValueError, match="parts"):
        other.load_state_dict({"actor": state[next(iter(state))]})


# ------------------------------------------------------------ a race end to end


@pytest.fixture(scope="module")
def race_run(tmp_path_factory) -> Path:
    return run_search(race_config(tmp_path_factory.mktemp("race") / "run"))


def test_race_trains_exactly_the_rung_budgets(race_run: Path):
    total = 0
    for it in range(2):
        race = _json(race_run / f"iter_{it}" / "race.json")
        assert race["budgets"] == BUDGETS and race["eta"] == 2
        entered = [len(r["entered"]) for r in race["rungs"]]
        assert entered == [4, 2, 1]
        for r, rung in enumerate(race["rungs"]):
            assert set(rung["steps"].values()) == {BUDGETS[r]}
            ranked = sorted(rung["scores"], key=lambda k: -rung["scores"][k])
            assert rung["continued"] == (ranked[: len(ranked) // 2] if r < 2 else [])
        steps = [_result(race_run, it, k).steps for k in range(4)]
        assert sorted(steps) == [50, 50, 100, 200]
        assert sum(steps) == race_steps(race) == 4 * 50 + 2 * 50 + 1 * 100
        total += sum(steps)
    final = _json(race_run / "final" / "summary.json")
    assert final["search_steps"] == total == 800  # the full schedule: 8 x 200 = 1600
    assert not list(race_run.rglob("checkpoint.pt"))  # deleted once each race ended
    report = (race_run / "report.md").read_text()
    assert "halving (eta 2; rungs end at 50, 100, 200)" in report
    assert "Env steps spent: the search 800" in report
    assert "to step 50: 4 trained, 2 continued" in report
    assert report.count("| 50 (stopped by the race) |") == 4  # two per iteration
    assert report.count("| 100 (stopped by the race) |") == 2


def test_race_continues_its_candidates(race_run: Path):
    for it in range(2):
        race = _json(race_run / f"iter_{it}" / "race.json")
        winner = int(race["rungs"][2]["entered"][0].rsplit("_", 1)[1])
        result = _result(race_run, it, winner)
        assert result.segments == [[0, 50], [50, 100], [100, 200]]
        assert [s for s, _ in result.eval_curve] == [50, 100, 150, 200]
        # Its rung scores are points of its one curve (score_last=5: the running mean).
        curve = [v for _, v in result.eval_curve]
        for r, rung in enumerate(race["rungs"]):
            head = curve[: r + 1 if r < 2 else 4]
            assert rung["scores"][f"iter_{it}/cand_{winner}"] == pytest.approx(
                sum(head) / len(head)
            )
        starts = [
            (e["key"], e.get("stop_at")) for e in _events(race_run) if e["event"] == "train_start"
        ]
        assert len(starts) == len(set(starts))  # no rung trained twice
    best = _json(race_run / "best" / "summary.json")
    best_result = _result(race_run, best["iteration"], best["sample"])
    assert best_result.steps == 200  # chosen among the candidates trained to N_small


def test_race_feeds_partial_constants_with_their_steps(race_run: Path):
    from lesr_torchrl.prompts import format_value

    text = (race_run / "iter_0" / "feedback.md").read_text()
    race = _json(race_run / "iter_0" / "race.json")
    for k in range(4):
        result = _result(race_run, 0, k)
        if result.steps < 200:
            assert f"Trained {result.steps} of 200 env steps: the race stopped it there" in text
            assert f"Policy performance at step {result.steps} " in text
        assert format_value(result.score) in text
        for value in result.lipschitz:  # partial constants, shown
            assert format_value(value) in text
    assert text.count("the race stopped it there") == 3
    assert text.count("Final policy performance (mean episode return)") == 1
    assert sum(len(r["continued"]) for r in race["rungs"]) == 3
    # The next iteration's prompt says the same of the history.
    transcript = [
        json.loads(line) for line in (race_run / "llm_transcript.jsonl").read_text().splitlines()
    ]
    later = [r for r in transcript if "Iteration 0" in r["messages"][0]["content"]]
    assert later and "stopped by the race" in later[0]["messages"][0]["content"]


# ---------------------------------------------------------- killed mid-rung


_DRIVER = """
from lesr_torchrl.search import SearchConfig, run_search
if __name__ == "__main__":
    run_search(SearchConfig.from_dict({config!r}))
"""


def _wait_for_rung(run_dir: Path, proc, stop_at: int, deadline_s: float = 240) -> None:
    deadline = time.monotonic() + deadline_s
    while True:
        events = (
            (run_dir / "events.jsonl").read_text() if (run_dir / "events.jsonl").exists() else ""
        )
        if f'"stop_at": {stop_at}' in events:
            return
        assert proc is None or proc.poll() is None, "the driver ended before the rung"
        assert time.monotonic() < deadline, "the rung did not start in time"
        time.sleep(0.05)


def _check_resumed(run_dir: Path, reference: Path) -> None:
    starts = [(e["key"], e.get("stop_at")) for e in _events(run_dir) if e["event"] == "train_start"]
    ends = {}
    for e in _events(run_dir):
        if e["event"] == "train_end":
            ends[e["key"]] = ends.get(e["key"], 0) + 1
    # Rung 0 (finished before the kill) trained once per candidate; the rung in flight
    # may have started twice, from its checkpoint; nothing else repeated.
    for k in range(4):
        assert starts.count((f"iter_0/cand_{k}", 50)) == 1
    assert all(starts.count(s) <= 2 for s in starts)
    for it in range(2):
        assert _json(run_dir / f"iter_{it}" / "race.json") == _json(
            reference / f"iter_{it}" / "race.json"
        )
        for k in range(4):
            a, b = _result(run_dir, it, k), _result(reference, it, k)
            assert (a.segments, a.eval_curve, a.lipschitz) == (
                b.segments,
                b.eval_curve,
                b.lipschitz,
            )
    final, ref = (
        _json(run_dir / "final" / "summary.json"),
        _json(reference / "final" / "summary.json"),
    )
    assert final["best"]["scores"] == ref["best"]["scores"]
    assert final["search_steps"] == ref["search_steps"] == 800


@pytest.mark.slow  # 38 s here; a search resumed: tests/test_search.py
def test_driver_killed_mid_rung_then_resumed(tmp_path: Path, race_run: Path):
    run_dir = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-c", _DRIVER.format(config=race_config(run_dir).to_dict())],
        cwd=ROOT,
        start_new_session=True,  # driver and workers die together
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        _wait_for_rung(run_dir, proc, 100)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    race = json.loads((run_dir / "iter_0" / "race.json").read_text())
    assert len(race["rungs"]) == 1  # killed during the second rung
    assert list((run_dir / "iter_0").glob("cand_*/checkpoint.pt"))

    resume(run_dir)

    _check_resumed(run_dir, race_run)
    assert not list(run_dir.rglob("checkpoint.pt"))


@pytest.mark.ray
@pytest.mark.slow  # the local executor's resume mid-rung (above) is in the default run
def test_ray_driver_interrupted_mid_rung_then_resumed(tmp_path: Path, race_run: Path):
    ray = pytest.importorskip("ray")
    started_here = not ray.is_initialized()
    if started_here:
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    run_dir = tmp_path / "run"
    seen: list[str] = []

    def hook(key: str, info: dict) -> None:
        # The second rung's trainings were sent to Ray: let them start, then stop the
        # driver as Ctrl-C does (the executor cancels the tasks in flight).
        events = (run_dir / "events.jsonl").read_text()
        if info.get("event") == "submitted" and '"stop_at": 100' in events and not seen:
            seen.append(key)
            time.sleep(2.0)
            raise KeyboardInterrupt

    try:
        with pytest.raises(KeyboardInterrupt) as err:
            run_search(race_config(run_dir, executor="ray"), on_progress=hook)
        assert "lesr run --resume" in "".join(err.value.__notes__)
        assert seen and len(_json(run_dir / "iter_0" / "race.json")["rungs"]) == 1
        resume(run_dir)
    finally:
        if started_here:
            ray.shutdown()
    _check_resumed(run_dir, race_run)
    assert _json(run_dir / "config.json")["executor"] == "ray"

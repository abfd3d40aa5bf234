"""Tests of one training run on real envs: each algorithm on Swimmer and FetchPush with
and without a pair, time-limit truncation against termination, success termination,
reproducibility, divergence, timeout, and the ``lesr train`` command."""

from __future__ import annotations

import dataclasses
import json
import math

import gymnasium as gym
import numpy as np
import pytest
import torch

from lesr_torchrl.codegen import check_code
from lesr_torchrl.tasks import StateDim, SuccessRule, Task, get_task, register_task
from lesr_torchrl.train import TrainConfig, save_result, train

__all__: list[str] = []

# a generic pair: one extra feature, a small intrinsic reward (valid for any task)
PAIR = """
import numpy as np

def revise_state(s):
    return np.concatenate([s, [float(np.tanh(s).sum()), float(np.abs(s).max())]])

def intrinsic_reward(updated_s):
    return -0.1 * abs(float(updated_s[-2]))
"""

# Swimmer-v5 with 50-step episodes, so that a few hundred steps hold whole episodes
SWIMMER = "Swimmer-v5-test50"
FETCH = "FetchPush"


def _tiny(algo: str, **kw) -> TrainConfig:
    base = dict(
        algo=algo,
        steps=200,
        random_steps=100,
        eval_every=100,
        eval_episodes=1,
        raise_errors=True,
        hidden=(32, 32),
    )
    if algo == "ppo":
        base.update(batch_size=100, ppo_minibatch=50, ppo_epochs=2, random_steps=0)
    base.update(kw)
    return TrainConfig(**base)


@pytest.fixture(scope="module", autouse=True)
def _tasks():
    register_task(
        dataclasses.replace(get_task("Swimmer-v5"), id=SWIMMER, max_episode_steps=50),
        overwrite=True,
    )
    _register_chain()


@pytest.fixture(scope="module")
def pairs():
    out = {}
    for task in (SWIMMER, FETCH):
        verdict = check_code(PAIR, task)
        assert verdict.accepted, verdict.reason
        out[task] = verdict.checked
    return out


def _check_record(r, task, *, with_pair: bool, steps: int):
    assert r.status == "ok", r.error
    assert r.steps == steps
    assert [s for s, _ in r.eval_curve] == [100, 200]
    assert all(math.isfinite(v) for _, v in r.eval_curve)
    assert r.score == pytest.approx(np.mean([v for _, v in r.eval_curve]))
    t = get_task(task)
    n_extra = 2 if with_pair else 0
    assert len(r.lipschitz) == t.source_dim + n_extra == len(r.lipschitz_names)
    assert r.lipschitz_source_dim == t.source_dim
    assert all(math.isfinite(v) and v >= 0 for v in r.lipschitz)
    assert math.isfinite(r.spectral_norm) and r.spectral_norm > 0
    assert r.nonfinite_counts["loss"] == 0
    stats = r.episode_stats
    assert stats["train_episodes"] >= 1
    assert len(stats["train_extrinsic_returns"]) == stats["train_episodes"]
    intrinsic = np.array(stats["train_intrinsic_returns"])
    assert (np.abs(intrinsic) > 0).all() if with_pair else (intrinsic == 0).all()
    if t.metric == "success":
        assert 0.0 <= r.score <= 1.0
        assert {"train_successes", "train_success_rate"} <= stats.keys()
    assert r.wall_time_s > 0 and r.config["algo"] == r.algo


@pytest.mark.parametrize("algo", ["td3", "sac", "ppo"])
@pytest.mark.parametrize("task", [SWIMMER, FETCH])
def test_each_algorithm_trains_with_and_without_pair(algo, task, pairs):
    base = train(task, None, _tiny(algo))
    _check_record(base, task, with_pair=False, steps=200)
    assert base.config["mode"] == "baseline"
    lesr = train(task, pairs[task], _tiny(algo))
    _check_record(lesr, task, with_pair=True, steps=200)
    assert lesr.lipschitz_names[-2:] != base.lipschitz_names[-2:]


def test_stock_loss_runs_torchrl_td3loss_unchanged():
    r = train(SWIMMER, None, _tiny("td3", loss="stock"))
    _check_record(r, SWIMMER, with_pair=False, steps=200)
    assert r.config["loss"] == "stock"


def test_same_seed_same_curve_other_seed_other_curve():
    cfg = _tiny("td3", steps=200, eval_every=100)
    a, b = train(SWIMMER, None, cfg), train(SWIMMER, None, cfg)
    assert a.eval_curve == b.eval_curve
    assert a.lipschitz == b.lipschitz
    assert a.episode_stats["train_extrinsic_returns"] == b.episode_stats["train_extrinsic_returns"]
    c = train(SWIMMER, None, dataclasses.replace(cfg, seed=1))
    assert c.eval_curve != a.eval_curve


def test_every_evaluation_plays_the_same_start_states():
    # no update before step 150: the deterministic policy is the same at each of the
    # three evaluations, so with the eval env reseeded (Fujimoto's eval_policy) the
    # three scores are equal; the start states differ between episodes of one eval
    r = train(SWIMMER, None, _tiny("td3", steps=150, random_steps=150, eval_every=50,
                                   eval_episodes=2))  # fmt: skip
    scores = [s for _, s in r.eval_curve]
    assert len(scores) == 3 and scores[0] == scores[1] == scores[2]
    assert r.episode_stats["eval_extrinsic_return"] != 0.0


def test_infinite_learning_rate_ends_as_diverged():
    r = train(SWIMMER, None, _tiny("td3", lr=float("inf"), raise_errors=False))
    assert r.status == "diverged"
    assert 100 < r.diverged_step <= 200  # after the random phase, when updates start
    assert r.nonfinite_counts["loss"] == 1
    assert "non-finite" in r.error


def test_wall_clock_limit_ends_as_timeout_with_partial_result():
    cfg = _tiny("td3", steps=5000, random_steps=100, time_limit_s=3.0, raise_errors=False)
    r = train(SWIMMER, None, cfg)
    assert r.status == "timeout"
    assert 0 < r.steps < 5000
    # the evaluations made before the limit are kept (none is added past the limit)
    assert r.eval_curve and r.eval_curve[-1][0] <= r.steps
    assert r.score == pytest.approx(np.mean([v for _, v in r.eval_curve][-5:]))
    assert r.wall_time_s < 3.0 + 2.0


def test_rejected_code_is_invalid_not_raised():
    r = train(SWIMMER, "def revise_state(s):\n    import os\n    return s\n", _tiny("td3"))
    assert r.status == "invalid" and r.steps == 0 and r.error


def test_save_result_round_trip(tmp_path):
    r = train(SWIMMER, None, _tiny("td3", steps=100, random_steps=100, eval_every=0))
    path = save_result(r, tmp_path)
    back = type(r).from_json(path.read_text())
    assert back.eval_curve == r.eval_curve and back.status == "ok"
    lines = (tmp_path / "curve.csv").read_text().splitlines()
    assert lines[0] == "step,score" and len(lines) == 1 + len(r.eval_curve)


# ---------------------------------------------------------------- a chain env
class ChainEnv(gym.Env):
    """``pos`` counts the steps of an episode; obs ``[pos, episode % 2]``; reward 1.

    Odd episodes terminate when ``pos == 3``; even ones run into the 4-step time limit
    (truncation). ``info["reached"]`` is true at ``pos == 2`` of odd episodes.
    """

    observation_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float64)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def __init__(self):
        self.episode = -1
        self.pos = 0

    def _obs(self):
        return np.array([self.pos, self.episode % 2], dtype=np.float64)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if seed is not None:  # seeded: the episode stream starts again (as gymnasium's)
            self.episode = -1
        self.episode += 1
        self.pos = 0
        return self._obs(), {"reached": False}

    def step(self, action):
        self.pos += 1
        terminated = self.episode % 2 == 1 and self.pos == 3
        reached = self.episode % 2 == 1 and self.pos == 2
        return self._obs(), 1.0, terminated, False, {"reached": reached}


def _register_chain():
    if "LesrTestChain-v0" not in gym.registry:
        gym.register("LesrTestChain-v0", entry_point=ChainEnv, max_episode_steps=4)
    dims = (
        StateDim(0, "pos", "steps taken in the episode", ""),
        StateDim(1, "odd", "1 in odd episodes (they terminate at pos 3)", ""),
    )
    register_task(
        Task(id="Chain", env_id="LesrTestChain-v0", description="a test chain", dims=dims,
             action_dim=1, max_episode_steps=4),
        overwrite=True,
    )  # fmt: skip
    register_task(
        Task(id="ChainSuccess", env_id="LesrTestChain-v0", description="a test chain",
             dims=dims, action_dim=1, max_episode_steps=4, metric="success",
             success=SuccessRule(kind="info", info_key="reached"), family="robotics"),
        overwrite=True,
    )  # fmt: skip


def test_truncation_bootstraps_termination_does_not():
    from lesr_torchrl.objectives import make_td3
    from lesr_torchrl.train import _make_collector
    from lesr_torchrl.transforms import make_env

    env = make_env("Chain", mode="baseline", seed=0)
    parts = make_td3(2, env.action_spec, obs_key="joint_state", hidden=(8,))
    collector = _make_collector(env, parts.exploration_policy, 7, 14, 7)
    batch = torch.cat(list(collector)).reshape(-1)
    collector.shutdown()
    pos = batch["joint_state"][:, 0]
    nxt = batch["next"]
    next_pos = nxt["joint_state"][:, 0]
    odd = batch["joint_state"][:, 1] == 1
    term, trunc = nxt["terminated"][:, 0], nxt["truncated"][:, 0]
    # episodes alternate: odd ones terminate after 3 steps, even ones are truncated
    # after 4 (which comes first depends on the resets the env made when built)
    odd_ep, even_ep = [0, 1, 2], [0, 1, 2, 3]
    first, second = (odd_ep, even_ep) if bool(odd[0]) else (even_ep, odd_ep)
    assert pos.tolist() == first + second + first + second
    assert next_pos.tolist() == [p + 1 for p in pos.tolist()]  # the true final obs
    assert torch.equal(term, odd & (next_pos == 3))
    assert torch.equal(trunc, ~odd & (next_pos == 4))
    # the targets: terminated transitions stop at r, truncated ones add gamma * Q'
    torch.manual_seed(0)
    stock = make_td3(2, env.action_spec, obs_key="joint_state", hidden=(8,), loss="stock").loss
    _, meta = stock.value_loss(batch.clone())
    y = meta["target_value"]
    r = nxt["reward"][:, 0]
    assert torch.equal(y[term], r[term])
    assert (y[trunc] != r[trunc]).all() and (y[~term] != r[~term]).all()
    env.close()


def test_pair_breaking_during_training_ends_as_failed_with_its_error():
    code = """
import numpy as np

def revise_state(s):
    if s[0] > 3.5:
        raise ValueError("the chain ran past its end")
    return np.concatenate([s, [s[0] * 2.0]])

def intrinsic_reward(updated_s):
    return 0.0
"""
    verdict = check_code(code, "Chain")  # validation states stop at pos 3: accepted
    assert verdict.accepted, verdict.reason
    cfg = _tiny("td3", steps=40, random_steps=20, eval_every=20, hidden=(8,), batch_size=8)
    r = train("Chain", verdict.checked, dataclasses.replace(cfg, raise_errors=False))
    # the first truncated step reaches pos 4 (within the first 20 steps)
    assert r.status == "failed"
    assert "revise_state failed on state [4. 0.]" in r.error
    assert "the chain ran past its end" in r.error


def test_success_terminates_the_episode_and_is_counted():
    r = train("ChainSuccess", None, _tiny("td3", steps=60, random_steps=30, eval_every=30,
                                          eval_episodes=6, hidden=(8,), batch_size=16))  # fmt: skip
    assert r.status == "ok", r.error
    stats = r.episode_stats
    # odd episodes succeed at their 2nd step and end there (instead of running to the
    # termination at pos 3); even ones are truncated after 4 steps: 60 steps are 10
    # pairs of episodes (2 + 4 steps), 10 of the 20 successful
    assert stats["train_episodes"] == 20
    assert stats["train_successes"] == 10
    assert stats["train_success_rate"] == pytest.approx(0.5)
    assert max(stats["train_extrinsic_returns"]) == 4.0  # truncated at 4 steps
    assert min(stats["train_extrinsic_returns"]) == 2.0  # ended by the success
    # the eval env plays 6 alternating episodes per evaluation: 3 succeed
    assert [s for _, s in r.eval_curve] == pytest.approx([0.5, 0.5])


# ---------------------------------------------------------------- the command
def test_lesr_train_command_writes_one_record_per_seed(tmp_path, capsys):
    from lesr_torchrl.cli import main

    code = tmp_path / "pair.py"
    code.write_text(PAIR)
    out = tmp_path / "out"
    rc = main(
        ["train", "--task", SWIMMER, "--code", str(code), "--steps", "100", "--seeds", "0", "1",
         "--random-steps", "50", "--eval-every", "50", "--eval-episodes", "1", "--hidden", "16",
         "--batch-size", "32", "--out", str(out), "--no-progress"]
    )  # fmt: skip
    assert rc == 0
    for seed in (0, 1):
        rec = json.loads((out / f"seed_{seed}" / "result.json").read_text())
        assert rec["status"] == "ok" and rec["seed"] == seed and rec["config"]["batch_size"] == 32
        assert rec["config"]["random_steps"] == 50 and len(rec["eval_curve"]) == 2
        assert (out / f"seed_{seed}" / "curve.csv").exists()
        assert (out / f"seed_{seed}" / "logs" / "scalars" / "eval" / "score.csv").exists() or any(
            (out / f"seed_{seed}" / "logs").rglob("*.csv")
        )
    summary = json.loads((out / "summary.json").read_text())
    assert summary["score_mean"] == pytest.approx(np.mean(summary["scores"]))
    assert "±" in capsys.readouterr().out


def test_lesr_train_command_refuses_rejected_code(tmp_path, capsys):
    from lesr_torchrl.cli import main

    bad = tmp_path / "answer.md"
    bad.write_text("I could not write the functions, sorry.")
    rc = main(["train", "--task", SWIMMER, "--code", str(bad), "--out", str(tmp_path / "o")])
    assert rc == 2
    assert "rejected" in capsys.readouterr().err


def test_ppo_clips_actions_for_the_env_only():
    from torchrl.envs.transforms import ClipTransform

    from lesr_torchrl.objectives import make_ppo
    from lesr_torchrl.train import _make_collector
    from lesr_torchrl.transforms import make_env

    env = make_env(SWIMMER, mode="baseline", seed=0)
    torch.manual_seed(0)
    parts = make_ppo(8, env.action_spec, obs_key="joint_state", hidden=(8,))
    env.append_transform(
        ClipTransform(in_keys_inv=["action"], out_keys_inv=["action"], low=-1.0, high=1.0)
    )
    collector = _make_collector(env, parts.actor, 50, 50, 0)
    batch = next(iter(collector))
    collector.shutdown()
    # the Gaussian sample (std 1 at init) leaves the box; the batch keeps it unclipped
    assert batch["action"].abs().max() > 1.0
    log_prob = parts.actor.get_dist(batch).log_prob(batch["action"])
    torch.testing.assert_close(log_prob, batch["action_log_prob"], rtol=1e-5, atol=1e-5)


def test_collector_acts_with_the_parameters_the_optimizer_trains():
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from lesr_torchrl.objectives import make_td3
    from lesr_torchrl.train import _make_collector
    from lesr_torchrl.transforms import make_env, policy_key

    env = make_env(SWIMMER, None, mode="baseline", seed=0)
    key = policy_key("baseline")
    parts = make_td3(env.observation_spec[key].shape[-1], env.action_spec, obs_key=key,
                     hidden=(8,))  # fmt: skip
    collector = _make_collector(env, parts.exploration_policy, 10, 20, 0)
    batch = next(iter(collector))
    td = batch[:1].clone()
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        before = collector.policy(td.clone())["action"]
        for p in parts.actor_optimizer.param_groups[0]["params"]:
            p.add_(0.5)  # what an optimizer step does to the loss's actor parameters
        after = collector.policy(td.clone())["action"]
        assert not torch.equal(before, after)
        assert torch.equal(after, parts.actor(td.clone())["action"])
    collector.shutdown()


@pytest.mark.parametrize("task_id", [SWIMMER, "ChainSuccess"])
def test_evaluation_plays_the_episodes_rollout_plays(task_id):
    """The sequential reference of the evaluation sums what one env.rollout per episode
    returns, episode by episode (same start states after the same seed), with a pair
    (intrinsic reward) and on a success-rate task; the batched evaluation train() plays
    gives the same episodes (tests/test_episodes.py: exactly, for a batch-invariant
    policy)."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from lesr_torchrl.objectives import make_td3
    from lesr_torchrl.tasks import get_task
    from lesr_torchrl.transforms import make_env, make_eval_env, policy_key
    from lesr_torchrl.transforms.episodes import play_episodes, play_episodes_sequential

    task = get_task(task_id)
    code = check_code(PAIR, task).checked if task_id == SWIMMER else None
    mode = "lesr" if code is not None else "baseline"
    # two identical envs: the test chain keeps an episode counter across seeds
    env, env2 = (make_env(task, code, mode=mode, seed=0) for _ in range(2))
    key = policy_key(mode)
    torch.manual_seed(0)
    actor = make_td3(env.observation_spec[key].shape[-1], env.action_spec, obs_key=key,
                     hidden=(8,)).actor  # fmt: skip
    success = task.metric == "success"
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        played = play_episodes_sequential(env, actor, 3, success, seed=3)
        batch = make_eval_env(task, code, mode=mode, episodes=2)
        batched = play_episodes(batch, actor, 3, success, seed=3)
        env2.set_seed(3)
        expected = []
        for _ in range(3):
            nxt = env2.rollout(100_000, actor, break_when_any_done=True).get("next")
            expected.append(
                (
                    float(nxt["extrinsic_reward"].sum()),
                    float(nxt["intrinsic_reward"].sum()),
                    float(nxt["success"].max()) if success else 0.0,
                )
            )
    flat = [v for row in played for v in row]
    assert flat == pytest.approx([v for row in expected for v in row], rel=1e-5, abs=1e-6)
    assert [v for row in batched for v in row] == pytest.approx(flat, rel=1e-4, abs=1e-5)
    assert len({round(e, 4) for e, _, _ in expected}) > 1 or success  # distinct episodes
    if code is not None:
        assert all(i != 0.0 for _, i, _ in played)


def test_stock_env_trains_the_same_run_as_the_fused_one():
    """TrainConfig.fused=False (torchrl's GymWrapper, TransformedEnv, CatTensors,
    RewardSum) trains, evaluates and monitors to the same result, value for value."""
    task = get_task("Hopper-v5")
    code = check_code(PAIR, task).checked
    results = [
        train(
            task,
            code,
            _tiny("td3", steps=300, random_steps=150, eval_every=150, eval_episodes=3, fused=fused),
        )  # fmt: skip
        for fused in (True, False)
    ]
    fused, stock = (dataclasses.asdict(r) for r in results)
    assert fused["status"] == stock["status"] == "ok", (fused["error"], stock["error"])
    for key in ("eval_curve", "score", "lipschitz", "spectral_norm", "nonfinite_counts", "steps"):
        assert fused[key] == stock[key], key
    assert (
        fused["episode_stats"]["train_extrinsic_returns"]
        == (stock["episode_stats"]["train_extrinsic_returns"])
    )

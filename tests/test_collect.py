"""The lean collection path (``LeanCollector``'s rollout, ``LesrEnv.step_and_maybe_reset``,
``FastExplorationPolicy``) against the stock one (torchrl's ``Collector`` rollout,
``EnvBase.step_and_maybe_reset``, ``TensorDictSequential``): the same batches, draws
and episode boundaries, the same ``train()`` result; the fallbacks; the accessors."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictSequential
from torchrl.collectors import Collector
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from lesr_torchrl import collect
from lesr_torchrl.codegen import check_code
from lesr_torchrl.collect import LeanCollector
from lesr_torchrl.monitor import LipschitzMonitor
from lesr_torchrl.objectives import make_td3
from lesr_torchrl.objectives.td3 import FastExplorationPolicy
from lesr_torchrl.tasks import get_task
from lesr_torchrl.train import TrainConfig, train
from lesr_torchrl.trainer import _make_collector
from lesr_torchrl.transforms import _internals, make_env, policy_key

__all__: list[str] = []

PAIR = """
import numpy as np

def revise_state(s):
    return np.concatenate([s, [float(np.tanh(s).sum()), float(np.abs(s).max())]])

def intrinsic_reward(updated_s):
    return -0.1 * abs(float(updated_s[-2]))
"""


@pytest.fixture(scope="module")
def codes():
    out = {}
    for task in ("Hopper-v5", "FetchPush"):
        verdict = check_code(PAIR, task)
        assert verdict.accepted, verdict.reason
        out[task] = verdict.checked
    return out


def _stock(monkeypatch) -> None:
    """Today's path throughout: the stock rollout, step_and_maybe_reset and sequence."""
    monkeypatch.setattr(collect, "collector_is_plain", lambda collector: False)
    monkeypatch.setattr(_internals.LesrEnv, "_mdp_plan", lambda self: None)
    monkeypatch.setattr(FastExplorationPolicy, "forward", TensorDictSequential.forward)


def _collect(task, code, fpb, frames, random_frames, *, stock_class=False):
    """The batches the trainer's collector yields, the generators' states after, and
    the monitor's summary."""
    torch.manual_seed(0)
    np.random.seed(0)
    mode = "lesr" if code is not None else "baseline"
    env = make_env(task, code, mode=mode, seed=0)
    key = policy_key(mode)
    parts = make_td3(env.observation_spec[key].shape[-1], env.action_spec, obs_key=key,
                     hidden=(16,))  # fmt: skip
    if stock_class:
        collector = Collector(
            env,
            parts.exploration_policy,
            frames_per_batch=fpb,
            total_frames=frames,
            init_random_frames=random_frames,
            exploration_type=ExplorationType.RANDOM,
            auto_register_policy_transforms=False,
            device="cpu",
            track_traj_ids=False,
        )
    else:
        collector = _make_collector(env, parts.exploration_policy, fpb, frames, random_frames)
    monitor = LipschitzMonitor(names=[d.name for d in get_task(task).dims])
    monitor.attach(collector)
    batches = [batch for batch in collector]
    lean = getattr(collector, "lean", False)
    collector.shutdown()
    return batches, torch.get_rng_state(), np.random.get_state()[1].copy(), monitor, lean


def _assert_same(expected, got) -> None:
    assert len(expected) == len(got)
    for a, b in zip(expected, got, strict=True):
        assert a.batch_size == b.batch_size and a.names == b.names
        keys = set(a.keys(True, True))
        assert keys == set(b.keys(True, True))
        for key in keys:
            x, y = a.get(key), b.get(key)
            assert x.dtype == y.dtype and x.shape == y.shape, key
            assert torch.equal(x, y), key


@pytest.mark.parametrize(
    ("task", "pair", "fpb"),
    [
        ("Hopper-v5", True, 50),
        ("Hopper-v5", False, 1),
        ("FetchPush", True, 1),
        ("FetchPush", False, 50),
    ],  # fmt: skip
)
def test_the_lean_path_collects_the_stock_batches(monkeypatch, codes, task, pair, fpb):
    code = codes[task] if pair else None
    frames, random_frames = (150, 50) if fpb > 1 else (120, 40)
    lean = _collect(task, code, fpb, frames, random_frames)
    assert lean[4] is True
    with monkeypatch.context() as m:
        _stock(m)
        stock = _collect(task, code, fpb, frames, random_frames)
        assert stock[4] is False
        plain = _collect(task, code, fpb, frames, random_frames, stock_class=True)
    _assert_same(stock[0], lean[0])
    _assert_same(plain[0], lean[0])
    assert torch.equal(stock[1], lean[1]) and np.array_equal(stock[2], lean[2])
    batch = torch.cat([b.reshape(-1) for b in lean[0]])
    nxt = batch.get("next")
    # episodes end inside the batches, the reset comes after the true final observation
    ends = nxt.get("done").reshape(-1)
    assert ends[:-1].any()
    if task == "FetchPush":
        assert nxt.get("truncated").any() and "success" in nxt.keys()
    else:
        assert nxt.get("terminated").any()
    first = int(torch.nonzero(ends)[0])
    assert not torch.equal(nxt.get("source_state")[first], batch.get("source_state")[first + 1])
    assert torch.equal(nxt.get("source_state")[first - 1], batch.get("source_state")[first])
    assert (batch.get("action")[:random_frames].abs() <= 1).all()
    assert lean[3].summary()["n_trajectories"] == stock[3].summary()["n_trajectories"] > 0
    assert lean[3].summary()["values"] == stock[3].summary()["values"]


def test_a_train_run_is_the_stock_path_s_run(monkeypatch, codes):
    task = get_task("Hopper-v5")
    cfg = TrainConfig(algo="td3", steps=300, random_steps=100, eval_every=150, eval_episodes=2,
                      raise_errors=True, hidden=(32, 32))  # fmt: skip
    lean = dataclasses.asdict(train(task, codes["Hopper-v5"], cfg))
    with monkeypatch.context() as m:
        _stock(m)
        stock = dataclasses.asdict(train(task, codes["Hopper-v5"], cfg))
    assert lean["status"] == stock["status"] == "ok", (lean["error"], stock["error"])
    for key in ("eval_curve", "score", "lipschitz", "spectral_norm", "episode_stats", "steps"):
        assert lean[key] == stock[key], key


def test_a_robotics_train_run_of_single_step_batches_is_the_stock_path_s_run(monkeypatch):
    cfg = TrainConfig(algo="td3", steps=120, random_steps=60, eval_every=60, eval_episodes=1,
                      frames_per_batch=1, raise_errors=True, hidden=(16,))  # fmt: skip
    lean = dataclasses.asdict(train("FetchPush", None, cfg))
    with monkeypatch.context() as m:
        _stock(m)
        stock = dataclasses.asdict(train("FetchPush", None, cfg))
    assert lean["status"] == stock["status"] == "ok", (lean["error"], stock["error"])
    for key in ("eval_curve", "score", "lipschitz", "episode_stats", "steps"):
        assert lean[key] == stock[key], key


def test_the_fast_exploration_policy_equals_the_stock_sequence():
    env = make_env("Swimmer-v5", mode="baseline", seed=0)
    fast = make_td3(8, env.action_spec, obs_key="joint_state", hidden=(8,))
    policy = fast.exploration_policy
    assert type(policy) is FastExplorationPolicy
    assert policy._chain is not None  # make_td3's actor: run as a chain of kernels
    stock = TensorDictSequential(*policy.module)
    obs = torch.randn(4, 8)
    for mode in (ExplorationType.RANDOM, ExplorationType.DETERMINISTIC, None):
        outs = []
        for p in (policy, stock):
            torch.manual_seed(1)
            td = TensorDict(joint_state=obs.clone(), batch_size=[4])
            with set_exploration_type(mode) if mode is not None else torch.no_grad():
                outs.append(p(td))
        assert outs[0] is not None and torch.equal(outs[0]["action"], outs[1]["action"])
        assert set(outs[0].keys()) == set(outs[1].keys())
    # weights copied into the modules are used at the next call
    with torch.no_grad():
        for param in policy.parameters():
            param.zero_()
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        out = policy(TensorDict(joint_state=obs, batch_size=[4]))
        assert torch.equal(out["action"], torch.zeros(4, 2))
        # keyword inputs take the stock sequence
        assert policy(joint_state=obs).shape == (4, 2)
    assert type(make_td3(8, env.action_spec, obs_key="x", loss="stock").exploration_policy) is (
        TensorDictSequential
    )


def test_an_actor_of_another_architecture_is_called_as_a_module():
    from tensordict.nn import TensorDictModule
    from torch import nn

    from lesr_torchrl.objectives import FastGaussianNoise

    spec = make_env("Swimmer-v5", mode="baseline", seed=0).action_spec
    net = nn.Sequential(nn.Linear(8, 2), nn.Tanh())
    actor = TensorDictModule(net, in_keys=["obs"], out_keys=["action"])
    policy = FastExplorationPolicy(actor, FastGaussianNoise(spec=spec, std=0.1))
    assert policy._chain is None
    obs = torch.randn(3, 8)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        out = policy(TensorDict(obs=obs, batch_size=[3]))
    assert torch.equal(out["action"], net(obs))


def test_the_lean_rollout_runs_only_where_it_applies(monkeypatch):
    env = make_env("Swimmer-v5", mode="baseline", seed=0)
    assert _make_collector(env, None, 5, 10, 0).lean is True
    assert LeanCollector(env, None, frames_per_batch=5, total_frames=10, lean=False).lean is False
    tracked = LeanCollector(env, None, frames_per_batch=5, total_frames=10, track_traj_ids=True)
    assert tracked.lean is False
    assert [b.batch_size for b in tracked] == [torch.Size([5])] * 2
    from lesr_torchrl import _versions

    monkeypatch.setattr(_versions, "internals_tested", lambda: False)
    assert _make_collector(env, None, 5, 10, 0).lean is False
    assert _internals._flat_mdp_plan(env) is None


def test_the_collector_accessors_return_what_they_name():
    env = make_env("Swimmer-v5", mode="baseline", seed=0)
    collector = LeanCollector(env, None, frames_per_batch=5, total_frames=10, device="cpu",
                              track_traj_ids=False)  # fmt: skip
    assert _internals.collector_carrier(collector) is collector._carrier
    carrier = collector._carrier.clone()
    _internals.set_collector_carrier(collector, carrier)
    assert collector._carrier is carrier
    assert _internals.collector_buffer(collector) is collector._final_rollout
    assert _internals.collector_frames(collector) == collector._frames == 0
    next(iter(collector))
    assert _internals.collector_frames(collector) == 5
    assert _internals.collector_policy_output_keys(collector) is collector._policy_output_keys
    assert _internals.collector_is_plain(collector)
    mdp = env._step_mdp
    excluded, from_root, from_next = _internals._flat_mdp_plan(env)
    assert excluded == frozenset(mdp.exclude_from_root)
    assert from_root == tuple(mdp.keys_from_root) and from_next == tuple(mdp.keys_from_next)


def test_lesr_env_step_and_maybe_reset_equals_the_stock_one(codes):
    envs = [make_env("Hopper-v5", codes["Hopper-v5"], seed=3) for _ in range(2)]
    tds = [env.reset() for env in envs]
    torch.manual_seed(0)
    actions = torch.rand(200, 3) * 2 - 1
    resets = 0
    for action in actions:
        outs = []
        for i, (env, td) in enumerate(zip(envs, tds, strict=True)):
            td.set("action", action.clone())
            step = env.step_and_maybe_reset if i == 0 else (
                lambda t, env=env: EnvBase.step_and_maybe_reset(env, t)
            )  # fmt: skip
            outs.append(step(td))
        (a, a_next), (b, b_next) = outs
        for x, y in ((a, b), (a_next, b_next)):
            assert list(x.keys(True, True)) == list(y.keys(True, True))
            assert all(torch.equal(x.get(k), y.get(k)) for k in x.keys(True, True))
        resets += bool(a.get(("next", "done")))
        tds = [a_next, b_next]
    assert resets > 0

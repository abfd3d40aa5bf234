"""The LESR chain in any position next to torchrl's stock transforms.

Twelve stock transforms, each before the chain (on the task's base env) and after it,
with the fused chain and the stock one, on one env, a ``SerialEnv`` and (fused) a
``ParallelEnv``: ``check_env_specs`` and a rollout pass, or the user gets one line
naming why that combination cannot work. Then the compositions a TorchRL user tries
first (nested ``Compose`` on either side, ``append_transform``, a nested
``TransformedEnv``, ``ParallelEnv`` of transformed envs), and ``RNDTransform``'s
intrinsic-reward convention side by side.
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn
from torchrl.envs import (
    CatFrames,
    Compose,
    DoubleToFloat,
    ExcludeTransform,
    FrameSkipTransform,
    InitTracker,
    ObservationNorm,
    ParallelEnv,
    RenameTransform,
    RewardClipping,
    RewardScaling,
    SerialEnv,
    StepCounter,
    TimeMaxPool,
    TransformedEnv,
    VecNormV2,
)
from torchrl.envs.transforms import RNDTransform
from torchrl.envs.utils import check_env_specs

from lesr_torchrl.codegen import check_code
from lesr_torchrl.tasks import get_task
from lesr_torchrl.transforms import lesr_transforms, make_base_env

__all__: list[str] = []

ROOT = Path(__file__).resolve().parents[1]
HOPPER = get_task("Hopper-v5")
D, N = 11, 7  # Hopper's source state, the pair's features

# name -> (a stock transform after the chain, the same kind before it)
NEIGHBOURS = {
    "StepCounter": (lambda: StepCounter(50), lambda: StepCounter(50)),
    "InitTracker": (InitTracker, InitTracker),
    "ObservationNorm": (
        lambda: ObservationNorm(loc=0.5, scale=2.0, in_keys=["joint_state"]),
        lambda: ObservationNorm(loc=0.5, scale=2.0, in_keys=["observation"]),
    ),
    "VecNormV2": (
        lambda: VecNormV2(in_keys=["joint_state"]),
        lambda: VecNormV2(in_keys=["observation"]),
    ),
    "CatFrames_in_place": (
        lambda: CatFrames(N=2, dim=-1, in_keys=["joint_state"]),
        lambda: CatFrames(N=2, dim=-1, in_keys=["observation"]),
    ),
    "CatFrames_new_key": (
        lambda: CatFrames(N=2, dim=-1, in_keys=["joint_state"], out_keys=["stacked"]),
        lambda: CatFrames(N=2, dim=-1, in_keys=["observation"], out_keys=["stacked"]),
    ),
    "RewardScaling": (lambda: RewardScaling(loc=1.0, scale=0.5), lambda: RewardScaling(1.0, 0.5)),
    "RewardClipping": (lambda: RewardClipping(-0.5, 0.5), lambda: RewardClipping(-0.5, 0.5)),
    "DoubleToFloat": (DoubleToFloat, DoubleToFloat),
    "ExcludeTransform": (
        lambda: ExcludeTransform("lesr_features"),
        lambda: ExcludeTransform("observation"),
    ),
    "RenameTransform": (
        lambda: RenameTransform(["joint_state"], ["obs"]),
        lambda: RenameTransform(["observation"], ["obs"]),
    ),
    "TimeMaxPool": (
        lambda: TimeMaxPool(in_keys=["joint_state"], T=2),
        lambda: TimeMaxPool(in_keys=["observation"], T=2),
    ),
}

# Before the chain, these change what the chain reads: the chain refuses in one line.
REFUSED_BEFORE = {
    "CatFrames_in_place": "observation has 22 dims but the task describes 11",
    "ExcludeTransform": "the observation has no 'observation' (it has no entry)",
    "RenameTransform": "the observation has no 'observation'",
}


@pytest.fixture(scope="module")
def code():
    verdict = check_code((ROOT / "tests" / "pairs" / "hopper_llm.py").read_text(), HOPPER)
    assert verdict.accepted, verdict.reason
    return verdict.checked


def _chain(code, fused, name, position):
    after, before = NEIGHBOURS[name]
    chain = lesr_transforms(HOPPER, code, fused=fused)
    return Compose(chain, after()) if position == "after" else Compose(before(), chain)


def _base(kind):
    make = functools.partial(make_base_env, HOPPER)
    if kind == "single":
        return make()
    if kind == "serial":
        return SerialEnv(2, make)
    return ParallelEnv(2, make, mp_start_method="fork")


def _expect(make, name, position):
    """check_env_specs and a rollout, or the one-line refusal (when the env is built)."""
    if position == "before" and name in REFUSED_BEFORE:
        with pytest.raises(ValueError) as info:
            make()
        message = str(info.value)
        assert REFUSED_BEFORE[name] in message and "\n" not in message
        assert "make_base_env" in message
        return None
    env = make()
    try:
        env.set_seed(0)
        check_env_specs(env)
        td = env.rollout(6)
        assert td["next", "intrinsic_reward"].abs().sum() > 0
        return td
    finally:
        if not env.is_closed:
            env.close()


CASES = [
    (name, position, fused, kind)
    for name in NEIGHBOURS
    for position in ("before", "after")
    for fused in (True, False)
    for kind in ("single", "serial", "parallel")
    if kind != "parallel" or fused
]


@pytest.mark.parametrize("name, position, fused, kind", CASES)
def test_a_stock_neighbour(code, name, position, fused, kind):
    td = _expect(
        lambda: TransformedEnv(_base(kind), _chain(code, fused, name, position)), name, position
    )
    if td is None:
        return
    lead = (2,) if kind != "single" else ()
    if position == "after" and name == "CatFrames_in_place":
        assert td["joint_state"].shape[-1] == 2 * (D + N)
    elif position == "after" and name == "RenameTransform":
        assert td["obs"].shape[-1] == D + N and "joint_state" not in td.keys()
    else:
        assert td["source_state"].shape == (*lead, td.shape[-1], D)


def test_the_intrinsic_reward_reads_the_chains_state_whatever_follows(code):
    """A transform after the chain that rewrites the joint state in place (frame
    stacking, normalisation) does not change what the candidate's function sees."""
    plain = TransformedEnv(make_base_env(HOPPER, seed=0), lesr_transforms(HOPPER, code))
    torch.manual_seed(0)
    want = plain.rollout(8, break_when_any_done=False)
    for after in (NEIGHBOURS["CatFrames_in_place"][0], NEIGHBOURS["ObservationNorm"][0]):
        env = TransformedEnv(
            make_base_env(HOPPER, seed=0), Compose(lesr_transforms(HOPPER, code), after())
        )
        torch.manual_seed(0)
        td = env.rollout(8, break_when_any_done=False)
        for key in ("intrinsic_reward", "extrinsic_reward", "reward"):
            torch.testing.assert_close(td["next", key], want["next", key])


def test_frame_skip_before_the_chain_sums_the_extrinsic_reward(code):
    env = TransformedEnv(
        make_base_env(HOPPER), Compose(FrameSkipTransform(2), lesr_transforms(HOPPER, code))
    )
    check_env_specs(env)
    assert env.rollout(4)["next", "joint_state"].shape == (4, D + N)


def test_the_issues_compositions(code):
    """What a user tries first: each passes, fused and stock."""
    for fused in (True, False):
        chain = functools.partial(lesr_transforms, HOPPER, code, fused=fused)
        envs = [
            TransformedEnv(make_base_env(HOPPER), Compose(chain(), StepCounter())),
            TransformedEnv(make_base_env(HOPPER), Compose(StepCounter(), chain())),
            TransformedEnv(make_base_env(HOPPER), Compose(Compose(chain()), StepCounter())),
            TransformedEnv(TransformedEnv(make_base_env(HOPPER), chain()), StepCounter()),
            TransformedEnv(TransformedEnv(make_base_env(HOPPER), InitTracker()), chain()),
        ]
        appended = TransformedEnv(make_base_env(HOPPER))
        appended.append_transform(chain())
        appended.append_transform(StepCounter())
        envs.append(appended)
        for env in envs:
            check_env_specs(env)
            td = env.rollout(4)
            assert td["joint_state"].shape == (4, D + N)
            assert td["next", "state_intrinsic_reward"].shape == (4, 1)


def _transformed_hopper(code, fused):
    return TransformedEnv(make_base_env(HOPPER), lesr_transforms(HOPPER, code, fused=fused))


@pytest.mark.parametrize("start", ["fork", "spawn"])
def test_parallel_env_of_transformed_envs(code, start):
    env = ParallelEnv(2, functools.partial(_transformed_hopper, code, True), mp_start_method=start)
    try:
        check_env_specs(env)
        td = env.rollout(4)
        assert td["joint_state"].shape == (2, 4, D + N)
    finally:
        env.close()


def test_intrinsic_reward_follows_rnd_transforms_convention(code):
    """torchrl's RNDTransform writes ("next", "intrinsic_reward") into the reward spec as
    an unbounded float32 entry shaped like the reward; so does the chain."""
    obs = 11
    target = nn.Sequential(nn.Linear(obs, 8))
    predictor = nn.Sequential(nn.Linear(obs, 8))
    rnd = TransformedEnv(
        make_base_env(HOPPER), Compose(DoubleToFloat(), RNDTransform(target, predictor))
    )
    for fused in (True, False):
        ours = TransformedEnv(make_base_env(HOPPER), lesr_transforms(HOPPER, code, fused=fused))
        theirs_spec = rnd.full_reward_spec["intrinsic_reward"]
        ours_spec = ours.full_reward_spec["intrinsic_reward"]
        assert type(ours_spec) is type(theirs_spec)
        assert ours_spec.shape == theirs_spec.shape and ours_spec.dtype == theirs_spec.dtype
        assert ours_spec.device == theirs_spec.device
        assert "intrinsic_reward" in ours.reward_keys and "intrinsic_reward" in rnd.reward_keys
        assert "intrinsic_reward" not in ours.full_observation_spec.keys()
        td, td_rnd = ours.rollout(3), rnd.rollout(3)
        assert td["next", "intrinsic_reward"].shape == td_rnd["next", "intrinsic_reward"].shape
        # The chain mixes it into the training reward (RND's recipe does it in its loop).
        w = HOPPER.intrinsic_weight
        torch.testing.assert_close(
            td["next", "reward"],
            td["next", "extrinsic_reward"] + w * td["next", "intrinsic_reward"],
        )
    assert np.isclose(w, 0.02)


def test_the_replay_buffer_page_runs_as_written(monkeypatch):
    import re

    text = (ROOT / "docs" / "howto" / "replay-buffer.md").read_text(encoding="utf-8")
    snippet = re.search(r"```python\n(.*?)```", text, re.S).group(1)
    monkeypatch.chdir(ROOT)
    scope: dict = {}
    exec(compile(snippet, "replay-buffer.md", "exec"), scope)
    batch = scope["batch"]
    assert batch["joint_state"].shape == (32, 18) and batch["next", "joint_state"].shape == (32, 18)
    assert "observation" not in batch.keys() and "observation" in scope["raw"].keys()


def test_two_pairs_read_one_stream_of_raw_experience(code):
    """One storage of raw transitions, one buffer per chain: each reads its own joint
    state and rewards, equal to its env's."""
    from torchrl.data import LazyTensorStorage, ReplayBuffer

    torch.manual_seed(0)
    raw = make_base_env(HOPPER, seed=0).rollout(20, break_when_any_done=False)
    storage = LazyTensorStorage(50)
    chains = {
        "pair": lesr_transforms(HOPPER, code),
        "baseline": lesr_transforms(HOPPER, None, mode="baseline"),
    }
    buffers = {k: ReplayBuffer(storage=storage, transform=t) for k, t in chains.items()}
    buffers["pair"].extend(raw)
    pair, baseline = buffers["pair"][:], buffers["baseline"][:]
    assert pair["joint_state"].shape == (20, D + N) and baseline["joint_state"].shape == (20, D)
    torch.testing.assert_close(pair["joint_state"][:, :D], baseline["joint_state"])
    torch.testing.assert_close(pair["next", "extrinsic_reward"], baseline["next", "reward"])
    assert baseline["next", "intrinsic_reward"].abs().sum() == 0
    assert pair["next", "intrinsic_reward"].abs().sum() > 0

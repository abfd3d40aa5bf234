"""Tests of the LESR transforms: values against plain numpy / gymnasium references on
a mock env and on real tasks, every mode, batched envs (Serial, Parallel, partial
resets), Compose, replay buffer, Collector, specs of every registered task, and the
training-time robustness (non-finite values, exceptions).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.envs import Compose, TransformedEnv
from torchrl.envs.utils import check_env_specs
from torchrl.testing.mocking_classes import ContinuousActionVecMockEnv

from lesr_torchrl.codegen import CheckedCode, check_code
from lesr_torchrl.monitor import LipschitzMonitor, trajectory_lipschitz
from lesr_torchrl.tasks import flatten_source_state, get_task, list_tasks, make_gym_env
from lesr_torchrl.transforms import (
    MODES,
    CandidateFunctionError,
    IntrinsicReward,
    SourceState,
    StateRepresentation,
    lesr_transforms,
    make_env,
    nonfinite_counts,
    policy_key,
)

__all__: list[str] = []

# A pair written the way the LLM writes them (batch-safe: axis=-1 and [..., i]).
CODE = """import numpy as np
def revise_state(s):
    energy = np.sum(s ** 2, axis=-1, keepdims=True)
    return np.concatenate([s, energy, np.cos(s[..., :1])], axis=-1)

def intrinsic_reward(updated_s):
    d = updated_s.shape[-1] - 2
    return -updated_s[..., d] + 0.5 * updated_s[..., d + 1]
"""


def ref_features(s: np.ndarray) -> np.ndarray:
    s = np.asarray(s, dtype=np.float64)
    return np.array([np.sum(s**2), math.cos(s[0])])


def ref_intrinsic(s: np.ndarray) -> float:
    f = ref_features(s)
    return -f[0] + 0.5 * f[1]


def checked(task, code: str = CODE, *, batched: bool = True, n_features: int = 2) -> CheckedCode:
    d = task.source_dim
    return CheckedCode(code, task.id, d, d + n_features, n_features, batched)


class Replay:
    """A policy that plays a fixed action sequence (same actions for every env)."""

    def __init__(self, actions: torch.Tensor):
        self.actions = actions
        self.t = 0

    def __call__(self, td):
        td.set("action", self.actions[self.t])
        self.t += 1
        return td


def actions_for(task, steps: int, batch: tuple[int, ...] = (), seed: int = 0) -> torch.Tensor:
    gen = torch.Generator().manual_seed(seed)
    return torch.rand(steps, *batch, task.action_dim, generator=gen) * 2 - 1


@pytest.fixture(scope="module")
def swimmer():
    return get_task("Swimmer-v5")


def short(task, steps: int):
    return dataclasses.replace(task, id=f"{task.id}-short{steps}", max_episode_steps=steps)


# ---------------------------------------------------------------------------- no env


def test_plain_tensordict_forward():
    f = lambda s: np.concatenate([s, s[..., :1] * 2], -1)  # noqa: E731
    t = StateRepresentation(f, source_dim=3, n_features=1, batched=True)
    td = t(
        TensorDict(source_state=torch.tensor([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]), batch_size=[2])
    )
    assert td["lesr_features"].tolist() == [[2.0], [8.0]]
    assert td["joint_state"].tolist() == [[1.0, 2.0, 3.0, 2.0], [4.0, 5.0, 6.0, 8.0]]
    assert td["lesr_features"].dtype == torch.float32
    r = IntrinsicReward(lambda u: u[..., -1], intrinsic_weight=0.1, batched=True)
    td["next"] = TensorDict(reward=torch.tensor([[1.0], [-1.0]]), batch_size=[2])
    td = r(td)  # forward returns the result; the input stays as it was
    assert td["next", "intrinsic_reward"].tolist() == [[2.0], [8.0]]
    torch.testing.assert_close(td["next", "reward"], torch.tensor([[1.2], [-0.2]]))
    assert td["next", "extrinsic_reward"].tolist() == [[1.0], [-1.0]]


# -------------------------------------------------------------------------- mock env


def test_mock_env_chain_values_and_specs():
    env = TransformedEnv(
        ContinuousActionVecMockEnv(),
        Compose(
            SourceState(),
            StateRepresentation(
                lambda s: np.concatenate([s, [np.sum(s**2)], [np.cos(s[0])]]),
                source_dim=7,
                n_features=2,
            ),
            IntrinsicReward(lambda u: -u[7] + 0.5 * u[8], intrinsic_weight=0.3),
        ),
    )
    check_env_specs(env)
    td = env.rollout(6)
    source = td["source_state"].numpy()
    for t in range(6):
        np.testing.assert_allclose(
            td["lesr_features"][t].numpy(), ref_features(source[t]), rtol=1e-6
        )
        r_i = ref_intrinsic(source[t])
        assert td["next", "intrinsic_reward"][t].item() == pytest.approx(r_i, rel=1e-5)
        assert td["next", "reward"][t].item() == pytest.approx(
            td["next", "extrinsic_reward"][t].item() + 0.3 * r_i, rel=1e-5, abs=1e-6
        )
    np.testing.assert_allclose(
        td["next", "episode_intrinsic_reward"].squeeze(-1).numpy(),
        np.cumsum(td["next", "intrinsic_reward"].squeeze(-1).numpy()),
        rtol=1e-5,
    )


# ---------------------------------------------------------------- real task vs gym loop


@pytest.mark.parametrize("batched", [True, False])
def test_swimmer_step_by_step_against_gymnasium(swimmer, batched):
    steps, w = 30, 0.05
    actions = actions_for(swimmer, steps)
    env = make_env(swimmer, checked(swimmer, batched=batched), intrinsic_weight=w, seed=0)
    td = env.rollout(steps, Replay(actions), break_when_any_done=False)

    genv = make_gym_env(swimmer)
    genv.reset(seed=0)  # what env.set_seed(0) does; the rollout's reset follows it
    obs, _ = genv.reset()
    ep_ext = ep_int = np.float32(0)
    for t in range(steps):
        s = obs.astype(np.float32)
        np.testing.assert_array_equal(td["source_state"][t].numpy(), s)
        np.testing.assert_allclose(td["lesr_features"][t].numpy(), ref_features(s), rtol=1e-6)
        np.testing.assert_allclose(
            td["joint_state"][t].numpy(), np.concatenate([s, ref_features(s)]), rtol=1e-6
        )
        obs, r, *_ = genv.step(actions[t].numpy())
        r_i = ref_intrinsic(s)  # on s_t, the state the action was taken in
        assert td["next", "extrinsic_reward"][t].item() == pytest.approx(r, rel=1e-6, abs=1e-7)
        assert td["next", "intrinsic_reward"][t].item() == pytest.approx(r_i, rel=1e-6)
        assert td["next", "reward"][t].item() == pytest.approx(r + w * r_i, rel=1e-5, abs=1e-6)
        ep_ext += np.float32(r)
        ep_int += np.float32(r_i)
        assert td["next", "episode_extrinsic_reward"][t].item() == pytest.approx(
            ep_ext, rel=1e-5, abs=1e-6
        )
        assert td["next", "episode_intrinsic_reward"][t].item() == pytest.approx(ep_int, rel=1e-5)
    assert policy_key("lesr") in td.keys()
    assert all(
        td[k].dtype == torch.float32 for k in ("source_state", "lesr_features", "joint_state")
    )


def test_dict_observation_is_flattened_like_the_task():
    task = get_task("PointMaze-Toy")  # obs_parts: observation[0, 1] then desired_goal
    env = make_env(task, checked(task), seed=3)
    td = env.rollout(5, Replay(actions_for(task, 5)), break_when_any_done=False)
    genv = make_gym_env(task)
    genv.reset(seed=3)
    obs, _ = genv.reset()
    expected = flatten_source_state(task, obs).astype(np.float32)
    np.testing.assert_allclose(td["source_state"][0].numpy(), expected, rtol=1e-6)
    assert td["source_state"].shape[-1] == task.source_dim
    assert td["next", "success"].dtype == torch.float32
    assert "observation" not in td.keys() and "desired_goal" not in td.keys()


def test_episode_sums_reset_on_episode_end(swimmer):
    task = short(swimmer, 5)
    env = make_env(task, checked(task), seed=0)
    td = env.rollout(12, Replay(actions_for(task, 12)), break_when_any_done=False)
    done = td["next", "done"].squeeze(-1).numpy()
    assert done.nonzero()[0].tolist() == [4, 9]
    for key in ("extrinsic_reward", "intrinsic_reward"):
        step = td["next", key].squeeze(-1).numpy()
        sums = td["next", f"episode_{key}"].squeeze(-1).numpy()
        for start, stop in [(0, 5), (5, 10), (10, 12)]:
            np.testing.assert_allclose(sums[start:stop], np.cumsum(step[start:stop]), rtol=1e-5)
        # After the reset the root carries a fresh sum of 0 into the next step.
        assert td["episode_" + key][5].item() == 0.0


# ------------------------------------------------------------------------------ modes


def test_modes(swimmer):
    steps, w = 8, 0.1
    actions = actions_for(swimmer, steps)
    out = {}
    for mode in MODES:
        code = None if mode == "baseline" else checked(swimmer)
        env = make_env(swimmer, code, mode=mode, intrinsic_weight=w, seed=0)
        check_env_specs(env)
        out[mode] = env.rollout(steps, Replay(actions), break_when_any_done=False)
        assert policy_key(mode) in out[mode].keys()
    lesr = out["lesr"]
    ext, r_i = lesr["next", "extrinsic_reward"], lesr["next", "intrinsic_reward"]
    for mode in MODES:  # same env, same actions: same extrinsic rewards and states
        torch.testing.assert_close(out[mode]["next", "extrinsic_reward"], ext)
        torch.testing.assert_close(out[mode]["source_state"], lesr["source_state"])
    torch.testing.assert_close(lesr["next", "reward"], ext + w * r_i)
    torch.testing.assert_close(out["no_intrinsic"]["next", "reward"], ext)
    torch.testing.assert_close(out["no_intrinsic"]["next", "intrinsic_reward"], r_i)
    torch.testing.assert_close(out["intrinsic_only"]["next", "reward"], r_i)
    torch.testing.assert_close(out["no_state"]["next", "reward"], ext + w * r_i)
    base = out["baseline"]
    assert "lesr_features" not in base.keys()
    torch.testing.assert_close(base["joint_state"], base["source_state"])
    assert base["next", "intrinsic_reward"].abs().sum().item() == 0.0
    torch.testing.assert_close(base["next", "reward"], ext)
    assert policy_key("no_state") == "source_state"
    assert policy_key("drop_source") == "lesr_features"
    with pytest.raises(ValueError, match="unknown mode"):
        policy_key("nope")
    with pytest.raises(ValueError, match="needs"):
        lesr_transforms(swimmer, None, mode="lesr")


# ------------------------------------------------------------------- batched envs


def _pair_of_singles(task, code, steps, actions, seed=0):
    first = make_env(task, code, seed=seed)
    second_seed = first.set_seed(seed)  # torchrl gives sub-env 1 this seed
    second = make_env(task, code, seed=second_seed)
    return [
        env.rollout(steps, Replay(actions[:, k]), break_when_any_done=False)
        for k, env in enumerate((first, second))
    ]


KEYS = [
    "source_state",
    "lesr_features",
    "joint_state",
    ("next", "reward"),
    ("next", "extrinsic_reward"),
    ("next", "intrinsic_reward"),
    ("next", "episode_extrinsic_reward"),
    ("next", "episode_intrinsic_reward"),
    ("next", "done"),
]


def test_serial_env_of_two_equals_two_singles_with_partial_resets():
    # Hopper with random actions falls at different times in each env: partial resets.
    task = get_task("Hopper-v5")
    steps = 60
    actions = actions_for(task, steps, (2,))
    singles = _pair_of_singles(task, checked(task), steps, actions)
    for batched in (True, False):
        env = make_env(task, checked(task, batched=batched), num_envs=2, seed=0)
        td = env.rollout(steps, Replay(actions), break_when_any_done=False)
        assert td.batch_size == torch.Size([2, steps])
        dones = td["next", "done"].squeeze(-1)
        assert dones.any() and not torch.equal(dones[0], dones[1]), "want partial resets"
        for k in range(2):
            for key in KEYS:
                torch.testing.assert_close(td[k][key], singles[k][key], rtol=1e-5, atol=1e-6)


def test_parallel_env_matches_serial(swimmer):
    steps = 6
    actions = actions_for(swimmer, steps, (2,))
    serial = make_env(swimmer, checked(swimmer), num_envs=2, seed=0)
    expected = serial.rollout(steps, Replay(actions), break_when_any_done=False)
    env = make_env(swimmer, checked(swimmer), num_envs=2, parallel=True, seed=0)
    try:
        check_env_specs(env)
        env.set_seed(0)
        td = env.rollout(steps, Replay(actions), break_when_any_done=False)
    finally:
        env.close()
    for key in KEYS:
        torch.testing.assert_close(td[key], expected[key])


# ------------------------------------------------------ collector, replay buffer, monitor


def test_collector_replay_buffer_and_monitor(swimmer):
    task = short(swimmer, 15)
    env = make_env(task, checked(task), seed=0)
    torch.manual_seed(0)
    collector = Collector(env, None, frames_per_batch=20, total_frames=60)
    monitor = LipschitzMonitor(tau=0.8, names=[d.name for d in task.dims]).attach(collector)
    buffer = ReplayBuffer(storage=LazyTensorStorage(100))
    batches = []
    for batch in collector:
        batches.append(batch.clone())
        buffer.extend(batch)
    collector.shutdown()
    data = torch.cat(batches)
    # Reference: cut the 60-step stream at done, soft-update in order.
    joint = torch.cat([data["source_state"], data["lesr_features"]], -1)
    rewards = data["next", "extrinsic_reward"].squeeze(-1)
    stops = data["next", "done"].squeeze(-1).nonzero().squeeze(-1).tolist()
    assert stops == [14, 29, 44, 59]
    expected, start = None, 0
    for stop in stops:
        c_t = trajectory_lipschitz(joint[start : stop + 1], rewards[start : stop + 1])
        expected = c_t if expected is None else 0.8 * expected + 0.2 * c_t
        start = stop + 1
    assert monitor.n_trajectories == 4
    torch.testing.assert_close(monitor.values, expected)
    summary = monitor.summary()
    assert summary["names"] == [d.name for d in task.dims] + ["feature_0", "feature_1"]
    assert summary["source_dim"] == task.source_dim
    # Rewards recorded by the collector are r + w * G(F(s_t)).
    for t in range(0, 60, 7):
        s = data["source_state"][t].numpy()
        assert data["next", "intrinsic_reward"][t].item() == pytest.approx(
            ref_intrinsic(s), rel=1e-5
        )
    # The replay buffer keeps every key; IntrinsicReward reapplied on a sample agrees.
    sample = buffer.sample(16)
    assert sample["joint_state"].shape == (16, task.source_dim + 2)
    again = sample.clone()
    again["next", "reward"] = again["next", "extrinsic_reward"].clone()
    again = IntrinsicReward(
        lambda u: -u[..., -2] + 0.5 * u[..., -1],
        intrinsic_weight=task.intrinsic_weight,
        batched=True,
    )(again)
    torch.testing.assert_close(again["next", "reward"], sample["next", "reward"])


# ------------------------------------------------------------------ registry tasks


@pytest.mark.parametrize("task_id", [t.id for t in list_tasks()])
def test_check_env_specs_every_registered_task(task_id):
    task = get_task(task_id)
    # A trivial valid pair for this source dimension.
    code = (
        "import numpy as np\n"
        "def revise_state(s):\n"
        "    return np.concatenate([s, np.sum(s ** 2, axis=-1, keepdims=True)], axis=-1)\n"
        "def intrinsic_reward(updated_s):\n"
        "    return -updated_s[..., -1]\n"
    )
    env = make_env(task, checked(task, code, n_features=1), seed=0)
    check_env_specs(env)
    td = env.reset()
    assert td["source_state"].shape == (task.source_dim,)
    assert td["joint_state"].shape == (task.source_dim + 1,)
    torch.testing.assert_close(
        td["lesr_features"], (td["source_state"].double() ** 2).sum(-1, keepdim=True).float()
    )
    if task.success is not None:
        assert "success" in env.observation_spec.keys()
    env.close()


def test_pair_from_the_checker(swimmer):
    verdict = check_code(CODE, swimmer)
    assert verdict.accepted, verdict.reason
    env = make_env(swimmer, verdict.checked, seed=0)
    td = env.rollout(3, Replay(actions_for(swimmer, 3)))
    s = td["source_state"][2].numpy()
    assert td["next", "intrinsic_reward"][2].item() == pytest.approx(ref_intrinsic(s), rel=1e-5)


# ------------------------------------------------------------------- robustness


def test_nonfinite_values_are_zeroed_and_counted(swimmer):
    code = """import numpy as np
def revise_state(s):
    return np.concatenate([s, [np.inf, 1.0]])

def intrinsic_reward(updated_s):
    return float("nan")
"""
    env = make_env(swimmer, checked(swimmer, code, batched=False), num_envs=2, seed=0)
    td = env.rollout(4, Replay(actions_for(swimmer, 4, (2,))))
    assert td["lesr_features"][..., 0].abs().sum().item() == 0.0
    assert td["lesr_features"][..., 1].eq(1.0).all()
    assert td["next", "intrinsic_reward"].abs().sum().item() == 0.0
    torch.testing.assert_close(td["next", "reward"], td["next", "extrinsic_reward"])
    # 2 envs x (1 reset + 4 steps) states, each revised and its intrinsic reward
    # computed when it is observed.
    assert nonfinite_counts(env) == {"feature_0": 10, "intrinsic_reward": 10}


def test_exception_names_function_and_state(swimmer):
    code = """import math
import numpy as np
def revise_state(s):
    return np.concatenate([s, [math.log(s[0] - 10.0)]])

def intrinsic_reward(updated_s):
    return 0.0
"""
    with pytest.raises(CandidateFunctionError, match=r"revise_state failed on state \[") as err:
        make_env(swimmer, checked(swimmer, code, n_features=1, batched=False), seed=0).reset()
    assert err.value.function == "revise_state"
    assert err.value.state.shape == (swimmer.source_dim,)


def test_wrong_feature_count_is_a_clear_error(swimmer):
    with pytest.raises(CandidateFunctionError, match="expected"):
        make_env(swimmer, checked(swimmer, n_features=3), seed=0).reset()
    with pytest.raises(ValueError, match="validated for a source state of 3"):
        lesr_transforms(swimmer, CheckedCode(CODE, "x", 3, 5, 2, True))


def test_monitor_on_a_collector_of_a_batched_env(swimmer):
    """Collector batches of 2 sub-envs ([2, T], time last), trajectories across batches."""
    task = short(swimmer, 7)
    env = make_env(task, checked(task), num_envs=2, seed=0)
    torch.manual_seed(0)
    collector = Collector(env, None, frames_per_batch=10, total_frames=40)  # 5 steps/env/batch
    monitor = LipschitzMonitor(tau=0.6).attach(collector)
    batches = [batch.clone() for batch in collector]
    collector.shutdown()
    assert batches[0].batch_size == torch.Size([2, 5])
    data = torch.cat(batches, dim=1)  # [2, 20]: each row one sub-env's stream
    # Reference: per env, cut at done; complete trajectories in order of completion.
    completed = []
    for k in range(2):
        joint = torch.cat([data[k]["source_state"], data[k]["lesr_features"]], -1)
        rewards = data[k]["next", "extrinsic_reward"].squeeze(-1)
        stops = data[k]["next", "done"].squeeze(-1).nonzero().squeeze(-1).tolist()
        assert stops == [6, 13]
        start = 0
        for stop in stops:
            completed.append(
                (
                    stop // 5,
                    k,
                    trajectory_lipschitz(joint[start : stop + 1], rewards[start : stop + 1]),
                )
            )
            start = stop + 1
    expected = None
    for _, _, c_t in sorted(completed, key=lambda item: (item[0], item[1])):
        expected = c_t if expected is None else 0.6 * expected + 0.4 * c_t
    assert monitor.n_trajectories == 4
    torch.testing.assert_close(monitor.values, expected)


def test_batched_exception_names_one_offending_state(swimmer):
    code = """import numpy as np
def revise_state(s):
    if np.any(s[..., 1] > 0.0):
        raise ValueError("negative angles only")
    return np.concatenate([s, s[..., :1]], axis=-1)

def intrinsic_reward(updated_s):
    return updated_s[..., -1]
"""
    env = make_env(swimmer, checked(swimmer, code, n_features=1), num_envs=4, seed=0)
    with pytest.raises(CandidateFunctionError, match="negative angles only") as err:
        env.rollout(50, Replay(actions_for(swimmer, 50, (4,))), break_when_any_done=False)
    # The error names one state (found by retrying row by row), the one that breaks it.
    assert err.value.state.shape == (swimmer.source_dim,)
    assert err.value.state[1] > 0.0


# ------------------------------------------------------------- the fused chain


def _small_chain(task, code):
    """The same chain as make_env's, from the single-job transforms."""
    from lesr_torchrl.codegen import load_pair

    rs, ir = load_pair(code.code, batched=code.batched)
    return Compose(
        SourceState(task.obs_parts),
        StateRepresentation(
            rs, source_dim=task.source_dim, n_features=code.n_features, batched=code.batched
        ),
        IntrinsicReward(ir, intrinsic_weight=task.intrinsic_weight, batched=code.batched),
    )


@pytest.mark.parametrize("task_id", ["Swimmer-v5", "PointMaze-Toy"])
def test_fused_chain_equals_the_single_job_transforms(task_id):
    task = short(get_task(task_id), 6)  # an episode end inside the rollout
    code = checked(task)
    steps = 10
    actions = actions_for(task, steps)
    fused = make_env(task, code, seed=0)
    small = TransformedEnv(make_env(task, mode="baseline").base_env, _small_chain(task, code))
    small.set_seed(0)
    check_env_specs(small)
    assert fused.full_observation_spec == small.full_observation_spec
    assert fused.full_reward_spec == small.full_reward_spec
    assert fused.full_state_spec == small.full_state_spec
    fused.set_seed(0)
    small.set_seed(0)
    a = fused.rollout(steps, Replay(actions), break_when_any_done=False)
    b = small.rollout(steps, Replay(actions), break_when_any_done=False)
    assert set(a.keys(True, True)) == set(b.keys(True, True))
    for key in b.keys(True, True):
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0)


_PAIR_ANY_TASK = """
import numpy as np
def revise_state(s):
    return np.concatenate([s, [np.tanh(s[0]), s[1] * s[-1]]])
def intrinsic_reward(updated_s):
    return float(np.tanh(updated_s[-2]))
"""


@pytest.mark.parametrize("mode", [m for m in MODES if m != "baseline"] + ["baseline"])
@pytest.mark.parametrize("task_id", [t.id for t in list_tasks()])
def test_fused_env_equals_the_stock_composition(task_id, mode):
    """make_env's fused chain (LesrTransform in a LesrEnv on the lean base step) gives
    the keys, values and specs of torchrl's stock pieces: GymWrapper, TransformedEnv,
    Compose(SourceState, StateRepresentation, CatTensors(sort=False), IntrinsicReward,
    RewardSum), for every task and mode, across an episode end."""
    from lesr_torchrl.transforms.factory import _StockTaskChain

    task = short(get_task(task_id), 5)
    code = None if mode == "baseline" else check_code(_PAIR_ANY_TASK, get_task(task_id)).checked
    fused = make_env(task, code, mode=mode, fused=True)
    stock = make_env(task, code, mode=mode, fused=False)
    assert isinstance(stock.transform, _StockTaskChain) and type(stock) is TransformedEnv
    assert fused.full_observation_spec == stock.full_observation_spec
    assert fused.full_reward_spec == stock.full_reward_spec
    assert fused.full_state_spec == stock.full_state_spec
    steps = 12
    actions = actions_for(task, steps)
    fused.set_seed(0)
    stock.set_seed(0)
    a = fused.rollout(steps, Replay(actions), break_when_any_done=False)
    b = stock.rollout(steps, Replay(actions), break_when_any_done=False)
    assert set(a.keys(True, True)) == set(b.keys(True, True))
    for key in b.keys(True, True):
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0)
    assert bool(a["next", "done"].any())


@pytest.mark.parametrize("task_id", [t.id for t in list_tasks()])
def test_lean_gym_step_equals_the_stock_gym_wrapper(task_id):
    """LeanGymWrapper's step writes what torchrl's GymWrapper._step writes (keys, dtypes,
    shapes, values, device) on every task, across episode ends."""
    from torchrl.envs import GymWrapper

    from lesr_torchrl.transforms import make_base_env
    from lesr_torchrl.transforms._base_env import _SuccessReader

    task = short(get_task(task_id), 7)
    lean = make_base_env(task)
    assert lean.lean()
    stock = GymWrapper(make_gym_env(task), device="cpu")
    if task.success is not None:
        stock.set_info_dict_reader(_SuccessReader())
    lean.set_seed(3)
    stock.set_seed(3)
    actions = actions_for(task, 20)
    a = lean.rollout(20, Replay(actions), break_when_any_done=False)
    b = stock.rollout(20, Replay(actions), break_when_any_done=False)
    assert set(a.keys(True, True)) == set(b.keys(True, True))
    for key in b.keys(True, True):
        assert a[key].dtype == b[key].dtype
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0)
    td = lean.reset().set("action", actions[0])
    out = lean._step(td)
    assert out.device == stock._step(stock.reset().set("action", actions[0])).device
    assert bool(a["next", "done"].any())


def test_fused_on_an_untested_torchrl_is_a_clear_choice(monkeypatch, caplog):
    from lesr_torchrl import _versions
    from lesr_torchrl.transforms import _internals

    monkeypatch.setattr(_versions, "versions", lambda: ("0.99.0", "0.99.0"))
    monkeypatch.setattr(_versions, "internals_tested", lambda: False)
    monkeypatch.setattr(_internals, "_warned", [])
    with pytest.raises(RuntimeError, match=r"fused=False .*constraints.txt"):
        make_env("Swimmer-v5", mode="baseline", fused=True)
    env = make_env("Swimmer-v5", mode="baseline")  # None: the stock pieces, said once
    assert type(env) is TransformedEnv and "stock transforms" in caplog.text
    assert type(env.base_env).__name__ == "GymWrapper"  # the stock step too
    assert env.rollout(3)["next", "joint_state"].shape == (3, 8)


def test_partial_steps_and_appended_inverse_transforms(swimmer):
    """break_when_all_done (partial steps) and an action transform appended later."""
    from torchrl.envs import ClipTransform

    task = get_task("Hopper-v5")
    code = checked(task)
    actions = actions_for(task, 60, (2,))
    fast = make_env(task, code, num_envs=2, seed=0)
    base = make_env(task, mode="baseline", num_envs=2).base_env
    slow = TransformedEnv(base, _small_chain(task, code))
    slow.set_seed(0)
    a = fast.rollout(60, Replay(actions), break_when_all_done=True, break_when_any_done=False)
    b = slow.rollout(60, Replay(actions), break_when_all_done=True, break_when_any_done=False)
    for key in KEYS:
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0)
    # An appended inverse transform sees a copy of the input, as with torchrl's Compose.
    env = make_env(swimmer, checked(swimmer), seed=0)
    env.append_transform(
        ClipTransform(in_keys_inv=["action"], out_keys_inv=["action"], low=-0.1, high=0.1)
    )
    td = env.reset()
    td["action"] = torch.ones(swimmer.action_dim)
    out = env.step(td)
    assert out["action"].eq(1.0).all()
    ref = make_env(swimmer, checked(swimmer), seed=0)
    td = ref.reset()
    td["action"] = torch.full((swimmer.action_dim,), 0.1)
    torch.testing.assert_close(out["next", "source_state"], ref.step(td)["next", "source_state"])

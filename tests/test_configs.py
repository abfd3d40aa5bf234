"""torchrl's trainer configs for the LESR pieces: registered in torchrl's Hydra groups,
each instantiating what its factory builds (the chain equal to ``lesr_transforms``'s on
the same rollout, envs that pass ``check_env_specs``, the monitor as a trainer hook), a
rejected code file stopping in one line, and the trainer example training from the
command line with the Lipschitz constants in its CSV logger's files.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize
from hydra.core.config_store import ConfigStore
from hydra.errors import InstantiationException
from hydra.utils import instantiate
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs
from torchrl.trainers import TrainerHookBase

from lesr_torchrl.codegen import check_code
from lesr_torchrl.configs import (
    LesrBaseEnvConfig,
    LesrEnvConfig,
    LesrTransformConfig,
    LipschitzMonitorConfig,
    make_lesr_transforms,
    register_configs,
)
from lesr_torchrl.monitor import LipschitzMonitor
from lesr_torchrl.tasks import get_task
from lesr_torchrl.transforms import lesr_transforms, make_base_env, make_env

__all__: list[str] = []

pytestmark = pytest.mark.timeout(300)

ROOT = Path(__file__).resolve().parents[1]
HOPPER_PAIR = ROOT / "examples" / "hopper_pair.py"

# Imports os: the static check refuses it (only numpy and math may be imported).
REJECTED = """import os
import numpy as np


def revise_state(s):
    return np.concatenate([s, [float(len(os.listdir("."))) ]])


def intrinsic_reward(updated_s):
    return 0.0
"""


@pytest.fixture(scope="module")
def hopper():
    task = get_task("Hopper-v5")
    verdict = check_code(HOPPER_PAIR.read_text(), task)
    assert verdict.accepted, verdict.reason
    return task, verdict.checked


def _rollout(env, steps=40):
    # The same actions in both envs; episodes end and reset inside the rollout.
    torch.manual_seed(0)
    return env.rollout(steps, break_when_any_done=False)


def test_register_configs_stores_them_in_torchrls_groups():
    register_configs()
    register_configs()  # idempotent
    cs = ConfigStore.instance()
    targets = {
        "transform/lesr.yaml": "lesr_torchrl.configs.make_lesr_transforms",
        "env/lesr_base_env.yaml": "lesr_torchrl.transforms.make_base_env",
        "env/lesr_env.yaml": "lesr_torchrl.configs.make_lesr_env",
        "hook/lipschitz_monitor.yaml": "lesr_torchrl.configs.make_lipschitz_monitor",
    }
    for path, target in targets.items():
        assert cs.load(path).node["_target_"] == target, path
    # Beside torchrl's own, in the same groups.
    for path in ("transform/reward_sum.yaml", "env/transformed_env.yaml", "hook/log_scalar.yaml"):
        assert cs.load(path).node["_target_"]
    assert {"lesr.yaml", "reward_sum.yaml"} <= set(cs.list("transform"))
    assert {"lesr_env.yaml", "lesr_base_env.yaml", "gym.yaml"} <= set(cs.list("env"))


@pytest.mark.parametrize(
    ("mode", "fused"), [("lesr", True), ("lesr", False), ("no_state", True), ("baseline", True)]
)
def test_transform_config_equals_lesr_transforms(hopper, mode, fused):
    task, checked = hopper
    code_path = None if mode == "baseline" else str(HOPPER_PAIR)
    cfg = LesrTransformConfig(task=task.id, code_path=code_path, mode=mode, fused=fused)
    chain = instantiate(cfg)
    reference = lesr_transforms(task, checked, mode=mode, fused=fused)
    assert type(chain) is type(reference)
    got = _rollout(TransformedEnv(make_base_env(task, seed=0), chain))
    expected = _rollout(TransformedEnv(make_base_env(task, seed=0), reference))
    assert set(got.keys(True, True)) == set(expected.keys(True, True))
    torch.testing.assert_close(got, expected, rtol=0, atol=0)
    assert bool(got["next", "done"].any())  # the rollout went through resets
    if mode != "baseline":
        assert got["lesr_features"].shape[-1] == checked.n_features == 4


def test_transformed_env_of_the_base_env_and_the_chain_from_yaml(hopper):
    """torchrl's ``transformed_env`` with ``lesr_base_env`` and ``lesr`` in its slots."""
    task, checked = hopper
    register_configs()
    overrides = [
        "+env@env=transformed_env",
        "+env@env.base_env=lesr_base_env",
        "+transform@env.transform=lesr",
        f"env.base_env.task={task.id}",
        "env.base_env.seed=0",
        f"env.transform.task={task.id}",
        f"env.transform.code_path={HOPPER_PAIR}",
    ]
    with initialize(version_base="1.3", config_path=None):
        cfg = compose(overrides=overrides)
    env = instantiate(cfg.env)
    assert env.observation_spec["joint_state"].shape[-1] == task.source_dim + 4
    reference = TransformedEnv(make_base_env(task, seed=0), lesr_transforms(task, checked))
    torch.testing.assert_close(_rollout(env), _rollout(reference), rtol=0, atol=0)
    check_env_specs(env)


def test_base_env_config_is_make_base_env():
    env = instantiate(LesrBaseEnvConfig(task="Hopper-v5", seed=0))
    torch.testing.assert_close(
        _rollout(env), _rollout(make_base_env("Hopper-v5", seed=0)), rtol=0, atol=0
    )
    check_env_specs(env)


def test_env_config_is_make_env_with_the_checked_file(hopper):
    task, checked = hopper
    env = instantiate(LesrEnvConfig(task=task.id, code_path=str(HOPPER_PAIR), seed=0))
    assert env.observation_spec["joint_state"].shape[-1] == 15
    torch.testing.assert_close(
        _rollout(env), _rollout(make_env(task, checked, seed=0)), rtol=0, atol=0
    )
    check_env_specs(env)
    # As a collector's create_env_fn: a partial that builds the env when called.
    make = instantiate(LesrEnvConfig(task=task.id, mode="baseline", num_envs=2), _partial_=True)
    batched = make()
    check_env_specs(batched)
    assert batched.batch_size == torch.Size([2])
    assert batched.observation_spec["joint_state"].shape[-1] == task.source_dim


def test_hook_config_builds_the_monitor():
    monitor = instantiate(LipschitzMonitorConfig(task="Hopper-v5", mode="return", gamma=0.9))
    assert isinstance(monitor, LipschitzMonitor) and isinstance(monitor, TrainerHookBase)
    assert monitor.names == [d.name for d in get_task("Hopper-v5").dims]
    assert (monitor.mode, monitor.gamma, monitor.state_keys) == (
        "return",
        0.9,
        ("source_state", "lesr_features"),
    )
    register_configs()
    with initialize(version_base="1.3", config_path=None):
        cfg = compose(
            overrides=[
                "+hook@hook=lipschitz_monitor",
                "hook.state_keys=[source_state]",
                "hook.names=[a,b]",
            ]
        )
    monitor = instantiate(cfg.hook)
    assert monitor.state_keys == ("source_state",) and monitor.names == ["a", "b"]
    assert monitor.tau == LipschitzMonitor().tau and monitor.eps == LipschitzMonitor().eps


def test_rejected_code_file_is_a_one_line_error(tmp_path):
    path = tmp_path / "bad_pair.py"
    path.write_text(REJECTED)
    verdict = check_code(REJECTED, "Hopper-v5")
    assert not verdict.accepted
    with pytest.raises(ValueError) as info:
        make_lesr_transforms("Hopper-v5", str(path))
    message = str(info.value)
    assert "\n" not in message
    assert message == f"bad_pair.py was rejected on Hopper-v5: {' '.join(verdict.reason.split())}"
    # Through Hydra: its InstantiationException, caused by the same one-line error.
    for cfg in (
        LesrTransformConfig(task="Hopper-v5", code_path=str(path)),
        LesrEnvConfig(task="Hopper-v5", code_path=str(path)),
    ):
        with pytest.raises(InstantiationException) as info:
            instantiate(cfg)
        assert isinstance(info.value.__cause__, ValueError)
        assert str(info.value.__cause__) == message
    # No file for a mode that needs a pair; a path that is not a file.
    with pytest.raises(ValueError, match="needs a pair of functions"):
        make_lesr_transforms("Hopper-v5", None, mode="lesr")
    with pytest.raises(ValueError, match="is not a file"):
        make_lesr_transforms("Hopper-v5", str(tmp_path / "missing.py"))


def _read_scalars(scalars: Path) -> dict[str, list[tuple[int, float]]]:
    out = {}
    for path in scalars.rglob("*.csv"):
        name = path.relative_to(scalars).with_suffix("").as_posix()
        rows = [line.split(",") for line in path.read_text().splitlines() if line]
        out[name] = [(int(step), float(value)) for step, value in rows]
    return out


# The tiny budget: 200 frames in 50-frame batches, the first 100 random, 10 updates per
# batch of 32-32 networks on 32-transition batches.
TINY = [
    "trainer.total_frames=200",
    "collector.frames_per_batch=50",
    "collector.init_random_frames=100",
    "trainer.optim_steps_per_batch=10",
    "replay_buffer.batch_size=32",
    "replay_buffer.storage.max_size=1000",
    "networks.policy_network.num_cells=[32,32]",
    "networks.qvalue_network.num_cells=[32,32]",
    "trainer.progress_bar=false",
]


def test_trainer_example_trains_and_logs_the_constants(tmp_path):
    run_dir = tmp_path / "run"
    cmd = [sys.executable, str(ROOT / "examples" / "lesr_trainer" / "train.py"), *TINY]
    cmd.append(f"hydra.run.dir={run_dir}")
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    start = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=240, env=env, cwd=ROOT)
    wall = time.perf_counter() - start
    assert proc.returncode == 0, proc.stderr[-3000:]
    (logs,) = (run_dir / "csv").iterdir()
    assert logs.name == "lesr_td3_Hopper-v5"
    scalars = _read_scalars(logs / "scalars")
    lipschitz = {k: v for k, v in scalars.items() if k.startswith("lipschitz/")}
    names = [d.name for d in get_task("Hopper-v5").dims]
    expected = {f"lipschitz/source_state/{n}" for n in names}
    expected |= {f"lipschitz/lesr_features/{i}" for i in range(4)}
    expected |= {
        f"lipschitz/{agg}/{key}"
        for agg in ("max", "mean")
        for key in ("source_state", "lesr_features")
    }
    expected.add("lipschitz/n_trajectories")
    assert set(lipschitz) == expected
    for name, rows in lipschitz.items():
        assert rows and all(math.isfinite(v) and v >= 0 for _, v in rows), name
        assert rows[-1][0] == 200, name  # logged at the trainer's frame count
    # Hopper falls within tens of steps: trajectories end in every batch.
    counts = [v for _, v in lipschitz["lipschitz/n_trajectories"]]
    assert [s for s, _ in lipschitz["lipschitz/n_trajectories"]] == [50, 100, 150, 200]
    assert counts == sorted(counts) and counts[0] >= 1
    # The trainer's own scalars are there too, and it trained (after the random frames).
    assert [s for s, _ in scalars["optim_steps"]] == [100, 150, 200]
    assert wall < 120, f"the tiny run took {wall:.0f} s"


def test_the_network_sizes_follow_the_task_and_the_pair(monkeypatch):
    """The example's networks are sized by the resolvers: another task, pair or mode
    needs no dimension spelled out."""
    from hydra import compose, initialize_config_dir

    register_configs()
    monkeypatch.chdir(ROOT)
    cases = [
        ([], (15, 18, 3, "joint_state")),  # Hopper-v5 + examples/hopper_pair.py: 11 + 4
        (["lesr.mode=baseline"], (11, 14, 3, "joint_state")),
        (["lesr.mode=no_state"], (11, 14, 3, "source_state")),
        (
            ["lesr.task=Swimmer-v5", "lesr.code_path=examples/swimmer_pair.py"],
            (18, 20, 2, "joint_state"),
        ),
    ]
    with initialize_config_dir(str(ROOT / "examples" / "lesr_trainer"), version_base="1.3"):
        for overrides, (policy, critic, action, key) in cases:
            cfg = compose("config", overrides=overrides)
            assert list(cfg.policy_module1.in_keys) == [key], overrides
            assert list(cfg.models.qvalue_model.in_keys) == [key, "action"], overrides
            nets = cfg.networks
            assert nets.policy_network.in_features == policy, overrides
            assert nets.qvalue_network.in_features == critic, overrides
            assert nets.policy_network.out_features == action, overrides

"""LipschitzMonitor as torchrl sees a monitor: ``stats()`` (flat, logger-safe scalars equal
to ``summary()``'s values), a torchrl ``CSVLogger`` recording them, and ``register()`` on a
real torchrl ``TD3Trainer`` logging them through the trainer's logger.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from lesr_torchrl.monitor import LipschitzMonitor, spectral_norm_bound

__all__: list[str] = []

pytestmark = pytest.mark.timeout(300)

ROOT = Path(__file__).resolve().parents[1]
SAFE = re.compile(r"^[A-Za-z0-9_.-]+(/[A-Za-z0-9_.-]+)*$")


def _batch(states, features, rewards, dones) -> TensorDict:
    """A collector-like ``[T]`` batch: root state s_t, ("next", ...) reward and done."""
    t = len(rewards)
    fields = {
        "source_state": torch.as_tensor(states, dtype=torch.float32),
        "next": {
            "extrinsic_reward": torch.as_tensor(rewards, dtype=torch.float32).reshape(t, 1),
            "done": torch.as_tensor(dones).reshape(t, 1),
            "truncated": torch.zeros(t, 1, dtype=torch.bool),
        },
    }
    if features is not None:
        fields["lesr_features"] = torch.as_tensor(features, dtype=torch.float32)
    return TensorDict(fields, batch_size=[t])


def _fed(names=None, d=3, n=2, seed=0, **kwargs) -> LipschitzMonitor:
    """A monitor fed two complete trajectories of a ``d``-dim state and ``n`` features."""
    rng = np.random.default_rng(seed)
    monitor = LipschitzMonitor(names=names, **kwargs)
    for length in (9, 7):
        dones = np.zeros(length, dtype=bool)
        dones[-1] = True
        feats = rng.normal(size=(length, n)) if n else None
        monitor.update(_batch(rng.normal(size=(length, d)), feats, rng.normal(size=length), dones))
    return monitor


def _read_csv_scalars(log_dir: Path) -> dict[str, list[tuple[int, float]]]:
    """Every scalar a torchrl CSVLogger wrote under ``log_dir``: name -> [(step, value)]."""
    out = {}
    for scalars in log_dir.rglob("scalars"):
        for path in scalars.rglob("*.csv"):
            name = path.relative_to(scalars).with_suffix("").as_posix()
            rows = [line.split(",") for line in path.read_text().splitlines() if line]
            out[name] = [(int(step), float(value)) for step, value in rows]
    return out


def test_stats_equal_summary_values():
    names = ["x", "y", "z"]
    monitor = _fed(names)
    stats, summary = monitor.stats(), monitor.summary()
    per_dim = [stats[f"lipschitz/source_state/{name}"] for name in names]
    per_dim += [stats[f"lipschitz/lesr_features/{i}"] for i in range(2)]
    assert per_dim == summary["values"]
    assert stats["lipschitz/n_trajectories"] == summary["n_trajectories"] == 2
    values = summary["values"]
    assert stats["lipschitz/max/source_state"] == max(values[:3])
    assert stats["lipschitz/mean/source_state"] == pytest.approx(np.mean(values[:3]), rel=1e-15)
    assert stats["lipschitz/max/lesr_features"] == max(values[3:])
    assert stats["lipschitz/mean/lesr_features"] == pytest.approx(np.mean(values[3:]), rel=1e-15)
    # Exactly these names: dims, two aggregates per key, the count; no critic, no bound.
    assert len(stats) == 5 + 2 * 2 + 1 and "lipschitz/spectral_norm" not in stats
    assert all(isinstance(v, float) for v in stats.values())


def test_stats_names_are_logger_safe():
    # Task-like names with spaces and symbols; a duplicate after cleaning; no names at all.
    monitor = _fed(["tip angle (rad)", "v/x", "v x"])
    stats = monitor.stats()
    assert all(SAFE.match(name) for name in stats), sorted(stats)
    assert {"lipschitz/source_state/tip_angle_rad", "lipschitz/source_state/v_x"} <= set(stats)
    assert "lipschitz/source_state/v_x_2" in stats  # "v x" cleans to "v_x" too
    unnamed = _fed(None).stats()
    assert [k for k in unnamed if k.startswith("lipschitz/source_state/")] == [
        "lipschitz/source_state/0",
        "lipschitz/source_state/1",
        "lipschitz/source_state/2",
    ]
    # Names for every dim of s_c name the features too.
    full = _fed(["a", "b", "c", "f", "g"]).stats()
    assert {"lipschitz/lesr_features/f", "lipschitz/lesr_features/g"} <= set(full)
    # The baseline has no features: only the source key.
    baseline = _fed(["a", "b", "c"], n=0).stats()
    assert not [k for k in baseline if "lesr_features" in k]
    assert len(baseline) == 3 + 2 + 1


def test_stats_before_any_trajectory_and_after_restore():
    assert LipschitzMonitor().stats() == {"lipschitz/n_trajectories": 0.0}
    monitor = _fed(["x", "y", "z"])
    restored = LipschitzMonitor(names=["x", "y", "z"])
    restored.load_state_dict(monitor.state_dict())
    assert restored.stats() == monitor.stats()
    # A state saved before the key sizes were kept: the source dims, then the features.
    old = monitor.state_dict()
    del old["key_sizes"]
    again = LipschitzMonitor(names=["x", "y", "z"])
    again.load_state_dict(old)
    assert again.stats() == monitor.stats()


def test_reserved_state_key_is_refused():
    with pytest.raises(ValueError, match="reserves"):
        LipschitzMonitor(state_keys=("source_state", "max"))


def test_stats_with_a_critic_hold_its_spectral_norm():
    torch.manual_seed(0)
    critic = torch.nn.Sequential(torch.nn.Linear(7, 8), torch.nn.ReLU(), torch.nn.Linear(8, 1))
    monitor = _fed(["x", "y", "z"], critic=critic)
    stats = monitor.stats()
    expected = spectral_norm_bound(critic)
    assert stats["lipschitz/spectral_norm"] == expected == monitor.summary()["spectral_norm"]
    assert LipschitzMonitor(critic=critic).stats() == {
        "lipschitz/n_trajectories": 0.0,
        "lipschitz/spectral_norm": expected,
    }


def test_csv_logger_records_the_constants(tmp_path):
    from torchrl.record.loggers import CSVLogger

    monitor = _fed(["x", "y", "z"])
    logger = CSVLogger(exp_name="lipschitz_run", log_dir=str(tmp_path))
    logger.log_metrics(monitor.stats(), step=16)
    more = _fed(["x", "y", "z"], seed=1)
    logger.log_metrics(more.stats(), step=32)
    written = _read_csv_scalars(tmp_path)
    assert set(written) == set(monitor.stats())
    for name, value in monitor.stats().items():
        # float -> text -> float is exact: the file holds the very constants.
        assert written[name] == [(16, value), (32, more.stats()[name])]


def _td3_trainer(env, logger, total_frames, frames_per_batch):
    """A small torchrl TD3Trainer on ``env`` reading ``"joint_state"``."""
    from tensordict.nn import TensorDictModule, TensorDictSequential
    from torchrl.collectors import Collector
    from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
    from torchrl.modules import MLP, TanhModule, ValueOperator
    from torchrl.objectives import SoftUpdate, TD3Loss
    from torchrl.trainers.algorithms import TD3Trainer
    from torchrl.trainers.algorithms.td3 import TD3OptimizationStepper

    dim = env.observation_spec["joint_state"].shape[-1]
    act = env.action_spec.shape[-1]
    actor = TensorDictSequential(
        TensorDictModule(
            MLP(in_features=dim, out_features=act, num_cells=[16]), ["joint_state"], ["param"]
        ),
        TanhModule(["param"], ["action"], spec=env.action_spec),
    )
    qvalue = ValueOperator(
        MLP(in_features=dim + act, out_features=1, num_cells=[16]), ["joint_state", "action"]
    )
    loss = TD3Loss(actor, qvalue, action_spec=env.action_spec)
    stepper = TD3OptimizationStepper(
        optimizer_actor=torch.optim.Adam(loss.actor_network_params.values(True, True)),
        optimizer_critic=torch.optim.Adam(loss.qvalue_network_params.values(True, True)),
    )
    collector = Collector(env, actor, frames_per_batch=frames_per_batch, total_frames=total_frames)
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(total_frames), batch_size=32)
    with pytest.warns(UserWarning, match="experimental"):
        trainer = TD3Trainer(
            collector=collector,
            total_frames=total_frames,
            frame_skip=1,
            optim_steps_per_batch=1,
            loss_module=loss,
            optimization_stepper=stepper,
            replay_buffer=buffer,
            target_net_updater=SoftUpdate(loss, eps=0.995),
            logger=logger,
            progress_bar=False,
            log_interval=0,
            seed=0,
        )
    return trainer, loss


@pytest.mark.parametrize("mode", ["reward", "spectral"])
def test_register_on_a_trainer_logs_the_stats(tmp_path, mode):
    from torchrl.record.loggers import CSVLogger

    from lesr_torchrl.codegen import check_code
    from lesr_torchrl.tasks import get_task
    from lesr_torchrl.transforms import make_env

    task = get_task("Swimmer-v5")
    verdict = check_code((ROOT / "examples" / "swimmer_pair.py").read_text(), task)
    assert verdict.accepted, verdict.reason
    env = make_env(task, verdict.checked, seed=0)
    logger = CSVLogger(exp_name="td3", log_dir=str(tmp_path))
    # Swimmer's episodes last 1000 steps: 2000 frames end two trajectories.
    trainer, loss = _td3_trainer(env, logger, total_frames=2000, frames_per_batch=500)
    monitor = LipschitzMonitor(names=[d.name for d in task.dims], mode=mode)
    monitor.register(trainer)
    # A trainer module: the trainer's state (and its checkpoints) hold the monitor's.
    assert trainer.state_dict()["lipschitz_monitor"] == monitor.state_dict()
    trainer.train()

    stats = monitor.stats()
    assert stats["lipschitz/n_trajectories"] == 2.0
    assert len([k for k in stats if k.startswith("lipschitz/lesr_features/")]) == 10
    written = _read_csv_scalars(tmp_path)
    for name, value in stats.items():
        # Logged after every batch, the constants from the first complete trajectory on.
        first = 500 if name in ("lipschitz/n_trajectories", "lipschitz/spectral_norm") else 1000
        steps = [step for step, _ in written[name]]
        assert steps == list(range(first, 2001, 500)), name
        assert written[name][-1] == (2000, value) and math.isfinite(value), name
    # The count as the trainer saw it, batch after batch (episodes end at 1000 and 2000).
    assert [v for _, v in written["lipschitz/n_trajectories"]] == [0.0, 1.0, 1.0, 2.0]
    assert written["lipschitz/source_state/tip_angle"][0][1] > 0
    if mode == "spectral":  # the trainer's first Q-network, with its trained weights
        with loss.qvalue_network_params[0].to_module(loss.qvalue_network):
            expected = spectral_norm_bound(loss.qvalue_network)
        assert stats["lipschitz/spectral_norm"] == expected
    else:
        assert "lipschitz/spectral_norm" not in written

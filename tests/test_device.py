"""The learner's device and precision (``TrainConfig.device`` / ``precision``).

On the CPU: every tensor a learner owns is on the configured device, for every
algorithm; the policy the env acts with is a copy refreshed once per batch whose run is
bit-identical to acting with the learner itself, and nothing of the learner is read
per env step (counted with a torch function mode); a device or a precision this machine
lacks is refused in one line before anything is written; a checkpoint continues on
another device setting. The same checks run on CUDA where one is present (``gpu``).
``bf16-mixed`` is checked for its arithmetic (matmuls in bfloat16, master weights,
optimizer state, the TD target and the losses' reductions in float32) with the
hardware check lifted, since bfloat16 runs emulated on a CPU without it.
"""

from __future__ import annotations

import dataclasses
import functools
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict
from torch.overrides import TorchFunctionMode
from torch.utils._pytree import tree_flatten
from torchrl.data import Bounded

from lesr_torchrl import devices, trainer
from lesr_torchrl.objectives import make_learner, make_parts
from lesr_torchrl.objectives.placement import ActingPolicy, learner_tensors, misplaced
from lesr_torchrl.tasks import get_task, register_task
from lesr_torchrl.train import TrainConfig, train

__all__: list[str] = []

CUDA = torch.cuda.is_available()
gpu = [
    pytest.mark.gpu,
    pytest.mark.skipif(not CUDA, reason="needs a CUDA device"),
]
DEVICES = ["cpu", pytest.param("cuda", marks=gpu)]
SWIMMER = "Swimmer-v5-dev50"

PAIR = """
import numpy as np

def revise_state(s):
    return np.concatenate([s, [float(np.tanh(s).sum())]])

def intrinsic_reward(updated_s):
    return -0.1 * abs(float(updated_s[-1]))
"""


@pytest.fixture(scope="module", autouse=True)
def _tasks():
    register_task(
        dataclasses.replace(get_task("Swimmer-v5"), id=SWIMMER, max_episode_steps=50),
        overwrite=True,
    )


def _tiny(algo: str = "td3", **kw) -> TrainConfig:
    base = dict(
        algo=algo,
        steps=300,
        random_steps=100,
        eval_every=150,
        eval_episodes=1,
        raise_errors=True,
        hidden=(16, 16),
        batch_size=32,
        frames_per_batch=25,
    )
    if algo == "ppo":
        base.update(batch_size=50, ppo_minibatch=25, ppo_epochs=1, random_steps=0)
    base.update(kw)
    return TrainConfig(**base)


class _Capture:
    """Keeps the ``_Run`` of the next ``train()`` (its learner, buffer, acting policy)."""

    def __init__(self, monkeypatch):
        self.run = None
        finish = trainer._Run.finish

        def keep(run):
            self.run = run
            finish(run)

        monkeypatch.setattr(trainer._Run, "finish", keep)


# ---------------------------------------------------------------- names and hardware
@pytest.mark.parametrize("bad", ["gpu", "cuda:", "cuda:-1", "CPU", "", 0, None])
def test_a_device_name_is_checked_at_construction(bad):
    with pytest.raises(ValueError, match="must be cpu, cuda, cuda:N, mps or auto") as err:
        TrainConfig(device=bad)
    assert "\n" not in str(err.value)


def test_precision_is_checked_against_the_algorithm_and_the_loss():
    assert TrainConfig(precision="bf16-mixed").precision == "bf16-mixed"  # spelling only
    with pytest.raises(ValueError, match="must be one of fp32, bf16-mixed"):
        TrainConfig(precision="bf16")
    with pytest.raises(ValueError, match="algo 'sac' trains in fp32 only"):
        TrainConfig(algo="sac", precision="bf16-mixed")
    with pytest.raises(ValueError, match="needs loss='fast'"):
        TrainConfig(loss="stock", precision="bf16-mixed")


@pytest.mark.skipif(CUDA, reason="this machine has CUDA")
@pytest.mark.parametrize("name", ["cuda", "cuda:0", "cuda:3"])
def test_an_absent_cuda_device_is_refused_in_one_line(name):
    with pytest.raises(ValueError, match="this machine has no CUDA device") as err:
        devices.resolve_device(name)
    assert "\n" not in str(err.value) and "--device cpu" in str(err.value)
    with pytest.raises(ValueError, match="no CUDA device"):
        train("Swimmer-v5", None, _tiny(device=name))


def test_auto_is_the_cpu_without_an_accelerator():
    expected = "cuda" if CUDA else ("mps" if devices._mps_available() else "cpu")
    assert devices.resolve_device("auto").type == expected


@pytest.mark.skipif(devices.cpu_has_bf16(), reason="this CPU has native bfloat16")
def test_bf16_is_refused_on_a_cpu_without_it():
    with pytest.raises(ValueError, match="this CPU has no native bfloat16") as err:
        devices.check_hardware("cpu", "bf16-mixed")
    assert "\n" not in str(err.value)
    with pytest.raises(ValueError, match="no native bfloat16"):
        train("Swimmer-v5", None, _tiny(precision="bf16-mixed"))


def _lesr(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "lesr_torchrl", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=120,
    )


@pytest.mark.skipif(CUDA, reason="this machine has CUDA")
def test_lesr_train_refuses_an_absent_device_before_writing(tmp_path):
    out = tmp_path / "out"
    cases = [
        (["--device", "cuda"], "--device 'cuda': this machine has no CUDA device"),
        (["--device", "gpu"], "--device 'gpu': must be cpu, cuda, cuda:N, mps or auto"),
        (["--precision", "bf16-mixed", "--algo", "sac"], "algo 'sac' trains in fp32 only"),
    ]
    if not devices.cpu_has_bf16():
        cases.append((["--precision", "bf16-mixed"], "this CPU has no native bfloat16"))
    for flags, message in cases:
        done = _lesr("train", "--task", "Swimmer-v5", "--out", str(out), *flags, cwd=tmp_path)
        assert done.returncode == 2, done.stderr
        lines = [line for line in done.stderr.splitlines() if line.strip()]
        assert len(lines) == 1 and message in lines[0], done.stderr
        assert not out.exists() and "Traceback" not in done.stderr
    done = _lesr(
        "run", "--task", "Swimmer-v5", "--llm", "offline", "--preset", "smoke",
        "--device", "cuda", "--out", str(out), cwd=tmp_path,
    )  # fmt: skip
    assert done.returncode == 2 and "no CUDA device" in done.stderr and not out.exists()


# ---------------------------------------------------------------- placement
ALGOS = [
    ("td3", {}),
    ("td3", {"loss": "stock"}),
    ("sac", {}),
    ("ddpg", {}),
    ("crossq", {"algo_options": {"critic_hidden": (16, 16)}}),
    ("redq", {"algo_options": {"utd_ratio": 2, "num_critics": 3}}),
    ("ppo", {}),
]


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize(("algo", "extra"), ALGOS, ids=[a + str(len(e)) for a, e in ALGOS])
def test_every_tensor_the_learner_owns_is_on_its_device(monkeypatch, device, algo, extra):
    capture = _Capture(monkeypatch)
    result = train(SWIMMER, PAIR, _tiny(algo, device=device, **extra))
    assert result.status == "ok", result.error
    run = capture.run
    learner = run.parts
    assert learner.device.type == device
    names = [name for name, _ in learner_tensors(learner)]
    assert any(".state[" in n for n in names)  # optimizer moments exist by now
    assert any("target" in n for n in names) or algo == "ppo"
    assert misplaced(learner, torch.device(device)) == []
    if run.buffer is not None:  # the replay buffer's storage
        stored = run.buffer.storage[: len(run.buffer)]
        assert {t.device.type for t in stored.values(True, True)} == {device}
    # the env acts on the CPU: with the learner itself there, with a copy elsewhere
    acting = [t for t in run.acting.collect.state_dict().values() if isinstance(t, torch.Tensor)]
    assert {t.device.type for t in acting} == {"cpu"}
    assert run.acting.copied is (device != "cpu")


def test_a_builder_leaving_a_tensor_elsewhere_is_refused_by_name(monkeypatch):
    from lesr_torchrl.objectives import td3 as td3_mod

    build = td3_mod.build

    def leaky(*args, **kwargs):  # a plug-in builder creating a tensor on a fixed device
        learner = build(*args, **kwargs)
        learner.parts.qvalue.register_buffer("stray", torch.zeros(3, device="meta"))
        return learner

    monkeypatch.setattr(td3_mod, "build", leaky)
    cfg = _tiny().resolved(get_task("Swimmer-v5"))
    with pytest.raises(TypeError, match=r"left 1 tensor\(s\) off cpu: qvalue.stray;") as err:
        make_learner(cfg, 8, Bounded(-1.0, 1.0, (2,)), obs_key="obs")
    assert "\n" not in str(err.value)


# ---------------------------------------------------------------- the acting copy
class _LearnerReads(TorchFunctionMode):
    """Counts torch calls that read a tensor of the learner's (by storage) outside the
    learner's own updates and the acting policy's refresh: on an accelerator each one
    would be a transfer."""

    def __init__(self, learner):
        super().__init__()
        self.storages = {t.untyped_storage().data_ptr() for _, t in learner_tensors(learner)}
        self.inside = 0
        self.reads: list[str] = []

    def __torch_function__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        if not self.inside:
            for value in tree_flatten((args, kwargs))[0]:
                if isinstance(value, torch.Tensor) and value.untyped_storage().data_ptr() in (
                    self.storages
                ):
                    self.reads.append(getattr(func, "__name__", str(func)))
                    break
        return func(*args, **kwargs)


def _inside(mode: _LearnerReads, fn):
    @functools.wraps(fn)
    def wrapped(*args, **kwargs):
        mode.inside += 1
        try:
            return fn(*args, **kwargs)
        finally:
            mode.inside -= 1

    return wrapped


@pytest.mark.parametrize(
    ("algo", "fpb", "device"),
    [
        ("td3", 25, "cpu"),
        ("td3", 1, "cpu"),
        ("sac", 25, "cpu"),
        ("ppo", 50, "cpu"),
        pytest.param("td3", 25, "cuda", marks=gpu),
        pytest.param("ppo", 50, "cuda", marks=gpu),
    ],
)
def test_the_acting_copy_is_refreshed_once_per_batch_and_nothing_is_read_per_step(
    monkeypatch, algo, fpb, device
):
    """A learner acting through a copy (what an accelerator's run does; on the CPU
    forced): on the CPU the same run bit for bit as acting with the learner itself; one
    refresh per batch; no torch call of the collection or the evaluation touches a
    tensor of the learner (on a GPU, each would be a transfer)."""
    cfg = _tiny(algo, frames_per_batch=fpb) if algo != "ppo" else _tiny(algo)
    cfg = dataclasses.replace(cfg, device=device)
    plain = train(SWIMMER, PAIR, cfg) if device == "cpu" else None
    capture = _Capture(monkeypatch)
    modes = []
    real_make = make_learner

    def copying(*args, **kwargs):
        learner = real_make(*args, acting_copy=True, **kwargs)
        mode = _LearnerReads(learner)
        learner.learn = _inside(mode, learner.learn)
        learner.learn_batch = _inside(mode, learner.learn_batch)
        real_acting = _inside(mode, learner.acting_policy)

        def acting_policy():
            acting = real_acting()
            acting.sync = _inside(mode, acting.sync)
            return acting

        learner.acting_policy = acting_policy
        mode.__enter__()
        modes.append(mode)
        return learner

    monkeypatch.setattr("lesr_torchrl.objectives.make_learner", copying)
    finish = trainer._Run.finish

    def stop_counting(run):
        for mode in modes:  # the closing spectral norm reads the learner: not a step
            mode.__exit__(None, None, None)
        finish(run)

    monkeypatch.setattr(trainer._Run, "finish", stop_counting)
    copied = train(SWIMMER, PAIR, cfg)
    run = capture.run
    assert copied.status == "ok", copied.error
    if plain is not None:
        assert copied.eval_curve == plain.eval_curve
        assert copied.lipschitz == plain.lipschitz
        ours = copied.episode_stats["train_extrinsic_returns"]
        assert ours == plain.episode_stats["train_extrinsic_returns"]
    (mode,) = modes
    assert mode.reads == [], mode.reads[:5]
    batches = cfg.steps // (fpb if algo != "ppo" else cfg.batch_size)
    assert run.acting.copied
    assert run.acting.syncs == 1 + batches  # at the start, then once per batch
    assert run.acting.transfers == run.acting.syncs * len(run.acting._groups)


def test_search_config_checks_the_device_and_reserves_gpus_on_ray():
    from lesr_torchrl.search import SearchConfig

    assert SearchConfig(task="Hopper-v5").gpus_per_training() == 0.0
    assert SearchConfig(task="Hopper-v5", device="cuda:1").gpus_per_training() == 1.0
    assert SearchConfig(task="Hopper-v5", device="cuda", num_gpus=0.5).gpus_per_training() == 0.5
    with pytest.raises(ValueError, match="must be cpu, cuda, cuda:N, mps or auto"):
        SearchConfig(task="Hopper-v5", device="gpu")
    with pytest.raises(ValueError, match="algo 'sac' trains in fp32 only"):
        SearchConfig(task="Hopper-v5", algo="sac", precision="bf16-mixed")
    with pytest.raises(ValueError, match="num_gpus must be a number >= 0"):
        SearchConfig(task="Hopper-v5", num_gpus=-1)


def test_acting_policy_sync_copies_every_parameter_and_buffer():
    spec = Bounded(-1.0, 1.0, (2,))
    learner = make_parts("ppo", 3, spec, obs_key="obs", hidden=(4,), lr=1e-3, gamma=0.99)
    twin = make_parts("ppo", 3, spec, obs_key="obs", hidden=(4,), lr=1e-3, gamma=0.99)
    acting = ActingPolicy(learner, lambda: twin)
    assert acting.copied and acting.collect is twin.collect_policy and acting.syncs == 1
    with torch.no_grad():
        for p in learner.actor.parameters():
            p.add_(1.0)
    learner.parts.norm.update(torch.randn(10, 3))  # float64 buffers
    acting.sync()
    mine, theirs = learner.actor.state_dict(), twin.actor.state_dict()
    assert all(torch.equal(mine[k], theirs[k]) for k in mine)
    assert acting.syncs == 2 and acting.transfers == 2 * len({t.dtype for t in mine.values()})
    plain = ActingPolicy(learner)
    plain.sync()
    assert not plain.copied and plain.syncs == 0 and plain.collect is learner.collect_policy


# ---------------------------------------------------------------- checkpoints
@pytest.mark.parametrize(("first", "then"), [("cpu", "auto"), *[pytest.param(
    a, b, marks=gpu) for a, b in [("cuda", "cpu"), ("cpu", "cuda")]]])  # fmt: skip
def test_a_checkpoint_continues_on_another_device(tmp_path, first, then):
    import shutil

    ckpt, again = tmp_path / "ckpt.pt", tmp_path / "again.pt"
    cfg = _tiny(steps=300)
    whole = train(SWIMMER, PAIR, dataclasses.replace(cfg, device=first))
    part = train(SWIMMER, PAIR, dataclasses.replace(cfg, device=first), checkpoint=ckpt,
                 stop_at=150)  # fmt: skip
    assert part.status == "ok" and ckpt.exists()
    shutil.copy(ckpt, again)
    rest = train(SWIMMER, PAIR, dataclasses.replace(cfg, device=then), checkpoint=ckpt)
    assert rest.status == "ok", rest.error
    assert rest.segments == [[0, 150], [150, 300]]
    assert rest.eval_curve[0] == whole.eval_curve[0]
    same = train(SWIMMER, PAIR, dataclasses.replace(cfg, device=first), checkpoint=again)
    if torch.device(first).type == devices.resolve_device(then).type:
        assert rest.eval_curve == same.eval_curve  # the device setting changed nothing


# ---------------------------------------------------------------- bf16-mixed
class _Dtypes(TorchFunctionMode):
    def __init__(self):
        super().__init__()
        self.seen: dict[str, set] = {}

    def __torch_function__(self, func, types, args=(), kwargs=None):
        out = func(*args, **(kwargs or {}))
        name = getattr(func, "__name__", str(func))
        if name in ("linear", "baddbmm") and isinstance(out, torch.Tensor):
            self.seen.setdefault(name, set()).add(out.dtype)
        return out


def _bf16_allowed(monkeypatch):
    monkeypatch.setattr(devices, "bf16_supported", lambda device: True)


def test_bf16_mixed_runs_the_matmuls_in_bf16_and_keeps_the_rest_in_fp32(monkeypatch):
    _bf16_allowed(monkeypatch)
    spec = Bounded(-1.0, 1.0, (2,))
    cfg = _tiny(precision="bf16-mixed").resolved(get_task("Swimmer-v5"))
    torch.manual_seed(0)
    bf = make_learner(cfg, 5, spec, obs_key="obs")
    torch.manual_seed(0)
    fp = make_learner(dataclasses.replace(cfg, precision="fp32"), 5, spec, obs_key="obs")
    g = torch.Generator().manual_seed(1)
    batch = (
        torch.randn(32, 5, generator=g),
        torch.rand(32, 2, generator=g) * 2 - 1,
        torch.randn(32, 1, generator=g),
        torch.randn(32, 5, generator=g),
        torch.zeros(32, 1, dtype=torch.bool),
    )
    dtypes = _Dtypes()
    with dtypes:
        torch.manual_seed(2)
        q_bf, a_bf, _ = bf.learn(batch, 2)
    torch.manual_seed(2)
    q_fp, a_fp, _ = fp.learn(batch, 2)
    assert dtypes.seen == {"linear": {torch.bfloat16}, "baddbmm": {torch.bfloat16}}
    assert q_bf.dtype == a_bf.dtype == torch.float32  # the reductions
    assert q_bf.item() != q_fp.item()
    assert abs(q_bf.item() - q_fp.item()) <= 0.05 * abs(q_fp.item()) + 1e-3
    assert abs(a_bf.item() - a_fp.item()) <= 0.05 * abs(a_fp.item()) + 1e-3
    for name, t in learner_tensors(bf):  # master weights, targets, moments
        if t.is_floating_point():
            assert t.dtype == torch.float32, name
    # the TD target in float32: the loss's target from a float32 next value
    loss = bf.parts.loss
    with torch.no_grad():
        value = loss.value_loss_from(*batch)
    assert value.dtype == torch.float32


def test_bf16_mixed_trains_end_to_end(monkeypatch):
    _bf16_allowed(monkeypatch)
    result = train(SWIMMER, PAIR, _tiny(precision="bf16-mixed"))
    assert result.status == "ok", result.error
    assert result.config["precision"] == "bf16-mixed"
    fp = train(SWIMMER, PAIR, _tiny())
    assert result.eval_curve != fp.eval_curve  # another arithmetic
    assert [s for s, _ in result.eval_curve] == [s for s, _ in fp.eval_curve]


def test_fp32_losses_are_read_once_per_batch_and_equal_the_per_update_reads():
    losses = [(torch.tensor(1.5), float("nan")), (torch.tensor(2.0), torch.tensor(-3.0))]
    assert trainer._host_losses([(q, None if i == 0 else a) for i, (q, a) in
                                 enumerate(losses)]) == [(1.5, None), (2.0, -3.0)]  # fmt: skip
    assert trainer._host_losses([(1.0, None), (2.0, 4.0)]) == [(1.0, None), (2.0, 4.0)]


def test_a_nonfinite_loss_is_reported_at_its_update(monkeypatch):
    from lesr_torchrl.objectives.td3 import TD3Learner

    learn = TD3Learner.learn

    def poisoned(self, sample, update):
        q, a, actor = learn(self, sample, update)
        return (q * float("nan") if update >= 7 else q), a, actor

    monkeypatch.setattr(TD3Learner, "learn", poisoned)
    result = train(SWIMMER, PAIR, _tiny(raise_errors=False))
    assert result.status == "diverged" and result.diverged_step == 100 + 7
    assert "critic nan" in result.error


def test_direct_sampler_draws_on_the_storage_device():
    from torchrl.data import LazyTensorStorage, ReplayBuffer

    from lesr_torchrl.objectives.parts import DirectSampler

    rb = ReplayBuffer(storage=LazyTensorStorage(10, device="cpu"), batch_size=4)
    data = TensorDict(
        {
            "obs": torch.arange(10.0).unsqueeze(-1),
            "action": torch.zeros(10, 1),
            "next": {
                "obs": torch.zeros(10, 1),
                "reward": torch.zeros(10, 1),
                "terminated": torch.zeros(10, 1, dtype=torch.bool),
            },
        },
        [10],
    )
    rb.extend(data)
    torch.manual_seed(0)
    obs = DirectSampler(rb, 4, "obs")()[0]
    torch.manual_seed(0)
    assert torch.equal(obs.squeeze(-1), torch.randint(0, 10, (4,)).float())


def test_lesr_train_resume_may_change_the_device_alone(tmp_path):
    out = tmp_path / "run"
    flags = ["--steps", "200", "--random-steps", "100", "--eval-every", "100"]
    flags += ["--eval-episodes", "1", "--hidden", "8", "8", "--no-progress"]
    done = _lesr("train", "--task", "Swimmer-v5", "--out", str(out), *flags, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    again = _lesr("train", "--resume", str(out), "--device", "auto", "--no-progress", cwd=tmp_path)
    assert again.returncode == 0 and "seeds (none) to train" in again.stderr, again.stderr
    for extra, message in [
        (["--device", "gpu"], "--device 'gpu': must be cpu, cuda, cuda:N, mps or auto"),
        (["--precision", "fp32"], "drop --precision"),
    ]:
        bad = _lesr("train", "--resume", str(out), *extra, cwd=tmp_path)
        lines = [line for line in bad.stderr.splitlines() if line.strip()]
        assert bad.returncode == 2 and len(lines) == 1 and message in lines[0], bad.stderr

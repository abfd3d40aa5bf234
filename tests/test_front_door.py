"""The front door: the package root's names, ``lesr --version``, ``python -m
lesr_torchrl``, a light import, and the README's TorchRL snippet run as written on
four kinds of task (plain MuJoCo, Ant without contact forces, a Gym-Robotics dict
observation, a custom reward), with the wrong base env refused in one line.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

import lesr_torchrl

__all__: list[str] = []

ROOT = Path(__file__).resolve().parents[1]
_ENV = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1"}

# A pair that fits any task: the source state and its norm; the checker validates it.
GENERIC_PAIR = """\
import numpy as np


def revise_state(s):
    return np.concatenate([s, [np.linalg.norm(s)]])


def intrinsic_reward(updated_s):
    return -0.01 * float(updated_s[-1])
"""


def _python(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, *args], capture_output=True, text=True, env=_ENV, timeout=120
    )


def test_every_front_door_name_imports():
    for name in lesr_torchrl.__all__:
        assert getattr(lesr_torchrl, name) is not None, name
    from lesr_torchrl import train
    from lesr_torchrl.train import train as train_fn

    # `train` stays the function even after its submodule was imported.
    assert train is train_fn and lesr_torchrl.train is train_fn
    assert sorted(dir(lesr_torchrl)) == sorted(lesr_torchrl.__all__)


def test_importing_the_package_imports_no_torch():
    code = (
        "import sys, lesr_torchrl; "
        "heavy = [m for m in ('torch', 'torchrl', 'tensordict', 'anthropic', 'openai', "
        "'gymnasium') if m in sys.modules]; print(heavy)"
    )
    proc = _python("-c", code)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"


def test_the_issue_import_line():
    proc = _python(
        "-c",
        "from lesr_torchrl import make_env, lesr_transforms, LipschitzMonitor, check_code, train",
    )
    assert proc.returncode == 0, proc.stderr


def test_version_and_python_m():
    proc = _python("-m", "lesr_torchrl", "--version")
    assert (
        proc.returncode == 0 and proc.stdout.strip() == f"lesr-torchrl {lesr_torchrl.__version__}"
    )
    proc = _python("-m", "lesr_torchrl", "--help")
    assert proc.returncode == 0 and "usage: lesr" in proc.stdout and "--version" in proc.stdout


def test_verbose_after_the_subcommand():
    from lesr_torchrl.cli import build_parser

    parser = build_parser()
    args = parser.parse_args(["-v", "tasks", "-vv"])
    assert args.verbose + args.verbose_after == 3
    assert not hasattr(parser.parse_args(["tasks"]), "verbose_after")


def test_lesr_tasks_starts_in_under_a_second():
    best = float("inf")
    for _ in range(3):  # best of 3: the machine is shared
        t0 = time.perf_counter()
        proc = _python("-m", "lesr_torchrl", "tasks")
        best = min(best, time.perf_counter() - t0)
        assert proc.returncode == 0, proc.stderr
    assert best < 1.0, f"lesr tasks took {best:.2f} s"


def _readme_snippet() -> str:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    start = text.index("In your own TorchRL script")
    return re.search(r"```python\n(.*?)```", text[start:], re.S).group(1)


@pytest.mark.parametrize("task_id", ["Swimmer-v5", "Ant-v5", "AntMaze-Open", "Walker2d-Jump"])
def test_readme_snippet_runs_as_written(task_id, tmp_path, monkeypatch):
    from torchrl.envs.utils import check_env_specs

    snippet = _readme_snippet()
    assert 'get_task("Swimmer-v5")' in snippet and "make_base_env(task" in snippet
    if task_id != "Swimmer-v5":  # swimmer_pair.py reads Swimmer's dims
        (tmp_path / "pair.py").write_text(GENERIC_PAIR)
        snippet = snippet.replace('"Swimmer-v5"', repr(task_id)).replace(
            '"examples/swimmer_pair.py"', repr(str(tmp_path / "pair.py"))
        )
    monkeypatch.chdir(ROOT)
    scope: dict = {}
    exec(compile(snippet, "README.md", "exec"), scope)
    assert scope["verdict"].accepted, scope["verdict"].reason
    env = scope["env"]
    check_env_specs(env)
    td = env.rollout(5)
    d = scope["task"].source_dim
    assert td[scope["policy_in"]].shape[-1] == d + scope["verdict"].checked.n_features
    assert td["next", "intrinsic_reward"].abs().sum() > 0


def test_the_wrong_base_env_is_refused_in_one_line():
    from torchrl.envs import GymEnv, TransformedEnv

    from lesr_torchrl import get_task, lesr_transforms

    jump = get_task("Walker2d-Jump")
    with pytest.raises(ValueError) as err:
        TransformedEnv(GymEnv(jump.env_id), lesr_transforms(jump, None, mode="baseline"))
    assert str(err.value) == (
        "task Walker2d-Jump trains on its own reward "
        "(lesr_torchrl.tasks.custom_rewards:walker_jump_reward) but GymEnv does not "
        "compute it; build the env with lesr_torchrl.make_base_env(task)"
    )
    ant = get_task("Ant-v5")
    with pytest.raises(ValueError) as err:
        TransformedEnv(GymEnv("Ant-v5"), lesr_transforms(ant, None, mode="baseline"))
    assert str(err.value) == (
        "task Ant-v5: observation has 105 dims but the task describes 27; "
        "build the env with lesr_torchrl.make_base_env(task)"
    )


def test_the_check_follows_the_chain_where_it_is_put():
    import functools

    from torchrl.envs import Compose, GymEnv, SerialEnv, StepCounter, TransformedEnv

    from lesr_torchrl import get_task, lesr_transforms, make_base_env

    jump = get_task("Walker2d-Jump")
    # Appended after another transform, and inside an outer Compose.
    env = TransformedEnv(make_base_env(jump), StepCounter())
    env.append_transform(lesr_transforms(jump, None, mode="baseline"))
    assert env.rollout(2)["joint_state"].shape == (2, 17)
    with pytest.raises(ValueError, match="does not compute it"):
        TransformedEnv(GymEnv("Walker2d-v5"), Compose(lesr_transforms(jump, None, mode="baseline")))
    # Batched: sub-envs from make_base_env are known to carry the reward; others are not.
    serial = SerialEnv(2, functools.partial(make_base_env, jump))
    TransformedEnv(serial, lesr_transforms(jump, None, mode="baseline"))
    with pytest.raises(ValueError, match="SerialEnv does not compute it"):
        TransformedEnv(
            SerialEnv(2, lambda: GymEnv("Walker2d-v5")),
            lesr_transforms(jump, None, mode="baseline"),
        )


def test_every_python_block_of_the_torchrl_section_runs_in_order(monkeypatch):
    """The section's blocks build on each other (the env, then the replay buffer, then
    the testing helper): run as a user pastes them, one after the other."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    start = text.index("## In your own TorchRL script")
    section = text[start : text.index("\n## ", start + 1)]
    blocks = re.findall(r"```python\n(.*?)```", section, re.S)
    assert len(blocks) >= 3
    monkeypatch.chdir(ROOT)
    scope: dict = {}
    for i, block in enumerate(blocks):
        exec(compile(block, f"README.md block {i}", "exec"), scope)
    assert scope["rb"].sample(4)["next", "joint_state"].shape == (4, 18)

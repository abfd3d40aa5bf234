"""The wheel installs beside a user's own torch stack without replacing it.

A fresh virtualenv gets the tested torch, torchrl and tensordict first (from
``constraints.txt``), as a user's environment would already hold them; then
``pip install lesr_torchrl-*.whl`` must leave their versions as they were. Slow:
it installs the whole dependency set into the new venv.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

__all__: list[str] = []

ROOT = Path(__file__).resolve().parents[1]
STACK = ("torch", "torchrl", "tensordict", "numpy")
# Without PYTHONPATH: a checkout on it would count as lesr-torchrl already installed.
_ENV = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}


def _run(cmd: list[str], **kw) -> str:
    print("$", " ".join(str(c) for c in cmd), flush=True)
    out = subprocess.run(cmd, check=True, capture_output=True, text=True, env=_ENV, **kw)
    return out.stdout


def _pinned(constraints: Path, name: str) -> str:
    for line in constraints.read_text().splitlines():
        if line.lower().startswith(f"{name}=="):
            return line.strip()
    raise AssertionError(f"{name} is not pinned in {constraints}")


def _versions(pip: list[str]) -> dict[str, str]:
    freeze = _run([*pip, "freeze", "--all"])
    found = {}
    for line in freeze.splitlines():
        name, _, version = line.partition("==")
        if name.lower() in STACK:
            found[name.lower()] = version
    return found


@pytest.mark.slow
@pytest.mark.timeout(3600)
def test_wheel_leaves_the_users_torch_stack_alone(tmp_path):
    dist = tmp_path / "dist"
    egg_info = ROOT / "lesr_torchrl.egg-info"
    had_egg_info = egg_info.exists()
    # No build isolation: the build backend is this environment's setuptools.
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
          "-w", str(dist), str(ROOT)])  # fmt: skip
    if not had_egg_info:  # setuptools leaves it in the checkout
        shutil.rmtree(egg_info, ignore_errors=True)
    (wheel,) = dist.glob("lesr_torchrl-*.whl")

    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", str(venv)])
    pip = [str(venv / "bin" / "python"), "-m", "pip"]
    constraints = ROOT / "constraints.txt"
    stack = [_pinned(constraints, n) for n in ("torch", "torchrl", "tensordict")]
    _run([*pip, "install", "-q", *stack])
    before = _versions(pip)
    print("before:", before)

    out = _run([*pip, "install", str(wheel)])
    print(out.strip())
    after = _versions(pip)
    print("after: ", after)

    assert after == before
    assert "lesr-torchrl" in out.splitlines()[-1]  # pip's "Successfully installed ..."
    print(_run([str(venv / "bin" / "lesr"), "--version"]).strip())

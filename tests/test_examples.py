"""The examples run: the TorchRL TD3 script on a tiny budget, and the user's pytest file."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"

# Hopper: random actions end episodes within a few dozen steps, so the Lipschitz
# monitor sees complete trajectories on a tiny budget.
_HOPPER_PAIR = """import numpy as np


def revise_state(s):
    s = np.asarray(s, dtype=np.float64)
    upright = np.cos(s[1])
    speed = s[5] ** 2
    return np.concatenate([s, [upright, speed]])


def intrinsic_reward(updated_s):
    return float(updated_s[11])
"""


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def test_td3_script_trains_with_a_pair_and_reports(tmp_path):
    code = tmp_path / "hopper_pair.py"
    code.write_text(_HOPPER_PAIR)
    out = tmp_path / "result.json"
    cmd = [
        sys.executable,
        str(EXAMPLES / "td3_lesr.py"),
        "--task", "Hopper-v5", "--code", str(code), "--steps", "400",
        "--random-steps", "200", "--eval-every", "200", "--eval-episodes", "1",
        "--hidden", "32", "32", "--batch-size", "32", "--buffer-size", "400",
        "--json", str(out),
    ]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=400, env=_env(), cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = [line for line in proc.stdout.splitlines() if line.strip()]
    result = json.loads(out.read_text())
    assert lines[-1] == f"final eval score {result['score']:.3f}"
    assert [s for s, _ in result["eval_curve"]] == [200, 400]
    assert result["mode"] == "lesr" and result["steps"] == 400
    # One update per env step once the random phase is over (collected in 50-step
    # batches, so the batch that reaches 200 frames is the first one trained on).
    assert result["updates"] == 400 - 200 + 50
    # One constant per joint-state dim: 11 Hopper dims + the 2 features.
    assert len(result["lipschitz"]) == 13 and result["source_dim"] == 11
    assert result["lipschitz_names"][0] == "torso_z"
    assert all(v >= 0 for v in result["lipschitz"])
    assert any(line.startswith("largest Lipschitz constant: ") for line in lines)


def test_td3_script_rejects_a_bad_pair(tmp_path):
    code = tmp_path / "bad.py"
    code.write_text("import os\ndef revise_state(s):\n    return s\n")
    cmd = [sys.executable, str(EXAMPLES / "td3_lesr.py"), "--task", "Hopper-v5"]
    cmd += ["--code", str(code), "--steps", "10"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=_env(), cwd=ROOT)
    assert proc.returncode != 0
    assert "was rejected" in proc.stderr and "import" in proc.stderr


@pytest.mark.timeout(400)
def test_the_users_pytest_example_passes():
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider"]
    cmd += [str(EXAMPLES / "test_my_pair.py")]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=380, env=_env(), cwd=ROOT)
    assert proc.returncode == 0, proc.stdout[-3000:]
    # 4 tests of the pair, the 11 checks of torchrl's transform contract, check_pair.
    assert "16 passed" in proc.stdout


def test_the_pair_example_runs_as_a_script_and_says_so():
    cmd = [sys.executable, str(EXAMPLES / "test_my_pair.py")]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=_env(), cwd=ROOT)
    assert proc.returncode == 0, proc.stdout[-3000:]
    assert "test_the_checker_accepts_the_pair PASSED" in proc.stdout and "16 passed" in proc.stdout
    assert "test_torchrls_transform_contract[transform_rb] PASSED" in proc.stdout


def test_td3_script_help_is_fast_and_shows_defaults():
    import time

    t0 = time.perf_counter()
    cmd = [sys.executable, str(EXAMPLES / "td3_lesr.py"), "--help"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=60, env=_env(), cwd=ROOT)
    elapsed = time.perf_counter() - t0
    assert proc.returncode == 0
    assert "(default: 1000000)" in proc.stdout and "(default: Swimmer-v5)" in proc.stdout
    assert elapsed < 2.0, f"--help took {elapsed:.2f} s"  # no torch import

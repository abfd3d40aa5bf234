"""`lesr --help`, `lesr tasks`, `lesr prompt` and the help of every command answer at once
and import nothing heavy."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from lesr_torchrl.tasks import PAPER_TASK_IDS, get_task

LIMIT_S = 1.5
HEAVY = ("torch", "torchrl", "tensordict", "anthropic", "gymnasium", "gymnasium_robotics", "mujoco")
_LESR = Path(sys.executable).parent / "lesr"
_ENV = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1"}


def _run(args: list[str]) -> tuple[float, subprocess.CompletedProcess]:
    """Best wall time of 3 runs (the machine is shared), and the last result."""
    cmd = [str(_LESR)] if _LESR.exists() else [sys.executable, "-m", "lesr_torchrl.cli"]
    best = float("inf")
    for _ in range(3):
        start = time.perf_counter()
        proc = subprocess.run(cmd + args, capture_output=True, text=True, env=_ENV, timeout=60)
        best = min(best, time.perf_counter() - start)
        if best < LIMIT_S:
            break
    return best, proc


@pytest.mark.parametrize(
    "args",
    [
        ["--help"],
        ["tasks"],
        ["tasks", "--json"],
        ["prompt", "--task", "Swimmer-v5"],
        ["tasks", "--help"],
        ["prompt", "--help"],
        ["run", "--help"],  # flags generated from SearchConfig, still at once
        ["train", "--help"],
    ],
)
def test_commands_answer_fast(args):
    elapsed, proc = _run(args)
    assert proc.returncode == 0, proc.stderr
    assert elapsed < LIMIT_S, f"`lesr {' '.join(args)}` took {elapsed:.2f} s"
    if "--help" in args:
        assert "example" in proc.stdout


def test_tasks_json_lists_the_paper_tasks():
    _, proc = _run(["tasks", "--json"])
    rows = {r["id"]: r for r in json.loads(proc.stdout)}
    assert set(PAPER_TASK_IDS) <= set(rows) and len(PAPER_TASK_IDS) == 12
    keys = {"id", "env_id", "source_dim", "action_dim", "metric", "family", "intrinsic_weight"}
    for task_id in PAPER_TASK_IDS:
        task = get_task(task_id)
        assert set(rows[task_id]) == keys
        assert rows[task_id] == {
            "id": task.id,
            "env_id": task.env_id,
            "source_dim": task.source_dim,
            "action_dim": task.action_dim,
            "metric": task.metric,
            "family": task.family,
            "intrinsic_weight": task.intrinsic_weight,
        }
    assert rows["FetchPush"]["source_dim"] == 28 and rows["FetchPush"]["metric"] == "success"


def test_prompt_command_prints_the_initial_prompt():
    from lesr_torchrl.prompts import initial_prompt

    _, proc = _run(["prompt", "--task", "FetchPush", "--kind", "initial"])
    assert proc.stdout == initial_prompt("FetchPush") + (
        "" if initial_prompt("FetchPush").endswith("\n") else "\n"
    )
    _, bad = _run(["prompt", "--task", "NoSuchTask"])
    assert bad.returncode == 2 and "Swimmer-v5" in bad.stderr


def test_prompt_command_analysis_and_task_file(tmp_path):
    cands = [
        {
            "code": "# my code",
            "score": 12.5,
            "status": "ok",
            "lipschitz": [0.5] * 9,
            "source_dim": 8,
        }
    ]
    (tmp_path / "c.json").write_text(json.dumps(cands))
    _, proc = _run(
        [
            "prompt",
            "--task",
            "Swimmer-v5",
            "--kind",
            "analysis",
            "--results",
            str(tmp_path / "c.json"),
            "--feedback",
            "none",
        ]
    )
    assert proc.returncode == 0 and "# my code" in proc.stdout and "Lipschitz" not in proc.stdout
    spec = get_task("Swimmer-v5").to_dict()
    spec["id"] = "FileSwimmer"
    (tmp_path / "t.json").write_text(json.dumps(spec))
    _, proc = _run(["tasks", "--json", "--file", str(tmp_path / "t.json")])
    assert "FileSwimmer" in [r["id"] for r in json.loads(proc.stdout)]
    _, proc = _run(["prompt", "--task", "FileSwimmer", "--task-file", str(tmp_path / "t.json")])
    assert proc.returncode == 0 and "s[7] (rotor2_angular_velocity)" in proc.stdout


_PROBE = """
import contextlib, io, json, sys
from lesr_torchrl.cli import build_parser, main
build_parser()
with contextlib.redirect_stdout(io.StringIO()):
    main(["tasks"])
    main(["tasks", "--json"])
    main(["tasks", "--show", "Ant-v5"])
    main(["prompt", "--task", "AntMaze-Large"])
print(json.dumps(sorted({m.split(".")[0] for m in sys.modules})))
"""


def test_no_heavy_module_is_imported():
    proc = subprocess.run(
        [sys.executable, "-c", _PROBE], capture_output=True, text=True, env=_ENV, timeout=60
    )
    assert proc.returncode == 0, proc.stderr
    loaded = set(json.loads(proc.stdout.strip().splitlines()[-1]))
    assert not loaded & set(HEAVY), sorted(loaded & set(HEAVY))

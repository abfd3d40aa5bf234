"""The report of a run directory: tables in the paper's form, plots, partial runs."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest

from lesr_torchrl.codegen.types import CheckedCode
from lesr_torchrl.commands.report import run as report_command
from lesr_torchrl.report import (
    _mean_std_curve,
    _seeds,
    collect_run,
    final_table,
    rpi_is_fragile,
    write_report,
)
from lesr_torchrl.results import CandidateResult

__all__: list[str] = []


def _json(path: Path, obj) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(obj))


def _result(score: float, lipschitz: list[float], curve, seed: int = 0, status: str = "ok"):
    names = ["x", "y", "vel_sq", "dist"][: len(lipschitz)]
    return CandidateResult(
        task="Swimmer-v5",
        algo="td3",
        seed=seed,
        status=status,
        score=score,
        eval_curve=curve,
        lipschitz=lipschitz,
        lipschitz_names=names,
        lipschitz_source_dim=2,
    ).to_dict()


def _checked(n_features: int) -> dict:
    code = "def revise_state(s): ..."
    return CheckedCode(code, "Swimmer-v5", 2, 2 + n_features, n_features, True).to_dict()


@pytest.fixture
def run_dir(tmp_path: Path) -> Path:
    d = tmp_path / "run"
    _json(
        d / "config.json",
        {
            "task": "Swimmer-v5",
            "llm": "offline",
            "samples": 3,
            "iterations": 1,
            "seeds": [0, 1],
            "algo": "td3",
            "method": "lesr",
            "n_small": 100,
            "n_final": 200,
        },
    )
    c0, c1, c2 = (d / "iter_0" / f"cand_{k}" for k in range(3))
    _json(c0 / "check.json", {"accepted": True, "attempts": 1, "checked": _checked(2)})
    _json(c0 / "result.json", _result(12.5, [0.5, 1.0, 3.0, 2.0], [(0, 1.0), (100, 12.5)]))
    _json(c1 / "check.json", {"accepted": True, "attempts": 2, "checked": _checked(1)})
    _json(
        c1 / "result.json",
        _result(float("nan"), [], [], status="failed") | {"error": "boom\nValueError: bad"},
    )
    _json(
        c2 / "check.json", {"accepted": False, "attempts": 3, "reasons": ["r1", "no revise_state"]}
    )
    _json(
        d / "best" / "summary.json",
        {
            "found": True,
            "iteration": 0,
            "sample": 0,
            "score": 12.5,
            "n_features": 2,
            "lipschitz": [0.5, 1.0, 3.0, 2.0],
            "lipschitz_names": ["x", "y", "vel_sq", "dist"],
            "source_dim": 2,
        },
    )
    (d / "best" / "code.py").write_text("def revise_state(s):\n    return s\n")
    for arm, scores in (("baseline", (10.0, 20.0)), ("best", (30.0, 40.0))):
        for seed, score in enumerate(scores):
            curve = [(0, 0.0), (100, score / 2), (200, score)]
            _json(
                d / "final" / f"{arm}_seed{seed}" / "result.json",
                _result(score, [1.0, 1.0], curve, seed),
            )
    _json(
        d / "final" / "summary.json",
        {
            "task": "Swimmer-v5",
            "metric": "return",
            "improvement_name": "RPI",
            "seeds": [0, 1],
            "n_final": 200,
            "algo": "td3",
            "method": "lesr",
            "improvement": (35 - 15) / 15 * 100,
            "baseline": {
                "scores": [10.0, 20.0],
                "statuses": ["ok", "ok"],
                "mean": 15.0,
                "std": 5.0,
            },
            "best": {"scores": [30.0, 40.0], "statuses": ["ok", "ok"], "mean": 35.0, "std": 5.0},
        },
    )
    return d


def test_final_table_paper_form_rpi_and_pi():
    final = {
        "task": "Swimmer-v5",
        "improvement_name": "RPI",
        "algo": "td3",
        "improvement": (35 - 15) / 15 * 100,
        "baseline": {"mean": 15.0, "std": 5.0},
        "best": {"mean": 35.0, "std": 5.0},
    }
    assert (
        final_table(final).splitlines()[-1]
        == "| Swimmer-v5 | 15.00 ± 5.00 | 35.00 ± 5.00 | +133.3% |"
    )
    pi = {
        "task": "FetchPush",
        "improvement_name": "PI",
        "algo": "td3",
        "improvement": 25.0,
        "baseline": {"mean": 0.1, "std": 0.0},
        "best": {"mean": 0.35, "std": 0.05},
    }
    assert (
        final_table(pi).splitlines()[-1] == "| FetchPush | 0.10 ± 0.00 | 0.35 ± 0.05 | +25.0 pp |"
    )


def test_rpi_on_a_baseline_near_zero_is_marked_and_explained(run_dir: Path):
    final = json.loads((run_dir / "final" / "summary.json").read_text())
    final["baseline"].update(mean=-0.97, scores=[-0.9, -1.04])
    final["best"].update(mean=8.3, scores=[8.0, 8.6])
    final["improvement"] = (8.3 + 0.97) / 0.97 * 100
    (run_dir / "final" / "summary.json").write_text(json.dumps(final))
    text = write_report(run_dir).read_text()
    assert "| Swimmer-v5 | -0.97 ± 5.00 | 8.30 ± 5.00 | +955.7% † |" in text
    assert "† The baseline's mean return (-0.97) is close to zero next to the difference" in text
    assert rpi_is_fragile({"metric": "return", "improvement": 400.0, "baseline": {"mean": 50}})
    assert not rpi_is_fragile({"metric": "success", "improvement": 900.0, "baseline": {"mean": 0}})


def test_seed_counts_read_as_words():
    assert _seeds(1) == "1 seed" and _seeds(2) == "2 seeds"


def test_mean_std_curve_over_seeds():
    steps, mean, std = _mean_std_curve([[(0, 0.0), (10, 2.0)], [(0, 2.0), (10, 6.0)]])
    assert steps.tolist() == [0, 10]
    assert mean.tolist() == [1.0, 4.0] and std.tolist() == [1.0, 2.0]


def test_report_tables_code_and_plots(run_dir: Path):
    path = write_report(run_dir)
    text = path.read_text()
    assert "No LLM was used" in text  # the offline proposer is said plainly
    # Worst (largest) and best (smallest) Lipschitz dims of candidate 0.
    assert "| 0 **(best)** | ok | 12.5 | 2 | vel_sq (3) | x (0.5) |" in text
    assert "| 1 | failed | n/a | 1 | n/a | n/a |" in text
    assert "| 2 | invalid | n/a |  | n/a | n/a |" in text
    assert "- candidate 1: ValueError: bad" in text and "- candidate 2: no revise_state" in text
    assert "def revise_state(s):\n    return s\n```" in text
    assert "| Swimmer-v5 | 15.00 ± 5.00 | 35.00 ± 5.00 | +133.3% |" in text
    assert "| baseline | 10, 20 | ok, ok |" in text
    for png in ("learning_curves.png", "lipschitz_best.png", "best_per_iteration.png"):
        assert f"![{png}]({png})" in text
        image = matplotlib.image.imread(run_dir / png)
        assert image.ndim == 3 and image.shape[0] > 100 and image.shape[1] > 100
        assert np.std(image) > 0  # something was drawn


def test_collect_run_values(run_dir: Path):
    info = collect_run(run_dir)
    assert info["offline"] is True
    assert [c["status"] for c in info["iterations"][0]] == ["ok", "failed", "invalid"]
    assert info["final_curves"]["best"][1] == [(0, 0.0), (100, 20.0), (200, 40.0)]


def test_report_of_unfinished_run(run_dir: Path):
    import shutil

    shutil.rmtree(run_dir / "final")
    shutil.rmtree(run_dir / "best")
    (run_dir / "config.json").write_text(
        json.dumps(json.loads((run_dir / "config.json").read_text()) | {"llm": "anthropic"})
    )
    text = write_report(run_dir).read_text()
    assert "The search has not finished yet." in text
    assert "The final evaluation has not finished yet." in text
    assert "No LLM was used" not in text
    assert not (run_dir / "learning_curves.png").exists()


def test_report_command(run_dir: Path, tmp_path: Path):
    import argparse

    assert report_command(argparse.Namespace(run_dir=str(run_dir), no_plots=True)) == 0
    assert (run_dir / "report.md").exists() and not (run_dir / "lipschitz_best.png").exists()
    assert report_command(argparse.Namespace(run_dir=str(tmp_path / "nothing"), no_plots=True)) == 2


def test_readable_lipschitz_names():
    from lesr_torchrl.report import _readable_names
    from lesr_torchrl.tasks import get_task

    dims = [d.name for d in get_task("Swimmer-v5").dims]
    names = [f"s_{i}" for i in range(8)] + ["feature_0", "feature_1", "speed"]
    code = "# lesr-features: cos_tip, tip_speed_sq\ndef revise_state(s): ..."
    assert _readable_names(names, 11, 8, "Swimmer-v5", code) == dims + [
        "cos_tip",
        "tip_speed_sq",
        "speed",
    ]
    # Unknown task, undeclared features: indices in the prompt's words.
    assert _readable_names(["s_0", "feature_0"], 2, 1, "No-Such", "") == ["s_0", "updated_s[1]"]

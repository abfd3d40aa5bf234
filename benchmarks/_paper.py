"""Shared pieces of the paper-experiment scripts: budgets, command-line options,
running a search or a set of trainings (resumable), the paper's table cells, and
writing the outputs.

Each script builds its parser with :func:`parser`, picks :data:`QUICK` or
:data:`PAPER` with :func:`budget`, runs its cells with :func:`search_cell` /
:func:`train_cells`, and ends with :func:`write_outputs` and :func:`headline`.
Cells are cached in the output directory: a search whose ``final/summary.json``
exists is read back, an interrupted one is resumed, a training whose result file
exists is not repeated, so rerunning a script after a crash only does what is left.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import _common

from lesr_torchrl import rundir
from lesr_torchrl.results import mean_std
from lesr_torchrl.tasks import PAPER_TASK_IDS

__all__ = [
    "PAPER",
    "PAPER_TASKS",
    "QUICK",
    "Budget",
    "best_pairs",
    "best_pairs_note",
    "budget",
    "cell_text",
    "headline",
    "improvement_text",
    "llm_note",
    "machine_note",
    "markdown_table",
    "mean_std",
    "parser",
    "run_wall_time",
    "search_cell",
    "train_cells",
    "write_outputs",
]

RESULTS = Path(__file__).parent / "results"

# The 11 tasks of the paper's Table 1, in its order (the PointMaze toy is separate).
PAPER_TASKS = tuple(t for t in PAPER_TASK_IDS if t != "PointMaze-Toy")


@dataclass(frozen=True)
class Budget:
    """The sizes of one experiment cell.

    Args:
        samples: K, answers per iteration.
        iterations: I.
        n_small: training steps per candidate during the search.
        n_final: training steps of each final training.
        seeds: seeds of the final trainings.
        train_overrides: TrainConfig fields for every training.
        name: ``"quick"`` or ``"paper"``.
    """

    samples: int
    iterations: int
    n_small: int
    n_final: int
    seeds: tuple[int, ...]
    train_overrides: dict[str, Any] = field(default_factory=dict)
    name: str = "paper"

    def search_steps(self, samples: int | None = None, iterations: int | None = None) -> int:
        """Env steps of one search's candidates."""
        return (samples or self.samples) * (iterations or self.iterations) * self.n_small

    def final_steps(self, arms: int = 2) -> int:
        """Env steps of the final trainings (``arms`` trainings per seed)."""
        return arms * len(self.seeds) * self.n_final


# Paper, appendix "Hyperparameters" (Table 5): K=6, I=3, N_small=8e5, N=1e6, five
# seeds; TD3's own defaults otherwise.
PAPER = Budget(samples=6, iterations=3, n_small=800_000, n_final=1_000_000, seeds=(0, 1, 2, 3, 4))

# A real but small version that fits 2 CPU cores: every cell of a script trains a
# few thousand steps (random start shortened to match) and evaluates on 2 episodes.
QUICK = Budget(
    samples=2,
    iterations=2,
    n_small=1_500,
    n_final=2_000,
    seeds=(0, 1),
    train_overrides={"random_steps": 500, "eval_every": 750, "eval_episodes": 2},
    name="quick",
)


def parser(name: str, description: str) -> argparse.ArgumentParser:
    """The options every paper script shares.

    ``--quick`` selects :data:`QUICK`; without it (or with ``--paper``) the paper's
    budget :data:`PAPER` runs, which is meant for a cluster (``--executor ray``).
    """
    p = _common.parser(description)  # --quick, --json PATH
    p.add_argument("--paper", action="store_true", help="the paper's budget (the default)")
    p.add_argument("--out", type=Path, default=RESULTS / name, help="output directory")
    p.add_argument("--seeds", type=int, nargs="+", default=None, help="final-training seeds")
    p.add_argument("--samples", type=int, default=None, help="override K")
    p.add_argument("--iterations", type=int, default=None, help="override I")
    p.add_argument("--n-small", type=int, default=None, help="override N_small")
    p.add_argument("--n-final", type=int, default=None, help="override N")
    p.add_argument("--random-steps", type=int, default=None, help="override the random start")
    p.add_argument("--executor", default="local", choices=("local", "ray", "inline"))
    p.add_argument("--ray-address", default=None, help="Ray cluster address (--executor ray)")
    p.add_argument("--max-workers", type=int, default=None, help="concurrent trainings")
    p.add_argument(
        "--llm", default=None, help="anthropic, offline, replay:PATH (default: key -> anthropic)"
    )
    p.add_argument(
        "--reuse",
        type=Path,
        nargs="+",
        default=[],
        help="output dirs of other scripts whose finished searches to read (e.g. the LESR "
        "runs of main_table) instead of running them again",
    )
    return p


def budget(args: argparse.Namespace, quick: Budget = QUICK, paper: Budget = PAPER) -> Budget:
    """The budget the options ask for, with ``--seeds`` applied."""
    chosen = quick if args.quick else paper
    if getattr(args, "seeds", None):
        chosen = replace(chosen, seeds=tuple(args.seeds))
    for name in ("samples", "iterations", "n_small", "n_final"):
        if getattr(args, name, None):
            chosen = replace(chosen, **{name: getattr(args, name)})
    if getattr(args, "random_steps", None):
        overrides = {**chosen.train_overrides, "random_steps": args.random_steps}
        chosen = replace(chosen, train_overrides=overrides)
    return chosen


def llm_spec(args: argparse.Namespace) -> str:
    from lesr_torchrl.llm import default_llm_spec

    return args.llm or default_llm_spec()


def llm_note(spec: str) -> str:
    """How the table says which proposer wrote the code."""
    if spec == "offline":
        return (
            "the offline proposer (deterministic, no LLM: features from the task's dimension tags)"
        )
    if spec.startswith("replay:"):
        return f"answers replayed from the transcript {spec[7:]}"
    return f"a real LLM ({spec})"


def machine_note() -> str:
    return f"{platform.machine()} {platform.system()}, {os.cpu_count()} CPU cores visible"


# ------------------------------------------------------------------------ run cells


def search_cell(
    task: str,
    label: str,
    args: argparse.Namespace,
    plan: Budget,
    **overrides: Any,
) -> dict[str, Any]:
    """One search (``run_search``) under ``<out>/runs/<task>-<label>``, cached.

    Args:
        task: task id.
        label: the method's short name (directory name).
        args: the script's options (executor, LLM).
        plan: the budget.
        **overrides: SearchConfig fields (``method``, ``mode``, ``feedback``,
            ``no_feedback``, ``samples``, ``intrinsic_weight``, ``final_mode``...).

    Returns:
        ``{"run_dir", "final" (final/summary.json), "best" (best/summary.json),
        "best_code", "candidates" (every candidate's score)}``.
    """
    from lesr_torchrl.search import SearchConfig, resume, run_search

    for other in args.reuse:
        done = other / "runs" / f"{task}-{label}"
        if (rundir.final_dir(done) / rundir.SUMMARY).exists():
            return read_run(done)
    run_dir = args.out / "runs" / f"{task}-{label}"
    if not (rundir.final_dir(run_dir) / rundir.SUMMARY).exists():
        if (run_dir / rundir.CONFIG).exists():
            resume(run_dir)
        else:
            train_overrides = {**plan.train_overrides, **overrides.pop("train_overrides", {})}
            config = SearchConfig(
                task=task,
                samples=overrides.pop("samples", plan.samples),
                iterations=overrides.pop("iterations", plan.iterations),
                n_small=plan.n_small,
                n_final=overrides.pop("n_final", plan.n_final),
                seeds=plan.seeds,
                llm=llm_spec(args),
                executor=args.executor,
                ray_address=args.ray_address,
                max_workers=args.max_workers,
                out=str(run_dir),
                train_overrides=train_overrides,
                preset=plan.name,
                **overrides,
            )
            run_search(config)
    return read_run(run_dir)


def read_run(run_dir: Path) -> dict[str, Any]:
    """The figures of a finished search directory."""
    run_dir = Path(run_dir)
    final = _read(rundir.final_dir(run_dir) / rundir.SUMMARY)
    best = _read(rundir.best_dir(run_dir) / rundir.SUMMARY)
    code_path = rundir.best_dir(run_dir) / rundir.CODE
    candidates = []
    for result in sorted(run_dir.glob(f"iter_*/cand_*/{rundir.RESULT}")):
        r = json.loads(result.read_text())
        candidates.append(
            {
                "iteration": rundir.name_index(result.parent.parent.name),
                "sample": rundir.name_index(result.parent.name),
                "score": r.get("score"),
                "status": r.get("status"),
            }
        )
    return {
        "run_dir": str(run_dir),
        "config": _read(run_dir / rundir.CONFIG),
        "final": final,
        "best": best,
        "best_code": code_path.read_text() if code_path.exists() else None,
        "candidates": candidates,
        "n_requests": _count_lines(run_dir / rundir.TRANSCRIPT),
    }


def train_cells(
    jobs: Sequence[dict[str, Any]],
    args: argparse.Namespace,
    root: Path,
) -> list[dict[str, Any]]:
    """Train each job on the executor, cached as ``<root>/<job name>.json``.

    Args:
        jobs: dicts with ``name`` (file stem), ``task``, ``code`` (source text or
            ``None`` for the baseline) and ``config`` (TrainConfig fields: ``algo``,
            ``mode``, ``steps``, ``seed``...).
        args: the script's options (executor).
        root: where the result files go.

    Returns:
        One CandidateResult dict per job, in order.
    """
    from lesr_torchrl.codegen import check_code
    from lesr_torchrl.executors import make_executor
    from lesr_torchrl.jobs import TrainJob, run_jobs
    from lesr_torchrl.tasks import get_task

    root.mkdir(parents=True, exist_ok=True)
    out: list[dict[str, Any] | None] = [None] * len(jobs)
    todo, train_jobs = [], []
    checked_by_code: dict[tuple[str, str], Any] = {}
    for i, job in enumerate(jobs):
        path = root / f"{job['name']}.json"
        if path.exists():
            out[i] = json.loads(path.read_text())
            continue
        checked = None
        if job.get("code"):
            key = (job["task"], job["code"])
            if key not in checked_by_code:
                verdict = check_code(job["code"], get_task(job["task"]))
                if not verdict.accepted:
                    raise SystemExit(
                        f"{job['name']}: the code was rejected ({verdict.stage}): {verdict.reason}"
                    )
                checked_by_code[key] = verdict.checked
            checked = checked_by_code[key]
        todo.append(i)
        train_jobs.append(TrainJob(task=job["task"], config=dict(job["config"]), checked=checked))
    if todo:
        executor = make_executor(
            args.executor, max_workers=args.max_workers, ray_address=args.ray_address
        )
        for index, result in run_jobs(executor, train_jobs):
            i = todo[index]
            record = result.to_dict()  # a worker that died: its failure, curve kept
            (root / f"{jobs[i]['name']}.json").write_text(json.dumps(record, indent=2))
            out[i] = record
    return [r for r in out if r is not None]


def run_wall_time(run_dir: str | Path) -> float:
    """Seconds from a search's first to its last event (its own wall time)."""
    import datetime as dt

    path = Path(run_dir) / rundir.EVENTS
    if not path.exists():
        return 0.0
    times = [json.loads(line)["time"] for line in path.read_text().splitlines() if line.strip()]
    if len(times) < 2:
        return 0.0
    first, last = dt.datetime.fromisoformat(times[0]), dt.datetime.fromisoformat(times[-1])
    return (last - first).total_seconds()


def _read(path: Path) -> dict[str, Any]:
    return rundir.read_json(path, default={})


def _count_lines(path: Path) -> int:
    return sum(1 for _ in path.open()) if path.exists() else 0


# --------------------------------------------------------------------------- cells


def improvement(ours: float, baseline: float, metric: str) -> float:
    """RPI (MuJoCo, %) or PI (robotics, points): the search's definition."""
    from lesr_torchrl.search import improvement as _improvement

    return _improvement(ours, baseline, metric)


def cell_text(mean: float, std: float, metric: str) -> str:
    """``mean±std`` as the paper prints it (success rates with 2 decimals)."""
    if not math.isfinite(mean):
        return "n/a"
    digits = 2 if metric == "success" else 1
    return f"{mean:.{digits}f}±{std:.{digits}f}"


def improvement_text(value: float) -> str:
    return "n/a" if not math.isfinite(value) else f"{value:.0f}%"


markdown_table = _common.markdown_table


# -------------------------------------------------------------------------- outputs


def write_outputs(
    args: argparse.Namespace,
    name: str,
    markdown: str,
    figures: dict[str, Any],
    started: float,
) -> Path:
    """``<out>/<name>.md`` and ``<out>/<name>.json`` (and ``--json PATH``)."""
    args.out.mkdir(parents=True, exist_ok=True)
    figures = {**figures, "wall_time_s": time.time() - started, "machine": machine_note()}
    footer = f"\n\nMachine: {machine_note()}. Wall time of this invocation: "
    footer += f"{figures['wall_time_s'] / 60:.1f} min"
    if figures.get("search_wall_time_s"):
        footer += f"; the searches behind it ran {figures['search_wall_time_s'] / 60:.1f} min"
    if figures.get("trainings_wall_time_s"):
        footer += (
            f"; the trainings behind it took {figures['trainings_wall_time_s'] / 60:.1f} "
            "worker-minutes"
        )
    footer += ".\n"
    (args.out / f"{name}.md").write_text(markdown.rstrip() + footer)
    plain = json.loads(json.dumps(figures, default=_json_default))
    _common.write_json(args.out / f"{name}.json", plain)
    _common.write_json(args.json, plain)
    return args.out / f"{name}.md"


def _json_default(obj: Any) -> Any:
    if isinstance(obj, Path):
        return str(obj)
    if hasattr(obj, "tolist"):
        return obj.tolist()
    return str(obj)


def best_pairs(runs: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Where each search's best pair came from, and which searches ended on the same code.

    Args:
        runs: ``{column: search_cell(...)}`` of one task.

    Returns:
        ``{column: {"iteration", "sample", "search_score", "same_code_as"}}``;
        ``same_code_as`` names the first column with identical best code (or ``None``).
    """
    out: dict[str, dict[str, Any]] = {}
    first_with: dict[str, str] = {}
    for column, run in runs.items():
        best = run.get("best") or {}
        code = run.get("best_code")
        same = first_with.setdefault(code, column) if code else column
        out[column] = {
            "iteration": best.get("iteration"),
            "sample": best.get("sample"),
            "search_score": best.get("score"),
            "same_code_as": None if same == column else same,
        }
    return out


def best_pairs_note(tasks: dict[str, dict[str, Any]]) -> str:
    """A paragraph saying where each search's best pair came from.

    Args:
        tasks: ``figures["tasks"]``: per task a row whose ``"best_pairs"`` is
            :func:`best_pairs`' result.
    """
    lines = []
    for task_id, row in tasks.items():
        parts = []
        for column, b in row.get("best_pairs", {}).items():
            if b["iteration"] is None:
                parts.append(f"{column}: none")
                continue
            text = f"{column}: iteration {b['iteration']}, sample {b['sample']}"
            if b["same_code_as"]:
                text += f" (the same code as {b['same_code_as']})"
            parts.append(text)
        lines.append(f"- {task_id}: " + "; ".join(parts) + ".")
    return (
        "Best pair of each search. Iteration 0 sees no feedback, so searches that differ "
        "only in their feedback or ablation switch share its answers; two searches that "
        "end on the same answer and train it the same way report the same final "
        "numbers:\n\n" + "\n".join(lines)
    )


def headline(text: str) -> None:
    """The script's last line: its headline figure."""
    print(text, flush=True)

"""``lesr train``: train one pair of functions (or the baseline) over several seeds.

Every :class:`~lesr_torchrl.train.TrainConfig` field is an option (``--random-steps``,
``--batch-size``, ``--eval-every``, ``--loss fast|stock``, ...), with the help text
of the field's documentation. Results land in ``OUT/seed_<s>/{result.json,
curve.csv}`` (plus torchrl's CSV logs under ``OUT/seed_<s>/logs``) and
``OUT/summary.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import time
from pathlib import Path

__all__ = ["register", "run"]

_EPILOG = """\
examples:
  lesr train --task Swimmer-v5 --steps 100000                   the TD3 baseline
  lesr train --task Hopper-v5 --code best.py --algo sac --seeds 0 1 2
  lesr train --task FetchPush --code answer.md --random-steps 1000 --eval-every 2000
  lesr train --task HalfCheetah-v5 --loss stock                 torchrl's TD3Loss unchanged
"""

# TrainConfig fields without a flag: --seeds, --out and --worker-memory-mb set them.
_EXCLUDED = ("seed", "log_dir", "memory_limit_mb")
# Allowed values of the fields annotated ``str``.
# Each seed trains in a child process watched from here (see lesr_torchrl.executors).
_HEARTBEAT_S = 300.0
_MEMORY_MB = 8192.0


def register(subparsers) -> argparse.ArgumentParser:
    from lesr_torchrl.algorithms import algorithm_names
    from lesr_torchrl.commands._flags import add_config_flags
    from lesr_torchrl.train import TrainConfig  # light: no torch at import

    parser = subparsers.add_parser(
        "train",
        help="train a pair of functions (or the baseline) with TD3, SAC, PPO, DDPG, ...",
        description=(
            "Train one candidate pair of functions (or the plain baseline without --code) "
            "on a task over several seeds, with torchrl's stock losses. Writes one result "
            "record per seed and prints a summary table (mean ± std)."
        ),
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--task", required=True, help="task id (see `lesr tasks`)")
    parser.add_argument(
        "--code",
        metavar="FILE",
        help="an LLM answer or a .py module defining revise_state and intrinsic_reward "
        "(checked first); omit for the baseline",
    )
    parser.add_argument("--seeds", type=int, nargs="+", default=[0], help="seeds to train")
    parser.add_argument(
        "--out", metavar="DIR", help="output directory (default: runs/train-<task>-<stamp>)"
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=1,
        metavar="N",
        help="seeds trained at once, each in its own process (default: 1)",
    )
    parser.add_argument(
        "--task-file",
        action="append",
        default=[],
        metavar="PATH",
        help="register the tasks of a TOML/JSON task file first (repeatable)",
    )
    parser.add_argument(
        "--heartbeat-timeout",
        type=float,
        default=_HEARTBEAT_S,
        metavar="SECONDS",
        help="stop a seed whose process reports no progress for this long (default: "
        f"{_HEARTBEAT_S:g})",
    )
    parser.add_argument(
        "--worker-memory-mb",
        type=float,
        default=_MEMORY_MB,
        metavar="MIB",
        help=f"resident-memory limit of each seed's process (default: {_MEMORY_MB:g})",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_config_flags(
        parser.add_argument_group("training hyperparameters (TrainConfig)"),
        TrainConfig,
        exclude=_EXCLUDED,
        choices={"algo": algorithm_names()},  # the registry's, plug-ins included
    )
    parser.set_defaults(func=run)
    return parser


def _fail(console, message: str) -> int:
    console.print(f"lesr train: {message}", markup=False, highlight=False, soft_wrap=True)
    return 2


def _one_line(text: str, limit: int = 400) -> str:
    from lesr_torchrl._inert import inert

    return inert(" ".join(str(text).split()), limit)


def _read_code(console, path_text: str) -> str | None:
    path = Path(path_text)
    if not path.is_file():
        _fail(console, f"--code {path_text}: no such file")
        return None
    try:
        return path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as err:
        _fail(console, f"--code {path_text}: not UTF-8 text (byte {err.start}); save it as UTF-8")
        return None


def run(args: argparse.Namespace) -> int:
    import json
    import statistics

    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeRemainingColumn,
    )
    from rich.table import Table

    from lesr_torchrl import rundir
    from lesr_torchrl.commands._flags import config_kwargs
    from lesr_torchrl.executors import LocalExecutor
    from lesr_torchrl.jobs import TrainJob, run_jobs
    from lesr_torchrl.records import TrainSummary
    from lesr_torchrl.results import CandidateResult
    from lesr_torchrl.tasks import get_task, load_task_file
    from lesr_torchrl.train import TrainConfig, save_result

    console = Console(stderr=True)
    # Everything a person typed is checked before anything is written.
    try:
        for path in args.task_file:
            load_task_file(path, overwrite=True)
        task = get_task(args.task)
    except (KeyError, ValueError, OSError) as err:
        return _fail(console, str(err.args[0] if err.args else err))
    if len(set(args.seeds)) != len(args.seeds):
        return _fail(console, f"--seeds {' '.join(map(str, args.seeds))}: a seed is repeated")
    if args.workers < 1:
        return _fail(console, f"--workers {args.workers}: must be >= 1")
    for name in ("heartbeat_timeout", "worker_memory_mb"):
        value = getattr(args, name)
        if not value > 0:
            return _fail(console, f"--{name.replace('_', '-')} {value:g}: must be > 0")
    given = config_kwargs(args, TrainConfig, exclude=_EXCLUDED)
    configs = []
    for seed in args.seeds:
        try:
            configs.append(TrainConfig(**given, seed=seed, memory_limit_mb=args.worker_memory_mb))
        except ValueError as err:
            message = _flag_message(str(err).replace("TrainConfig.", "--"))
            return _fail(console, message.replace("--seed ", "--seeds ", 1))
    code = None
    if args.code:
        from lesr_torchrl.codegen import check_answer

        text = _read_code(console, args.code)
        if text is None:
            return 2
        verdict = check_answer(text, task)
        if not verdict.accepted:
            console.print(f"{args.code} was rejected ({verdict.stage}):", style="red", markup=False)
            console.print(_one_line(verdict.reason, 4000), markup=False, highlight=False)
            return 2
        code = verdict.checked
    out = Path(args.out or f"runs/train-{task.id}-{time.strftime('%Y%m%d-%H%M%S')}")
    out.mkdir(parents=True, exist_ok=True)
    if code is not None:
        rundir.write_text(out / rundir.CODE, code.code)
    jobs = []
    for cfg in configs:
        fields = dataclasses.asdict(cfg)
        fields["log_dir"] = str(out / f"seed_{cfg.seed}")
        jobs.append(TrainJob(task=task.id, config=fields, checked=code, task_def=task.to_dict()))
    executor = LocalExecutor(
        args.workers,
        heartbeat_s=args.heartbeat_timeout,
        # The trainer stops itself at memory_limit_mb with its partial result; the
        # executor kills the process only if that fails.
        memory_mb=args.worker_memory_mb * 1.25,
    )
    columns = (
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[rate]:>7.1f} steps/s"),
        TextColumn("score {task.fields[score]}"),
        TimeRemainingColumn(),
    )
    results: dict[int, CandidateResult] = {}
    with Progress(*columns, console=console, disable=args.no_progress) as bar:
        tids = [
            bar.add_task(
                f"{task.id} {cfg.algo} seed {cfg.seed}", total=cfg.steps, rate=0.0, score="-"
            )
            for cfg in configs
        ]

        def progress(index: int, info: dict) -> None:
            if "steps" in info:
                score = info.get("score")
                shown = "-" if score is None or score != score else f"{score:.4g}"
                bar.update(
                    tids[index], completed=info["steps"], rate=info.get("sps", 0.0), score=shown
                )

        for index, result in run_jobs(executor, jobs, on_progress=progress):
            cfg = configs[index]
            save_result(result, out / f"seed_{cfg.seed}")
            results[index] = result
            if result.status != "ok":
                bar.console.print(
                    f"seed {cfg.seed}: {result.status}: {_one_line(result.error)}",
                    style="yellow",
                    markup=False,
                    highlight=False,
                    soft_wrap=True,
                )
    ordered = [results[i] for i in range(len(configs))]
    table = Table(
        title=f"{task.id} · {configs[0].algo} · {'pair ' + args.code if args.code else 'baseline'}"
    )
    for col in ("seed", "status", "score", "steps", "wall time (s)"):
        table.add_column(col, justify="right")
    for r in ordered:
        table.add_row(str(r.seed), r.status, f"{r.score:.4g}", str(r.steps), f"{r.wall_time_s:.0f}")
    scores = [r.score for r in ordered if r.score == r.score]
    mean = statistics.fmean(scores) if scores else float("nan")
    std = statistics.pstdev(scores) if len(scores) > 1 else 0.0
    table.add_row("all", "", f"{mean:.4g} ± {std:.3g}", "", "", style="bold")
    Console().print(table)
    summary = TrainSummary(
        task=task.id,
        algo=configs[0].algo,
        code=args.code,
        seeds=list(args.seeds),
        scores=[r.score for r in ordered],
        statuses=[r.status for r in ordered],
        score_mean=mean,
        score_std=std,
        metric=task.metric,
    )
    rundir.write_text(out / rundir.SUMMARY, json.dumps(summary.to_dict(), indent=2) + "\n")
    console.print(f"results in {out}", markup=False, highlight=False)
    return 0 if all(r.status == "ok" for r in ordered) else 1


def _flag_message(message: str) -> str:
    """``--eval_every='abc': ...`` as the flag a person typed: ``--eval-every 'abc': ...``."""
    m = re.match(r"^--(\w+)=(.*?): (.*)$", message)
    if not m:
        return message
    return f"--{m.group(1).replace('_', '-')} {m.group(2)}: {m.group(3)}"

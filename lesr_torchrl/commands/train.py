"""``lesr train``: train one pair of functions (or the baseline) over several seeds.

Every :class:`~lesr_torchrl.train.TrainConfig` field is an option (``--random-steps``,
``--batch-size``, ``--eval-every``, ``--loss fast|stock``, ...), with the help text
of the field's documentation. Results land in ``OUT/seed_<s>/{result.json,
curve.csv}`` (plus torchrl's CSV logs under ``OUT/seed_<s>/logs``) and
``OUT/summary.json``; ``OUT/train.json`` (written first) holds what is trained, and
``OUT/seed_<s>/checkpoint.pt`` a long seed's state every ``--checkpoint-every`` steps
until its result is written, so ``lesr train --resume OUT`` continues a killed run:
every seed without a result from its last checkpoint.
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
  lesr train --resume runs/train-Hopper-v5-20261221-101500      continue a killed run
"""

# TrainConfig fields without a flag: --seeds, --out and --worker-memory-mb set them.
_EXCLUDED = ("seed", "log_dir", "memory_limit_mb")
# Allowed values of the fields annotated ``str``.
# Each seed trains in a child process watched from here (see lesr_torchrl.executors).
_HEARTBEAT_S = 300.0
_MEMORY_MB = 8192.0
# Times a seed whose process was killed from outside is trained again from its checkpoint.
_RETRIES = 2
# The flags of a run's own settings: refused with --resume, which reads them from train.json.
_FIXED_BY_RESUME = ("task", "code", "seeds", "out", "task_file")
# The TrainConfig flags --resume accepts: where the learner trains (a checkpoint loads
# on any device).
_PER_PROCESS = ("device",)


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
    parser.add_argument("--task", help="task id (see `lesr tasks`); required unless --resume")
    parser.add_argument(
        "--code",
        metavar="FILE",
        help="an LLM answer or a .py module defining revise_state and intrinsic_reward "
        "(checked first); omit for the baseline",
    )
    parser.add_argument("--seeds", type=int, nargs="+", help="seeds to train (default: 0)")
    parser.add_argument(
        "--out", metavar="DIR", help="output directory (default: runs/train-<task>-<stamp>)"
    )
    parser.add_argument(
        "--resume",
        metavar="DIR",
        help="continue the run in DIR (a killed `lesr train`): every seed without a result "
        "goes on from its last checkpoint, with the run's own settings",
    )
    parser.add_argument(
        "--workers",
        type=int,
        metavar="N",
        help="seeds trained at once, each in its own process (default: 1)",
    )
    parser.add_argument(
        "--candidate-retries",
        type=int,
        metavar="N",
        help="times a seed whose process was killed from outside (SIGKILL, SIGTERM: the "
        "OS's out-of-memory killer, a preemption) is trained again from its last "
        f"checkpoint before it is recorded failed (default: {_RETRIES})",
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
        metavar="SECONDS",
        help="stop a seed whose process reports no progress for this long (default: "
        f"{_HEARTBEAT_S:g})",
    )
    parser.add_argument(
        "--worker-memory-mb",
        type=float,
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
    from lesr_torchrl.executors import LocalExecutor
    from lesr_torchrl.jobs import TrainJob, run_jobs
    from lesr_torchrl.records import TrainSummary
    from lesr_torchrl.results import CandidateResult
    from lesr_torchrl.train import TrainConfig, save_result

    console = Console(stderr=True)
    # Everything a person typed is checked before anything is written.
    problem = _check_settings(args)
    if problem:
        return _fail(console, problem)
    planned = _resume(args) if args.resume else _plan(console, args)
    if isinstance(planned, str):
        return _fail(console, planned)
    if planned is None:
        return 2
    out, task, plan, code = planned
    try:
        configs = [TrainConfig(**job["config"]) for job in plan.jobs]
        previous = [
            rundir.read_result(out / f"seed_{cfg.seed}", default=None) if args.resume else None
            for cfg in configs
        ]
    except (ValueError, TypeError, KeyError) as err:  # a train.json or result.json edited
        return _fail(console, f"--resume {out}: {_one_line(err)}")
    done: dict[int, CandidateResult] = {}
    jobs, todo = [], []
    for index, cfg in enumerate(configs):
        d = out / f"seed_{cfg.seed}"
        if previous[index] is not None:
            done[index] = previous[index]
            continue
        fields = dict(plan.jobs[index]["config"], log_dir=str(d))
        jobs.append(
            TrainJob(
                task=task.id,
                config=fields,
                checked=code,
                task_def=task.to_dict(),
                checkpoint=str(d / rundir.CHECKPOINT),
            )
        )
        todo.append(index)
    if args.resume:
        went_on = [configs[i].seed for i in todo]
        console.print(
            f"resuming {out}: seeds {' '.join(map(str, went_on)) or '(none)'} to train, "
            f"{len(done)} with a result",
            markup=False,
            highlight=False,
            soft_wrap=True,
        )
    executor = LocalExecutor(
        plan.workers,
        heartbeat_s=plan.heartbeat_s,
        # The trainer stops itself at memory_limit_mb with its partial result; the
        # executor kills the process only if that fails.
        memory_mb=plan.memory_mb * 1.25,
    )
    columns = (
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[rate]:>7.1f} steps/s"),
        TextColumn("score {task.fields[score]}"),
        TimeRemainingColumn(),
    )
    results: dict[int, CandidateResult] = dict(done)
    with Progress(*columns, console=console, disable=args.no_progress) as bar:
        tids = [
            bar.add_task(
                f"{task.id} {configs[i].algo} seed {configs[i].seed}",
                total=configs[i].steps,
                rate=0.0,
                score="-",
            )
            for i in todo
        ]

        def progress(index: int, info: dict) -> None:
            if info.get("event") == "retry":
                bar.console.print(
                    f"seed {configs[todo[index]].seed}: {_one_line(info.get('error', ''))}; "
                    f"trained again from step {info.get('resumed_from', 0):,} "
                    f"(retry {info.get('attempt')} of {plan.retries})",
                    style="yellow",
                    markup=False,
                    highlight=False,
                    soft_wrap=True,
                )
            if "steps" in info:
                score = info.get("score")
                shown = "-" if score is None or score != score else f"{score:.4g}"
                bar.update(
                    tids[index], completed=info["steps"], rate=info.get("sps", 0.0), score=shown
                )

        for index, result in run_jobs(executor, jobs, on_progress=progress, retries=plan.retries):
            cfg = configs[todo[index]]
            save_result(result, out / f"seed_{cfg.seed}")
            # the result is the seed's last word: its checkpoint is not needed any more
            (out / f"seed_{cfg.seed}" / rundir.CHECKPOINT).unlink(missing_ok=True)
            results[todo[index]] = result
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
        title=f"{task.id} · {configs[0].algo} · {'pair ' + plan.code if plan.code else 'baseline'}"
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
        code=plan.code,
        seeds=[cfg.seed for cfg in configs],
        scores=[r.score for r in ordered],
        statuses=[r.status for r in ordered],
        score_mean=mean,
        score_std=std,
        metric=task.metric,
    )
    rundir.write_text(out / rundir.SUMMARY, json.dumps(summary.to_dict(), indent=2) + "\n")
    console.print(f"results in {out}", markup=False, highlight=False)
    return 0 if all(r.status == "ok" for r in ordered) else 1


def _check_settings(args: argparse.Namespace) -> str:
    """Why the per-process flags are wrong ("" when they are not)."""
    for name in ("workers", "candidate_retries"):
        value = getattr(args, name)
        lowest = 1 if name == "workers" else 0
        if value is not None and value < lowest:
            return f"--{name.replace('_', '-')} {value}: must be >= {lowest}"
    for name in ("heartbeat_timeout", "worker_memory_mb"):
        value = getattr(args, name)
        if value is not None and not value > 0:
            return f"--{name.replace('_', '-')} {value:g}: must be > 0"
    return ""


def _plan(console, args: argparse.Namespace):
    """A new run: its directory, task, plan (written to train.json) and checked pair;
    a one-line problem, or ``None`` once a rejection was printed."""
    from lesr_torchrl import rundir
    from lesr_torchrl.commands._flags import config_kwargs
    from lesr_torchrl.records import TrainPlan
    from lesr_torchrl.tasks import get_task, load_task_file
    from lesr_torchrl.train import TrainConfig

    if not args.task:
        return "--task is required (or --resume DIR to continue a run)"
    try:
        for path in args.task_file:
            load_task_file(path, overwrite=True)
        task = get_task(args.task)
    except (KeyError, ValueError, OSError) as err:
        return str(err.args[0] if err.args else err)
    seeds = args.seeds if args.seeds is not None else [0]
    if len(set(seeds)) != len(seeds):
        return f"--seeds {' '.join(map(str, seeds))}: a seed is repeated"
    memory = _MEMORY_MB if args.worker_memory_mb is None else args.worker_memory_mb
    given = config_kwargs(args, TrainConfig, exclude=_EXCLUDED)
    configs = []
    for seed in seeds:
        try:
            configs.append(TrainConfig(**given, seed=seed, memory_limit_mb=memory))
        except ValueError as err:
            message = _flag_message(str(err).replace("TrainConfig.", "--"))
            return message.replace("--seed ", "--seeds ", 1)
    problem = _hardware_problem(configs[0])
    if problem:
        return problem
    code = None
    if args.code:
        from lesr_torchrl.codegen import check_answer

        text = _read_code(console, args.code)
        if text is None:
            return None
        verdict = check_answer(text, task)
        if not verdict.accepted:
            console.print(f"{args.code} was rejected ({verdict.stage}):", style="red", markup=False)
            console.print(_one_line(verdict.reason, 4000), markup=False, highlight=False)
            return None
        code = verdict.checked
    out = Path(args.out or f"runs/train-{task.id}-{time.strftime('%Y%m%d-%H%M%S')}")
    if (out / rundir.TRAIN_PLAN).exists():
        return f"--out {out}: a run is there already; continue it with --resume {out}"
    out.mkdir(parents=True, exist_ok=True)
    if code is not None:
        rundir.write_text(out / rundir.CODE, code.code)
    plan = TrainPlan(
        task=task.id,
        task_def=task.to_dict(),
        code=args.code,
        jobs=[{"config": dataclasses.asdict(cfg)} for cfg in configs],
        workers=args.workers or 1,
        heartbeat_s=_HEARTBEAT_S if args.heartbeat_timeout is None else args.heartbeat_timeout,
        memory_mb=memory,
        retries=_RETRIES if args.candidate_retries is None else args.candidate_retries,
    )
    rundir.write_train_plan(out, plan)
    return out, task, plan, code


def _resume(args: argparse.Namespace):
    """A killed run: its directory, task, plan (per-process flags given now win) and
    checked pair, read back; or a one-line problem."""
    from lesr_torchrl import rundir
    from lesr_torchrl.tasks import register_task
    from lesr_torchrl.tasks.base import Task

    given = [f"--{n.replace('_', '-')}" for n in _FIXED_BY_RESUME if getattr(args, n, None)]
    given += [
        f"--{n.replace('_', '-')}" for n in _config_flags_given(args) if n not in _PER_PROCESS
    ]
    if given:
        return (
            f"--resume continues the run with its own settings; drop {', '.join(given)} "
            "(only --workers, --candidate-retries, --heartbeat-timeout, --worker-memory-mb, "
            "--device and --no-progress may change)"
        )
    out = Path(args.resume)
    if not (out / rundir.TRAIN_PLAN).is_file():
        return f"--resume {out}: no {rundir.TRAIN_PLAN} there (not a `lesr train` directory)"
    try:
        plan = rundir.read_train_plan(out)
        task = Task.from_dict(plan.task_def)
        register_task(task, overwrite=True)
        code = None
        if plan.code is not None:
            source = (out / rundir.CODE).read_text(encoding="utf-8")
            code = _recheck(source, task)
    except (ValueError, KeyError, IndexError, TypeError, OSError) as err:
        return f"--resume {out}: {err}"
    if isinstance(code, str):
        return f"--resume {out}: its {rundir.CODE} {code}"
    for name, field_name in (
        ("workers", "workers"),
        ("heartbeat_timeout", "heartbeat_s"),
        ("worker_memory_mb", "memory_mb"),
        ("candidate_retries", "retries"),
    ):
        if getattr(args, name) is not None:
            setattr(plan, field_name, getattr(args, name))
    for job in plan.jobs:
        job["config"]["memory_limit_mb"] = plan.memory_mb
        if args.device is not None:  # a checkpoint continues on any device
            job["config"]["device"] = args.device
    if args.device is not None:
        from lesr_torchrl.devices import device_problem

        if device_problem(args.device):
            return f"--device {args.device!r}: {device_problem(args.device)}"
    if plan.jobs:
        config = plan.jobs[0]["config"]
        problem = _hardware_problem_of(config.get("device", "cpu"), config.get("precision", "fp32"))
        if problem:
            return problem
    return out, task, plan, code


def _hardware_problem(config) -> str:
    return _hardware_problem_of(config.device, config.precision)


def _hardware_problem_of(device: str, precision: str) -> str:
    """Why this machine cannot train on ``device`` in ``precision`` ("" when it can),
    as the flags a person typed."""
    from lesr_torchrl.devices import check_hardware

    try:
        check_hardware(device, precision)
    except ValueError as err:
        return f"--{err}"  # "device 'cuda': ..." as the flag typed
    return ""


def _recheck(source: str, task):
    """The run's pair checked again (the checker is the only way to a CheckedCode), or
    why it no longer passes."""
    from lesr_torchrl.codegen import check_code

    verdict = check_code(source, task)
    return verdict.checked if verdict.accepted else f"is rejected now ({verdict.stage})"


def _config_flags_given(args: argparse.Namespace) -> list[str]:
    from lesr_torchrl.commands._flags import config_kwargs
    from lesr_torchrl.train import TrainConfig

    try:
        return sorted(config_kwargs(args, TrainConfig, exclude=_EXCLUDED))
    except ValueError:
        return ["(a KEY=VALUE flag)"]


def _flag_message(message: str) -> str:
    """``--eval_every='abc': ...`` as the flag a person typed: ``--eval-every 'abc': ...``."""
    m = re.match(r"^--(\w+)=(.*?): (.*)$", message)
    if not m:
        return message
    return f"--{m.group(1).replace('_', '-')} {m.group(2)}: {m.group(3)}"

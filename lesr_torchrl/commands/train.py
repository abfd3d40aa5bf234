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

# Fields given their own option names (or handled by the command itself).
_SKIP = {"algo", "steps", "seed", "log_dir"}
# Types of the fields whose default is None (the algorithm's reference default).
_NONE_TYPES = {
    "intrinsic_weight": float,
    "random_steps": int,
    "batch_size": int,
    "hidden": int,
    "lr": float,
    "eval_episodes": int,
    "time_limit_s": float,
}
_CHOICES = {
    "loss": ("fast", "stock"),
    "logger": ("csv", "tensorboard", "wandb", "none"),
    "lipschitz_mode": ("reward", "return", "spectral"),
    "mode": ("lesr", "no_intrinsic", "no_state", "intrinsic_only", "drop_source", "baseline"),
}


def _field_help(doc: str) -> dict[str, str]:
    """``name -> text`` from the ``Args:`` block of a Google-style docstring."""
    helps: dict[str, str] = {}
    name = None
    in_args = False
    for line in doc.splitlines():
        if line.strip() == "Args:":
            in_args = True
            continue
        if not in_args:
            continue
        m = re.match(r"^        (\w+): (.*)$", line)
        if m:
            name = m.group(1)
            helps[name] = m.group(2).strip()
        elif name and line.startswith("            "):
            helps[name] += " " + line.strip()
        elif line.strip():
            break
    return {k: v.replace("%", "%%") for k, v in helps.items()}


def register(subparsers) -> argparse.ArgumentParser:
    from lesr_torchrl.train import TrainConfig  # light: no torch at import

    parser = subparsers.add_parser(
        "train",
        help="train a pair of functions (or the baseline) with TD3, SAC or PPO",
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
    parser.add_argument("--algo", choices=("td3", "sac", "ppo"), default="td3")
    parser.add_argument("--steps", type=int, default=1_000_000, help="env steps per seed")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0], help="seeds to train")
    parser.add_argument(
        "--out", metavar="DIR", help="output directory (default: runs/train-<task>-<stamp>)"
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    helps = _field_help(TrainConfig.__doc__ or "")
    group = parser.add_argument_group("training hyperparameters (TrainConfig)")
    for f in dataclasses.fields(TrainConfig):
        if f.name in _SKIP:
            continue
        flag = "--" + f.name.replace("_", "-")
        text = helps.get(f.name, "")
        default = f.default
        if isinstance(default, bool):
            group.add_argument(flag, action=argparse.BooleanOptionalAction, default=None, help=text)
            continue
        kind = _NONE_TYPES.get(f.name) if default is None else type(default)
        kwargs = {"type": kind, "default": None, "help": f"{text} (default: {default})"}
        if f.name == "hidden":
            kwargs["nargs"] = "+"
        if f.name in _CHOICES:
            kwargs["choices"] = _CHOICES[f.name]
        group.add_argument(flag, **kwargs)
    parser.set_defaults(func=run)
    return parser


def _overrides(args: argparse.Namespace) -> dict:
    from lesr_torchrl.train import TrainConfig

    out = {}
    for f in dataclasses.fields(TrainConfig):
        if f.name in _SKIP:
            continue
        value = getattr(args, f.name, None)
        if value is not None:
            out[f.name] = tuple(value) if f.name == "hidden" else value
    return out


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

    from lesr_torchrl.tasks import get_task
    from lesr_torchrl.train import TrainConfig, save_result, train

    console = Console(stderr=True)
    try:
        task = get_task(args.task)
    except KeyError as err:
        console.print(f"[red]{err.args[0] if err.args else err}[/red]")
        return 2
    code = None
    if args.code:
        from lesr_torchrl.codegen import check_answer

        path = Path(args.code)
        if not path.is_file():
            console.print(f"[red]--code {args.code}: no such file[/red]")
            return 2
        verdict = check_answer(path.read_text(), task)
        if not verdict.accepted:
            console.print(
                f"[red]{args.code} was rejected ({verdict.stage}):[/red]\n{verdict.reason}"
            )
            return 2
        code = verdict.checked
    out = Path(args.out or f"runs/train-{task.id}-{time.strftime('%Y%m%d-%H%M%S')}")
    out.mkdir(parents=True, exist_ok=True)
    if code is not None:
        (out / "code.py").write_text(code.code)
    overrides = _overrides(args)
    results = []
    columns = (
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[rate]:>7.1f} steps/s"),
        TextColumn("score {task.fields[score]}"),
        TimeRemainingColumn(),
    )
    with Progress(*columns, console=console, disable=args.no_progress) as bar:
        for seed in args.seeds:
            cfg = TrainConfig(
                algo=args.algo,
                steps=args.steps,
                seed=seed,
                log_dir=str(out / f"seed_{seed}"),
                **overrides,
            )
            tid = bar.add_task(
                f"{task.id} {args.algo} seed {seed}", total=args.steps, rate=0.0, score="-"
            )

            def progress(step, total, rate, score, tid=tid):
                shown = "-" if score != score else f"{score:.4g}"
                bar.update(tid, completed=step, rate=rate, score=shown)

            result = train(task, code, cfg, progress=progress)
            save_result(result, out / f"seed_{seed}")
            results.append(result)
            if result.status != "ok":
                console.print(
                    f"[yellow]seed {seed}: {result.status}[/yellow] {result.error[-2000:]}"
                )
    table = Table(
        title=f"{task.id} · {args.algo} · {'pair ' + args.code if args.code else 'baseline'}"
    )
    for col in ("seed", "status", "score", "steps", "wall time (s)"):
        table.add_column(col, justify="right")
    for r in results:
        table.add_row(str(r.seed), r.status, f"{r.score:.4g}", str(r.steps), f"{r.wall_time_s:.0f}")
    scores = [r.score for r in results if r.score == r.score]
    mean = statistics.fmean(scores) if scores else float("nan")
    std = statistics.pstdev(scores) if len(scores) > 1 else 0.0
    table.add_row("all", "", f"{mean:.4g} ± {std:.3g}", "", "", style="bold")
    Console().print(table)
    summary = {
        "task": task.id,
        "algo": args.algo,
        "code": args.code,
        "seeds": list(args.seeds),
        "scores": [r.score for r in results],
        "statuses": [r.status for r in results],
        "score_mean": mean,
        "score_std": std,
        "metric": task.metric,
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    console.print(f"results in {out}")
    return 0 if all(r.status == "ok" for r in results) else 1

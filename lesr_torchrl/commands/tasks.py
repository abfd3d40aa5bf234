"""``lesr tasks``: list the registered tasks."""

from __future__ import annotations

import argparse
import json
import sys

__all__ = ["register", "run"]

_EPILOG = """\
examples:
  lesr tasks                         a table of every task
  lesr tasks --json                  the same as JSON
  lesr tasks --file my_tasks.toml    include your own tasks from a TOML/JSON file
  lesr tasks --show FetchPush        every source-state dimension of one task
"""


def register(subparsers) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "tasks",
        help="list the registered tasks",
        description=(
            "List the registered tasks: id, gymnasium env id, source-state and action "
            "dimensions, score metric, family and default intrinsic-reward weight."
        ),
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")
    parser.add_argument(
        "--file",
        action="append",
        default=[],
        metavar="PATH",
        help="register the tasks of a TOML/JSON task file first (repeatable)",
    )
    parser.add_argument("--show", metavar="ID", help="list every dimension of one task")
    parser.set_defaults(func=run)
    return parser


def _row(task) -> dict:
    return {
        "id": task.id,
        "env_id": task.env_id,
        "source_dim": task.source_dim,
        "action_dim": task.action_dim,
        "metric": task.metric,
        "family": task.family,
        "intrinsic_weight": task.intrinsic_weight,
    }


def run(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    from lesr_torchrl.tasks import get_task, list_tasks, load_task_file

    for path in args.file:
        load_task_file(path, overwrite=True)
    if args.show:
        try:
            task = get_task(args.show)
        except KeyError as err:
            Console(stderr=True).print(f"[red]{err.args[0]}[/red]")
            return 2
        if args.json:
            sys.stdout.write(json.dumps(task.to_dict(), indent=2) + "\n")
            return 0
        table = Table(title=f"{task.id} ({task.env_id}): {task.source_dim} source dims")
        for col in ("index", "name", "unit", "kinds", "group", "description"):
            table.add_column(col)
        for d in task.dims:
            group = d.group + (f" -> {d.pairs_with}" if d.pairs_with else "")
            table.add_row(str(d.index), d.name, d.unit, ",".join(d.kinds), group, d.description)
        _console().print(table)
        return 0
    rows = [_row(t) for t in list_tasks()]
    if args.json:
        sys.stdout.write(json.dumps(rows, indent=2) + "\n")
        return 0
    table = Table(title="LESR tasks")
    for col in ("id", "env id", "s dim", "a dim", "metric", "family", "w"):
        numeric = "dim" in col or col == "w"
        table.add_column(col, justify="right" if numeric else "left", no_wrap=not numeric)
    for r in rows:
        table.add_row(
            r["id"],
            r["env_id"],
            str(r["source_dim"]),
            str(r["action_dim"]),
            r["metric"],
            r["family"],
            f"{r['intrinsic_weight']:g}",
        )
    _console().print(table)
    return 0


def _console():
    from rich.console import Console

    # Piped output gets room for the widest ids instead of rich's 80-column default.
    return Console() if sys.stdout.isatty() else Console(width=120)

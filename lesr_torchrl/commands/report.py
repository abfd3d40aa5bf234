"""``lesr report``: rebuild the report (``report.md`` and PNG plots) of a run directory."""

from __future__ import annotations

import argparse

__all__ = ["register", "run"]


def register(subparsers) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "report",
        help="write report.md and the plots of a run directory",
        description=(
            "Write report.md (per-iteration table, best code, final table with mean ± std "
            "and RPI/PI) and the PNG plots (learning curves, Lipschitz bars, best score per "
            "iteration) of a run directory. Works on unfinished runs too."
        ),
        epilog="example:\n  lesr report runs/Swimmer-v5-20261214-101500",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("run_dir", metavar="DIR", help="a run directory written by `lesr run`")
    parser.add_argument("--no-plots", action="store_true", help="write report.md only")
    parser.set_defaults(func=run)
    return parser


def run(args: argparse.Namespace) -> int:
    from rich.console import Console

    from lesr_torchrl.report import write_report

    console = Console(stderr=True)
    try:
        path = write_report(args.run_dir, plots=not args.no_plots)
    except FileNotFoundError as err:
        console.print(f"[red]lesr report:[/red] {err}")
        return 2
    Console().print(f"wrote {path}")
    return 0

"""The ``lesr`` command.

Each subcommand lives in ``lesr_torchrl.commands.<name>`` and exposes
``register(subparsers)`` (light: argparse only) and ``run(args) -> int`` (imports
what it needs). Building the parser therefore imports no torch, torchrl or
anthropic, and ``lesr --help``, ``lesr tasks`` and ``lesr prompt`` answer at once.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys

from lesr_torchrl import __version__
from lesr_torchrl.algorithms.registry import PLUGINS_ENV, load_plugins

__all__ = ["build_parser", "main"]

# Order is the order shown in ``lesr --help``.
_COMMANDS = ("run", "train", "check", "report", "tasks", "prompt")

_EPILOG = """\
examples:
  lesr tasks                                   list the registered tasks
  lesr prompt --task Swimmer-v5                print the initial LLM prompt
  lesr check --task Swimmer-v5 answer.md       check an LLM answer
  lesr run --task Swimmer-v5 --preset quick    a small LESR search (offline proposer)
  lesr train --task Hopper-v5 --code best.py --algo sac --steps 100000
  lesr report runs/Swimmer-v5-20261214-101500  rebuild a run's report
"""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="lesr",
        description=(
            "LESR: an LLM writes state-representation and intrinsic-reward functions, "
            "TorchRL trains them, Lipschitz feedback guides the next round."
        ),
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("-V", "--version", action="version", version=f"lesr-torchrl {__version__}")
    parser.add_argument(
        "-v", "--verbose", action="count", default=0, help="more logging (-vv: debug)"
    )
    parser.add_argument(
        "--plugin",
        action="append",
        default=[],
        metavar="MODULE",
        help="import MODULE first (repeatable): it registers algorithms or LLM backends "
        f"with register_algorithm / register_backend; also ${PLUGINS_ENV} (comma-separated)",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in _COMMANDS:
        importlib.import_module(f"lesr_torchrl.commands.{name}").register(sub)
    for command in sub.choices.values():
        # -v after the subcommand too. Its own dest: a subcommand's namespace is copied
        # over the main one, so a shared dest would drop the count given before it.
        command.add_argument(
            "-v",
            "--verbose",
            dest="verbose_after",
            action="count",
            default=argparse.SUPPRESS,
            help="more logging (-vv: debug)",
        )
    return parser


def _plugins(argv: list[str]) -> list[str]:
    """The modules of ``--plugin MODULE`` / ``--plugin=MODULE`` before the command."""
    out, it = [], iter(argv)
    for arg in it:
        if arg == "--plugin":
            out.append(next(it, ""))
        elif arg.startswith("--plugin="):
            out.append(arg.split("=", 1)[1])
        elif not arg.startswith("-"):
            break  # the command: what follows is its own
    return out


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    # Whatever the terminal's encoding, printing never raises: a character it cannot
    # show is written as its escape (candidate text is made inert before, too).
    for stream in (sys.stdout, sys.stderr):
        if hasattr(stream, "reconfigure"):
            stream.reconfigure(errors="backslashreplace")
    # Plug-ins register before the parser is built (their names are --algo / --llm
    # choices) and, through the environment, in every worker process.
    plugins = [m for m in _plugins(argv) if m]
    if plugins:
        os.environ[PLUGINS_ENV] = ",".join(
            [m for m in os.environ.get(PLUGINS_ENV, "").split(",") if m] + plugins
        )
    try:
        load_plugins()
    except ValueError as err:
        print(f"lesr: {err}", file=sys.stderr)
        return 2
    parser = build_parser()
    args = parser.parse_args(argv)
    verbose = args.verbose + getattr(args, "verbose_after", 0)
    logging.basicConfig(
        level=logging.WARNING - 10 * min(verbose, 2),
        format="%(levelname)s %(name)s: %(message)s",
    )
    if args.command is None:
        parser.print_help()
        return 2
    with _sigterm_as_exit():
        return int(args.func(args) or 0)


class _sigterm_as_exit:  # noqa: N801 (used as a context manager, like a function)
    """SIGTERM (a preemption's notice) ends the command as an exit does: its executor's
    workers are asked to stop and write their checkpoints first (see
    :mod:`lesr_torchrl.executors`), and ``--resume`` goes on from them."""

    def __enter__(self):
        import signal
        import threading

        self.previous = None
        if threading.current_thread() is threading.main_thread():
            self.previous = signal.signal(signal.SIGTERM, _exit_on_sigterm)
        return self

    def __exit__(self, *exc) -> None:
        import signal

        if self.previous is not None:
            signal.signal(signal.SIGTERM, self.previous)


def _exit_on_sigterm(signum, frame) -> None:
    raise SystemExit(128 + signum)


if __name__ == "__main__":
    sys.exit(main())

"""``lesr check --task ID FILE``: check an LLM answer (or a code file) as the search does.

Prints the verdict: accepted (dims, features, timing, batched or not, warnings) or
rejected (the reason exactly as the LLM reads it). Exit status 0 when accepted, 1
when rejected, 2 when the file or task cannot be read. ``--json`` prints the verdict
as one JSON object instead.
"""

from __future__ import annotations

import argparse

__all__ = ["register", "run"]


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``check`` subcommand (argparse only: no heavy import here).

    Args:
        subparsers: the ``lesr`` command's subparsers.

    Examples:
        >>> import argparse
        >>> p = argparse.ArgumentParser(); register(p.add_subparsers(dest="command"))
        >>> p.parse_args(["check", "--task", "Swimmer-v5", "a.md"]).file
        'a.md'
    """
    p = subparsers.add_parser(
        "check",
        help="check an LLM answer or code file",
        description=(
            "Extract revise_state/intrinsic_reward from an LLM answer (markdown or a .py "
            "file), check it statically and validate it on real states in an isolated "
            "process. Exit status 0: accepted, 1: rejected."
        ),
        epilog=(
            "examples:\n"
            "  lesr check --task Swimmer-v5 answer.md           verdict as the LLM reads it\n"
            "  lesr check --task FetchPush pair.py --json       the verdict for machines\n"
            "  cat answer.md | lesr check --task Hopper-v5 -    from standard input"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--task", required=True, help="task id, e.g. Swimmer-v5 (see `lesr tasks`)")
    p.add_argument("file", help="the answer (markdown, prose + code) or a Python file; - for stdin")
    p.add_argument("--json", action="store_true", help="print the verdict as JSON")
    p.add_argument(
        "--timeout", type=float, default=None, help="wall-clock limit in seconds (default 10)"
    )
    p.add_argument(
        "--memory-mb", type=float, default=None, help="memory the code may use (default 512)"
    )
    p.add_argument("--states", type=int, default=64, help="number of real states (default 64)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random rollout")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``lesr check``; returns the exit status."""
    import dataclasses
    import json
    import sys
    from pathlib import Path

    from rich.console import Console
    from rich.text import Text

    from lesr_torchrl._inert import inert
    from lesr_torchrl.codegen import check
    from lesr_torchrl.tasks import get_task

    # Candidate code, reasons, warnings, file names and exception text are data: they
    # go out as rich Text (never parsed as markup) or with markup and highlight off.
    console = Console(stderr=False, highlight=False)

    def error(message: str) -> int:
        Console(stderr=True, highlight=False).print(
            Text.assemble(("error:", "red"), " ", message), soft_wrap=True
        )
        return 2

    try:
        task = get_task(args.task)
    except KeyError as err:
        return error(str(err.args[0] if err.args else err))
    try:
        raw = sys.stdin.buffer.read() if args.file == "-" else Path(args.file).read_bytes()
    except OSError as err:
        return error(f"cannot read {args.file}: {err}")
    try:
        answer = raw.decode("utf-8")
    except UnicodeDecodeError as err:
        line = raw.count(b"\n", 0, err.start) + 1
        return error(
            f"{args.file} is not UTF-8 text (byte 0x{raw[err.start]:02x} at line {line}, "
            f"offset {err.start}); save the answer as UTF-8"
        )
    states = check.source_states(task, args.states, args.seed)
    verdict = check.check_answer(
        answer,
        task,
        timeout_s=args.timeout or check.DEFAULT_TIMEOUT_S,
        memory_mb=args.memory_mb or check.DEFAULT_MEMORY_MB,
        states=states,
    )
    if args.json:
        data = dataclasses.asdict(verdict)
        data.pop("answer", None)  # the caller has it
        sys.stdout.write(json.dumps(data, indent=2) + "\n")
        return 0 if verdict.accepted else 1
    if verdict.accepted:
        c = verdict.checked
        assert c is not None
        console.print(f"[bold green]accepted[/bold green] on {task.id}")
        console.print(
            f"  source dim {c.source_dim}, {c.n_features} extra features "
            f"(revise_state returns {c.feature_dim} values)"
        )
        console.print(
            f"  revise_state {c.revise_state_us:.1f} us/call, "
            f"intrinsic_reward {c.intrinsic_reward_us:.1f} us/call (median)"
        )
        console.print(f"  slowest call: {c.max_call_s * 1e3:.3f} ms")
        console.print(f"  batched: {'yes' if c.batched else 'no (called per state)'}")
        for w in c.warnings:
            console.print(
                Text.assemble("  ", ("warning:", "yellow"), " ", inert(w)), soft_wrap=True
            )
        return 0
    console.print(
        Text.assemble(("rejected", "bold red"), f" on {task.id} (stage: {verdict.stage})")
    )
    console.print(Text(inert(verdict.reason)), soft_wrap=True)
    return 1

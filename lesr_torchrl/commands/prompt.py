"""``lesr prompt``: print a prompt of the LESR loop for a task."""

from __future__ import annotations

import argparse
import json
import sys

__all__ = ["register", "run"]

_EPILOG = """\
examples:
  lesr prompt --task Swimmer-v5                       the initial prompt
  lesr prompt --task FetchPush --kind initial > p.txt
  lesr prompt --task Hopper-v5 --kind analysis --results cands.json
  lesr prompt --task Hopper-v5 --kind next --history history.json
  lesr prompt --task Hopper-v5 --template-dir my_templates/

--results: a JSON list of candidate dicts (code, score, status, error, lipschitz,
lipschitz_names, source_dim). --history: a JSON list of {iteration, codes, suggestion}.
"""


def register(subparsers) -> argparse.ArgumentParser:
    from lesr_torchrl.prompts.feedback import feedback_names  # light: the registry

    parser = subparsers.add_parser(
        "prompt",
        help="print the LLM prompt for a task",
        description=(
            "Print a prompt of the LESR loop for a task: the initial prompt (default), the "
            "feedback analysis prompt of a set of results, or a later iteration's prompt."
        ),
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--task", required=True, metavar="ID", help="task id (see `lesr tasks`)")
    parser.add_argument(
        "--kind",
        choices=("initial", "analysis", "next"),
        default="initial",
        help="which prompt (default: initial)",
    )
    parser.add_argument("--results", metavar="JSON", help="candidates file for --kind analysis")
    parser.add_argument(
        "--feedback",
        choices=feedback_names(),
        default="lipschitz",
        help="feedback section of the analysis prompt (default: lipschitz)",
    )
    parser.add_argument("--history", metavar="JSON", help="history file for --kind next")
    parser.add_argument("--template-dir", metavar="DIR", help="folder overriding the templates")
    parser.add_argument(
        "--task-file",
        action="append",
        default=[],
        metavar="PATH",
        help="register the tasks of a TOML/JSON task file first (repeatable)",
    )
    parser.set_defaults(func=run)
    return parser


def _read_json(path: str | None, what: str) -> list:
    if not path:
        raise SystemExit(f"lesr prompt: --kind {what} needs its JSON file (see --help)")
    with open(path, encoding="utf-8") as f:
        data = json.load(f)
    if not isinstance(data, list):
        raise SystemExit(f"lesr prompt: {path} must hold a JSON list")
    return data


def run(args: argparse.Namespace) -> int:
    from lesr_torchrl.prompts import analysis_prompt, initial_prompt, next_iteration_prompt
    from lesr_torchrl.tasks import get_task, load_task_file

    for path in args.task_file:
        load_task_file(path, overwrite=True)
    try:
        task = get_task(args.task)
    except KeyError as err:
        sys.stderr.write(f"lesr prompt: {err.args[0]}\n")
        return 2
    if args.kind == "initial":
        text = initial_prompt(task, template_dir=args.template_dir)
    elif args.kind == "analysis":
        text = analysis_prompt(
            task,
            _read_json(args.results, "analysis"),
            feedback=args.feedback,
            template_dir=args.template_dir,
        )
    else:
        text = next_iteration_prompt(
            task, _read_json(args.history, "next"), template_dir=args.template_dir
        )
    sys.stdout.write(text if text.endswith("\n") else text + "\n")
    return 0

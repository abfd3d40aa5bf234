"""``lesr run``: the whole LESR search (Algorithm 1), or continue one with ``--resume``."""

from __future__ import annotations

import argparse
import logging

__all__ = ["register", "run"]


def _preset_lines() -> str:
    from lesr_torchrl.search import PRESETS

    lines = []
    for name, values in PRESETS.items():
        seeds = ",".join(str(s) for s in values["seeds"])
        train = " ".join(f"{k}={v}" for k, v in values.get("train_overrides", {}).items())
        lines.append(
            f"  {name:<6} K={values['samples']} I={values['iterations']} "
            f"n_small={int(values['n_small'])} n_final={int(values['n_final'])} seeds={seeds}"
            + (f" ({train})" if train else "")
        )
    return "\n".join(lines)


_EPILOG = """\
presets (any option given on the command line overrides its preset's value):
{presets}

examples:
  lesr run --task Swimmer-v5 --preset quick            a small search, about 15 min on 2 cores
  lesr run --task Hopper-v5 --preset paper --executor ray --ray-address auto
  lesr run --task Swimmer-v5 --preset smoke --llm offline --out runs/smoke
  lesr run --task Ant-v5 --no-feedback                 the paper's "w/o FB" ablation (I=1, K=10)
  lesr run --task Ant-v5 --mode no_intrinsic           "w/o IR"; no_state is "w/o SR"
  lesr run --task Swimmer-v5 --method eureka           the EUREKA-style reward-only baseline
  lesr run --resume runs/Swimmer-v5-20261214-101500    finish an interrupted run

The LLM defaults to anthropic when ANTHROPIC_API_KEY is set, else to the offline
proposer (no network; the report says so).
"""


# SearchConfig fields without a flag: --preset and the LLM options below fill them.
_EXCLUDED = ("preset", "llm_options")
# Spellings kept from before the flags were generated from SearchConfig.
_ALIASES = {
    "samples": ("-K",),
    "iterations": ("-I",),
    "max_workers": ("--workers",),
    "max_retries_per_slot": ("--max-retries",),
    "candidate_timeout_s": ("--candidate-timeout",),
    "heartbeat_timeout_s": ("--heartbeat-timeout",),
    "train_overrides": ("--train-set",),
    "task_files": ("--task-file",),
}


def register(subparsers) -> argparse.ArgumentParser:
    from lesr_torchrl.algorithms import algorithm_names
    from lesr_torchrl.commands._flags import add_config_flags
    from lesr_torchrl.llm import backend_names
    from lesr_torchrl.prompts.feedback import feedback_names
    from lesr_torchrl.search import PRESETS, SearchConfig
    from lesr_torchrl.search.schedules import schedule_names

    parser = subparsers.add_parser(
        "run",
        help="run the LESR search (sample, train, feedback, select, final evaluation)",
        description=(
            "The LESR search: an LLM writes K pairs of revise_state / intrinsic_reward, each "
            "trains for N_small steps concurrently, per-dimension Lipschitz constants and "
            "scores go back to the LLM, I iterations; the best pair and the plain baseline "
            "are then trained for N steps on every seed. Everything is written to a new run "
            "directory as it completes."
        ),
        epilog=_EPILOG.format(presets=_preset_lines()),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    a = parser.add_argument
    a(
        "--preset",
        choices=tuple(PRESETS),
        default="quick",
        help="budget preset (default: quick; see below)",
    )
    a(
        "--resume",
        default=None,
        metavar="DIR",
        help="continue an interrupted run as its config.json says; only --llm, --model, "
        "--base-url and --max-llm-tokens may change",
    )
    a("--model", default=None, help="LLM model id (default: the backend's)")
    a("--base-url", default=None, metavar="URL", help="LLM API base URL (default: the backend's)")
    a(
        "--max-llm-tokens",
        type=int,
        default=None,
        metavar="N",
        help="token budget of the whole run; a request past it is refused (default: none)",
    )
    a(
        "--llm-option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="an option of the --llm backend (repeatable; VALUE as JSON, else text), "
        "checked against the backend's options: e.g. --llm-option temperature=0.7 "
        f"(backends: {', '.join(backend_names())})",
    )
    add_config_flags(
        parser.add_argument_group("the search (SearchConfig)"),
        SearchConfig,
        exclude=_EXCLUDED,
        aliases=_ALIASES,
        # the registries' names, plug-ins included (the Literal fields give their own)
        choices={
            "algo": algorithm_names(),
            "feedback": feedback_names(),
            "schedule": schedule_names(),
        },
        shown=dict.fromkeys(PRESETS["quick"], "the preset's"),
        helps={"task_files": "TOML/JSON task files whose tasks are registered first"},
    )
    parser.set_defaults(func=run)
    # What each option is when not given, to tell which ones --resume would ignore.
    parser.set_defaults(_defaults={a.dest: a.default for a in parser._actions})
    return parser


# The options --resume accepts besides the directory (the LLM may change on resume).
_RESUME_OPTIONS = {
    *("resume", "llm", "model", "base_url", "max_llm_tokens", "llm_option"),
    *("func", "command", "verbose", "verbose_after", "_defaults", "plugin"),  # argparse's own
}


def _llm_options(args: argparse.Namespace) -> dict:
    """The backend options given: --model, --base-url, --max-llm-tokens and each
    --llm-option, the latter checked against the --llm backend's options.

    Raises:
        ValueError: a malformed --llm-option, or one the backend does not take.
    """
    from lesr_torchrl.commands._flags import llm_option_pairs

    given = {
        k: v
        for k, v in (
            ("model", args.model),
            ("base_url", args.base_url),
            ("max_llm_tokens", args.max_llm_tokens),
        )
        if v is not None
    }
    extra = llm_option_pairs(getattr(args, "llm_option", None) or [])
    if extra:
        from lesr_torchrl.llm import check_backend_options, default_llm_spec

        check_backend_options(args.llm or default_llm_spec(), extra)
    return {**given, **extra}


def config_from_args(args: argparse.Namespace):
    """The :class:`~lesr_torchrl.search.SearchConfig` the options describe."""
    from lesr_torchrl.commands._flags import config_kwargs
    from lesr_torchrl.search import SearchConfig

    given = config_kwargs(args, SearchConfig, exclude=_EXCLUDED)
    return SearchConfig.from_preset(args.preset, llm_options=_llm_options(args) or None, **given)


def _ignored_with_resume(args: argparse.Namespace, parser_defaults: dict) -> list[str]:
    return sorted(
        "--" + k.replace("_", "-")
        for k, v in vars(args).items()
        if k not in _RESUME_OPTIONS and v != parser_defaults.get(k)
    )


def run(args: argparse.Namespace) -> int:
    from rich.console import Console

    from lesr_torchrl.llm.base import LLMError
    from lesr_torchrl.report import final_table
    from lesr_torchrl.search import resume, run_search

    console = Console(stderr=True)

    def say(text: str, style: str | None = "red") -> None:
        # Error text may quote candidate code or a server's answer: never markup.
        console.print(text, style=style, markup=False, highlight=False, soft_wrap=True)

    # The search's stage and candidate lines are the plain-log progress view.
    logging.getLogger("lesr_torchrl.search").setLevel(logging.INFO)
    try:
        if args.resume:
            extra = _ignored_with_resume(args, getattr(args, "_defaults", {}))
            if extra:
                say(
                    f"lesr run: --resume continues the run as its config.json says; "
                    f"{', '.join(extra)} cannot change it (only --llm, --model, --base-url, "
                    "--max-llm-tokens can)"
                )
                return 2
            run_dir = resume(args.resume, llm=args.llm, llm_options=_llm_options(args) or None)
        else:
            config = config_from_args(args)
            if config.executor != "ray":  # a cluster's workers have their own devices
                from lesr_torchrl.devices import check_hardware

                check_hardware(config.device, config.precision)
            run_dir = run_search(config)
    except (ValueError, FileExistsError, FileNotFoundError, KeyError) as err:
        say(f"lesr run: {err.args[0] if isinstance(err, KeyError) and err.args else err}")
        return 2
    except (LLMError, KeyboardInterrupt) as err:
        notes = getattr(err, "__notes__", [])
        if not notes and isinstance(err, LLMError):
            # Raised while building the backend: nothing was written.
            say(f"lesr run: {err}")
            return 2
        what = "interrupted" if isinstance(err, KeyboardInterrupt) else f"the LLM failed: {err}"
        say(f"lesr run: {what}")
        for note in notes:
            say(note, style=None)
        return 130 if isinstance(err, KeyboardInterrupt) else 1
    from lesr_torchrl import rundir

    summary = rundir.read_final(run_dir, default=None)
    out = Console()
    if summary is not None:
        out.print(final_table(summary))
    out.print(
        f"run directory: {run_dir}  (report: {run_dir / rundir.REPORT})",
        markup=False,
        highlight=False,
        soft_wrap=True,
    )
    return 0

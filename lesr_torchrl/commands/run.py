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


def register(subparsers) -> argparse.ArgumentParser:
    from lesr_torchrl.search import CANDIDATE_MODES, FEEDBACKS, METHODS, SearchConfig

    d = SearchConfig()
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
    a("--task", default=None, metavar="ID", help=f"task id, see `lesr tasks` (default: {d.task})")
    a(
        "--preset",
        choices=("smoke", "quick", "paper"),
        default="quick",
        help="budget preset (default: quick; see below)",
    )
    a(
        "--method",
        choices=METHODS,
        default=None,
        help=f"lesr, or eureka: the reward-only baseline (default: {d.method})",
    )
    a(
        "-K",
        "--samples",
        type=int,
        default=None,
        metavar="K",
        help="answers per iteration (default: the preset's)",
    )
    a(
        "-I",
        "--iterations",
        type=int,
        default=None,
        metavar="I",
        help="feedback iterations (default: the preset's)",
    )
    a(
        "--n-small",
        type=float,
        default=None,
        metavar="STEPS",
        help="training steps per candidate during the search (default: the preset's)",
    )
    a(
        "--n-final",
        type=float,
        default=None,
        metavar="STEPS",
        help="training steps of the final evaluation (default: the preset's)",
    )
    a(
        "--seeds",
        type=int,
        nargs="+",
        default=None,
        metavar="SEED",
        help="seeds of the final evaluation (default: the preset's)",
    )
    a(
        "--search-seed",
        type=int,
        default=None,
        metavar="SEED",
        help=f"seed every candidate trains with during the search (default: {d.search_seed})",
    )
    a(
        "--algo",
        choices=("td3", "sac", "ppo"),
        default=None,
        help=f"RL algorithm of every training (default: {d.algo})",
    )
    a(
        "--feedback",
        choices=FEEDBACKS,
        default=None,
        help="what the analysis prompt shows: lipschitz (LC), return (DR), spectral (SN), "
        f"none (w/o LC) (default: {d.feedback})",
    )
    a(
        "--no-feedback",
        action="store_true",
        default=None,
        help=f"the w/o FB ablation: one iteration of {d.no_feedback_samples} answers",
    )
    a(
        "--intrinsic-weight",
        type=float,
        default=None,
        metavar="W",
        help="w of r + w * r_i (default: the task's, 0.02 MuJoCo, 0.2 robotics)",
    )
    a(
        "--mode",
        choices=CANDIDATE_MODES,
        default=None,
        help="what candidates train with: lesr, no_intrinsic (w/o IR), no_state (w/o SR), "
        f"intrinsic_only (w/o ER), drop_source (default: {d.mode})",
    )
    a(
        "--final-mode",
        choices=CANDIDATE_MODES,
        default=None,
        help="mode of the best pair's final training (default: --mode; intrinsic_only is "
        "the paper's Directly Intrinsic)",
    )
    a(
        "--llm",
        default=None,
        metavar="SPEC",
        help="anthropic, offline, replay:PATH or openai (default: anthropic if "
        "ANTHROPIC_API_KEY is set, else offline)",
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
        "--executor",
        choices=("local", "ray", "inline"),
        default=None,
        help=f"where candidates train (default: {d.executor})",
    )
    a(
        "--workers",
        type=int,
        default=None,
        metavar="N",
        help="concurrent local workers (default: the number of cores)",
    )
    a(
        "--ray-address",
        default=None,
        metavar="ADDR",
        help="Ray cluster to connect to (default: start a local Ray)",
    )
    a(
        "--num-cpus",
        type=float,
        default=None,
        help=f"CPUs per candidate on Ray (default: {d.num_cpus:g})",
    )
    a(
        "--num-gpus",
        type=float,
        default=None,
        help=f"GPUs per candidate on Ray (default: {d.num_gpus:g})",
    )
    a(
        "--max-retries",
        type=int,
        default=None,
        metavar="N",
        help=f"follow-ups an invalid answer gets before its slot is given up (default: "
        f"{d.max_retries_per_slot})",
    )
    a(
        "--candidate-timeout",
        type=float,
        default=None,
        metavar="SECONDS",
        help="wall-clock limit of one training; 0 for none (default: from its budget, 5x "
        "the time at 130 steps/s, at least 600 s)",
    )
    a(
        "--heartbeat-timeout",
        type=float,
        default=None,
        metavar="SECONDS",
        help="stop a training whose worker reports no progress for this long, recorded as "
        f"hung (default: {d.heartbeat_timeout_s:g})",
    )
    a(
        "--worker-memory-mb",
        type=float,
        default=None,
        metavar="MIB",
        help=f"resident-memory limit of each training (default: {d.worker_memory_mb:g})",
    )
    a(
        "--train-set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a TrainConfig field for every training, e.g. eval_every=5000 (repeatable)",
    )
    a(
        "--task-file",
        action="append",
        default=[],
        metavar="PATH",
        help="register the tasks of a TOML/JSON task file first (repeatable)",
    )
    a(
        "--out",
        default=None,
        metavar="DIR",
        help="the run directory (default: runs/<task>-<stamp>); refused if it holds a run",
    )
    a(
        "--runs-root",
        default=None,
        metavar="DIR",
        help=f"where new runs go (default: {d.runs_root})",
    )
    a(
        "--resume",
        default=None,
        metavar="DIR",
        help="continue an interrupted run as its config.json says; only --llm, --model, "
        "--base-url and --max-llm-tokens may change",
    )
    parser.set_defaults(func=run)
    # What each option is when not given, to tell which ones --resume would ignore.
    parser.set_defaults(_defaults={a.dest: a.default for a in parser._actions})
    return parser


# The options --resume accepts besides the directory (the LLM may change on resume).
_RESUME_OPTIONS = {
    *("resume", "llm", "model", "base_url", "max_llm_tokens"),
    *("func", "command", "verbose", "_defaults"),  # argparse's own
}


def _llm_options(args: argparse.Namespace) -> dict:
    return {
        k: v
        for k, v in (
            ("model", args.model),
            ("base_url", args.base_url),
            ("max_llm_tokens", args.max_llm_tokens),
        )
        if v is not None
    }


def _value(text: str):
    import json

    try:
        return json.loads(text)
    except ValueError:
        return text


def config_from_args(args: argparse.Namespace):
    """The :class:`~lesr_torchrl.search.SearchConfig` the options describe."""
    from lesr_torchrl.search import SearchConfig

    train = {}
    for item in args.train_set:
        key, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"--train-set {item!r} must be KEY=VALUE")
        train[key.strip()] = _value(value.strip())
    llm_options = _llm_options(args)
    return SearchConfig.from_preset(
        args.preset,
        task=args.task,
        method=args.method,
        samples=args.samples,
        iterations=args.iterations,
        n_small=None if args.n_small is None else int(args.n_small),
        n_final=None if args.n_final is None else int(args.n_final),
        seeds=args.seeds,
        search_seed=args.search_seed,
        algo=args.algo,
        feedback=args.feedback,
        no_feedback=args.no_feedback,
        intrinsic_weight=args.intrinsic_weight,
        mode=args.mode,
        final_mode=args.final_mode,
        llm=args.llm,
        llm_options=llm_options or None,
        executor=args.executor,
        max_workers=args.workers,
        ray_address=args.ray_address,
        num_cpus=args.num_cpus,
        num_gpus=args.num_gpus,
        max_retries_per_slot=args.max_retries,
        candidate_timeout_s=args.candidate_timeout,
        heartbeat_timeout_s=args.heartbeat_timeout,
        worker_memory_mb=args.worker_memory_mb,
        out=args.out,
        runs_root=args.runs_root,
        train_overrides=train or None,
        task_files=args.task_file or None,
    )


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

    summary_path = rundir.final_dir(run_dir) / rundir.SUMMARY
    out = Console()
    if summary_path.exists():
        out.print(final_table(rundir.read_json(summary_path)))
    out.print(
        f"run directory: {run_dir}  (report: {run_dir / rundir.REPORT})",
        markup=False,
        highlight=False,
        soft_wrap=True,
    )
    return 0

"""The LESR search (the paper's Algorithm 1): sample, train concurrently, feed
back, select, evaluate; the run directory; resume.

For each of ``iterations`` rounds the LLM is asked for ``samples`` pairs of
``revise_state`` / ``intrinsic_reward``. Every answer is checked (the candidate's
code only ever executes in child processes); an invalid answer is answered with its
rejection reason in the same dialogue, at most ``max_retries_per_slot`` times, and
a slot that never yields a valid pair is recorded as ``invalid`` while the
iteration goes on with fewer candidates. The valid candidates train concurrently
for ``n_small`` steps on the executor; their scores and per-dimension Lipschitz
constants fill the chain-of-thought analysis prompt, whose answer, with the whole
history, makes the next iteration's prompt. The best candidate over all iterations
and the plain baseline are then trained for ``n_final`` steps on each of ``seeds``.

Everything lands in the run directory as it completes (atomic writes)::

    runs/<task>-<stamp>/config.json
                       /llm_transcript.jsonl      every LLM request and answer
                       /events.jsonl              one line per training started/ended
                       /iter_<i>/cand_<k>/{response.md, code.py, check.json,
                                           result.json, curve.csv}
                       /iter_<i>/feedback.md      analysis prompt and the LLM's answer
                       /best/{code.py, summary.json}
                       /final/{best,baseline}_seed<s>/{result.json, curve.csv}
                       /final/summary.json
                       /report.md, *.png

:func:`resume` continues an interrupted run: answered LLM requests are replayed
from the transcript and a candidate whose ``result.json`` exists is not retrained,
so the run ends as an uninterrupted one with the same seeds would.

Iterations and samples are numbered from 0 in the directory names and in
``Request.meta``.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import json
import logging
import math
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from lesr_torchrl.executors import TaskFailure, make_executor, run_candidate
from lesr_torchrl.results import CandidateResult

__all__ = [
    "PRESETS",
    "SearchConfig",
    "improvement",
    "resume",
    "run_search",
    "visible_feedback",
]

_log = logging.getLogger(__name__)

METHODS = ("lesr", "eureka")
FEEDBACKS = ("lipschitz", "return", "spectral", "none")
MODES = ("lesr", "no_intrinsic", "no_state", "intrinsic_only", "drop_source")
EXECUTORS = ("local", "ray", "inline")

# Which LipschitzMonitor mode measures the constants each --feedback shows the LLM
# (paper: LC = per-dimension vs reward, DR = vs discounted return, SN = critic
# spectral norm). "none" (the paper's "w/o LC") still measures them for the report.
_MONITOR_MODE = {
    "lipschitz": "reward",
    "return": "return",
    "spectral": "spectral",
    "none": "reward",
}


def visible_feedback(candidates: list[dict[str, Any]], mode: str) -> list[dict[str, Any]]:
    """The candidate records as the analysis prompt of ``mode`` shows them.

    What a proposer reads through ``Request.meta["feedback"]`` is what the prompt
    says, so a proposer that reads records (the offline one) sees an ablation the
    way an LLM does: ``"none"`` (w/o LC) carries neither constants nor spectral
    norms, ``"spectral"`` (SN) the critic's spectral-norm bound instead of the
    per-dimension constants, ``"lipschitz"`` and ``"return"`` the constants their
    monitor mode measured (against the reward, or the discounted return).

    Examples:
        >>> c = {"score": 1.0, "lipschitz": [2.0], "spectral_norm": 3.0}
        >>> visible_feedback([c], "none")
        [{'score': 1.0, 'lipschitz': None, 'spectral_norm': None}]
        >>> visible_feedback([c], "spectral")[0]["lipschitz"], visible_feedback([c], "return")
        (None, [{'score': 1.0, 'lipschitz': [2.0], 'spectral_norm': None}])
    """
    if mode in ("lipschitz", "return"):
        hide: tuple[str, ...] = ("spectral_norm",)
    elif mode == "spectral":
        hide = ("lipschitz",)
    else:
        hide = ("lipschitz", "spectral_norm")
    return [{**c, **dict.fromkeys(hide)} for c in candidates]


# The follow-up to a rejected reward function (the EUREKA-style baseline).
_EUREKA_RETRY = """Your previous answer could not be used:
{reason}

Please answer again with one corrected ```python code block that defines
`compute_reward(s)`. Only `numpy` and `math` may be imported. `s` is the
{total_dim}-dimensional NumPy state; return a tuple `(total, components)` where
`total` is one finite float and `components` a dict mapping each term's name to its
finite float value."""

# Seconds a worker gets past --candidate-timeout (start-up, the final evaluation)
# before the executor kills it.
_TIMEOUT_GRACE_S = 120.0

# The default wall-clock limit of one training, from its step budget: LIMIT_FACTOR
# times as long as it takes at REFERENCE_STEPS_PER_S (the TD3 rate measured on one
# core here, benchmarks/td3_throughput.py, evaluations included), never under
# LIMIT_FLOOR_S. A candidate that needs more is far slower than any sound one.
REFERENCE_STEPS_PER_S = 130.0
LIMIT_FACTOR = 5.0
LIMIT_FLOOR_S = 600.0

# TrainConfig fields the search sets for every training itself (--train-set can't).
_SEARCH_OWNED = ("steps", "seed", "algo", "mode", "intrinsic_weight", "lipschitz_mode")


def training_limit_s(steps: int, candidate_timeout_s: float | None) -> float | None:
    """The wall-clock limit of a training of ``steps`` env steps.

    ``candidate_timeout_s=None`` derives it from the budget: ``max(LIMIT_FLOOR_S,
    LIMIT_FACTOR * steps / REFERENCE_STEPS_PER_S)``; 0 or ``inf`` means no limit.

    Examples:
        >>> training_limit_s(6000, None), training_limit_s(800_000, None)
        (600.0, 30769.23076923077)
        >>> training_limit_s(6000, 90.0), training_limit_s(6000, float("inf"))
        (90.0, None)
    """
    if candidate_timeout_s is not None:
        value = float(candidate_timeout_s)
        return None if value <= 0 or value == math.inf else value
    return max(LIMIT_FLOOR_S, LIMIT_FACTOR * steps / REFERENCE_STEPS_PER_S)


ProgressHook = Callable[[str, dict[str, Any]], None]


@dataclass
class SearchConfig:
    """Everything one LESR search needs; saved as the run's ``config.json``.

    Args:
        task: task id (``lesr tasks`` lists them).
        method: ``"lesr"`` (state representation + intrinsic reward) or
            ``"eureka"`` (the reward-only baseline: the LLM writes a reward function,
            TD3 trains on it alone, the task's own score judges it).
        samples: K, answers requested per iteration (paper: 6).
        iterations: I, feedback rounds (paper: 3).
        n_small: training steps per candidate during the search (paper: 8e5).
        n_final: training steps of the final evaluation (paper: 1e6).
        seeds: seeds of the final evaluation, best pair and baseline alike (paper: 5).
        search_seed: the seed every candidate trains with during the search, so
            candidates differ only by their code.
        algo: the RL algorithm of candidate and final training (``td3``, ``sac``,
            ``ppo``).
        feedback: what the analysis prompt shows: ``"lipschitz"`` (paper: LC),
            ``"return"`` (DR), ``"spectral"`` (SN) or ``"none"`` (w/o LC, scores only).
        no_feedback: the paper's "w/o FB" ablation: one iteration of
            ``no_feedback_samples`` answers, no analysis.
        no_feedback_samples: K when ``no_feedback`` (paper: 10).
        intrinsic_weight: w of ``r + w * r_i``; ``None`` takes the task's (paper:
            0.02 MuJoCo, 0.2 robotics).
        mode: what candidates train with during the search: ``lesr``,
            ``no_intrinsic`` (w/o IR), ``no_state`` (w/o SR), ``intrinsic_only``
            (LESR w/o ER), ``drop_source``.
        final_mode: the mode of the best pair's final training; ``None`` is
            ``mode`` (``"intrinsic_only"`` gives the paper's "Directly Intrinsic").
        llm: LLM spec (``anthropic``, ``offline``, ``replay:PATH``, ``openai``);
            ``None`` picks the default (anthropic when a key is set, else offline).
        llm_options: keywords for ``make_llm`` (``model``, ``base_url``,
            ``max_tokens``, ...).
        executor: ``"local"`` (worker processes), ``"ray"`` or ``"inline"``.
        max_workers: concurrent local workers (``None``: the number of cores).
        ray_address: Ray cluster address (``None``: a local Ray instance).
        num_cpus: CPUs per candidate (Ray).
        num_gpus: GPUs (fraction allowed) per candidate (Ray).
        max_retries_per_slot: follow-up messages an invalid answer gets before its
            slot is recorded as invalid (so at most ``1 + max_retries_per_slot``
            requests per slot).
        candidate_timeout_s: wall-clock limit of one training; ``None`` derives it
            from the budget (:func:`training_limit_s`: 5x the time at 130 steps/s, at
            least 600 s); 0 or ``inf``: none. The trainer stops itself there with its
            partial result (status ``timeout``).
        heartbeat_timeout_s: a local worker that reports no progress for this long is
            killed and its candidate recorded as hung (status ``timeout``).
        worker_memory_mb: resident-memory limit of each training in MiB: past it the
            training stops with status ``failed`` (``memory: ...``); a worker that
            does not stop is killed at 1.25x.
        check_timeout_s: wall-clock limit of checking one answer.
        out: the run directory; ``None`` makes ``runs_root/<task>-<stamp>``.
        runs_root: where new run directories go.
        train_overrides: :class:`~lesr_torchrl.train.TrainConfig` fields for every
            training (e.g. ``{"eval_every": 5000}``).
        preset: the preset these values started from (recorded, not applied).

    Examples:
        >>> cfg = SearchConfig.from_preset("smoke", task="Hopper-v5")
        >>> (cfg.task, cfg.samples, cfg.iterations)
        ('Hopper-v5', 2, 2)
        >>> SearchConfig(no_feedback=True).effective_counts()
        (10, 1)
    """

    task: str = "Swimmer-v5"
    method: str = "lesr"
    samples: int = 6
    iterations: int = 3
    n_small: int = 800_000
    n_final: int = 1_000_000
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    search_seed: int = 0
    algo: str = "td3"
    feedback: str = "lipschitz"
    no_feedback: bool = False
    no_feedback_samples: int = 10
    intrinsic_weight: float | None = None
    mode: str = "lesr"
    final_mode: str | None = None
    llm: str | None = None
    llm_options: dict[str, Any] = field(default_factory=dict)
    executor: str = "local"
    max_workers: int | None = None
    ray_address: str | None = None
    num_cpus: float = 1.0
    num_gpus: float = 0.0
    max_retries_per_slot: int = 2
    candidate_timeout_s: float | None = None
    heartbeat_timeout_s: float = 300.0
    worker_memory_mb: float = 8192.0
    check_timeout_s: float = 60.0
    out: str | None = None
    runs_root: str = "runs"
    train_overrides: dict[str, Any] = field(default_factory=dict)
    preset: str | None = None
    task_files: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        self.seeds = tuple(int(s) for s in self.seeds)
        self.task_files = tuple(str(p) for p in self.task_files)
        for name, value, allowed in (
            ("method", self.method, METHODS),
            ("feedback", self.feedback, FEEDBACKS),
            ("mode", self.mode, MODES),
            ("executor", self.executor, EXECUTORS),
        ):
            if value not in allowed:
                raise ValueError(f"{name}={value!r} is not one of {', '.join(allowed)}")
        if self.final_mode is not None and self.final_mode not in MODES:
            raise ValueError(f"final_mode={self.final_mode!r} is not one of {', '.join(MODES)}")
        if self.samples < 1 or self.iterations < 1 or not self.seeds:
            raise ValueError("samples and iterations must be >= 1 and seeds non-empty")
        if self.n_small < 1 or self.n_final < 1:
            raise ValueError("n_small and n_final must be >= 1 training steps")
        for name in ("heartbeat_timeout_s", "worker_memory_mb", "check_timeout_s"):
            value = getattr(self, name)
            if not isinstance(value, int | float) or not value > 0:
                raise ValueError(f"{name} must be a number > 0, got {value!r}")
        if self.max_retries_per_slot < 0:
            raise ValueError("max_retries_per_slot must be >= 0")
        if self.max_workers is not None and self.max_workers < 1:
            raise ValueError("max_workers (--workers) must be >= 1")

    @classmethod
    def from_preset(cls, preset: str, **overrides: Any) -> SearchConfig:
        """A preset's values with ``overrides`` on top (``None`` values are ignored).

        Args:
            preset: ``"smoke"``, ``"quick"`` or ``"paper"`` (see :data:`PRESETS`).
            **overrides: any field of :class:`SearchConfig`; ``train_overrides`` is
                merged into the preset's.

        Examples:
            >>> SearchConfig.from_preset("paper").samples
            6
        """
        if preset not in PRESETS:
            raise ValueError(f"unknown preset {preset!r}; use one of: {', '.join(PRESETS)}")
        values = json.loads(json.dumps(PRESETS[preset]))  # a deep copy
        for key, value in overrides.items():
            if value is None:
                continue
            if key == "train_overrides":
                values.setdefault("train_overrides", {}).update(value)
            else:
                values[key] = value
        values["preset"] = preset
        return cls(**values)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SearchConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in known})

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["seeds"] = list(self.seeds)
        d["task_files"] = list(self.task_files)
        return d

    def effective_counts(self) -> tuple[int, int]:
        """``(K, I)`` after the ``no_feedback`` switch."""
        if self.no_feedback:
            return self.no_feedback_samples, 1
        return self.samples, self.iterations


# The training budgets of the presets. "smoke" runs the whole loop in about two
# minutes on 2 cores (CI); "quick" is a real but small search on Swimmer-v5 in at
# most 15 minutes on 2 cores; "paper" is the paper's Table 5 (K=6, I=3, N_small=8e5,
# N=1e6, 5 seeds, w from the task).
PRESETS: dict[str, dict[str, Any]] = {
    "smoke": {
        "samples": 2,
        "iterations": 2,
        "n_small": 150,
        "n_final": 150,
        "seeds": [0],
        "train_overrides": {"random_steps": 100, "eval_every": 75, "eval_episodes": 1},
    },
    "quick": {
        "samples": 4,  # two rounds of two workers per iteration on 2 cores
        "iterations": 2,
        "n_small": 6_000,
        "n_final": 15_000,
        "seeds": [0, 1],
        "train_overrides": {
            "random_steps": 1_000,
            "eval_every": 2_000,
            "eval_episodes": 2,
            "score_last": 2,
        },
    },
    "paper": {
        "samples": 6,
        "iterations": 3,
        "n_small": 800_000,
        "n_final": 1_000_000,
        "seeds": [0, 1, 2, 3, 4],
        "train_overrides": {},
    },
}


def improvement(ours: float, baseline: float, metric: str) -> float:
    """The paper's improvement of ``ours`` over ``baseline``.

    MuJoCo (``metric="return"``): RPI, the relative performance improvement in
    percent, ``(ours - baseline) / |baseline| * 100`` (the paper divides by the
    baseline; its absolute value keeps the sign meaningful when the baseline return
    is negative). Robotics (``metric="success"``): PI, the success-rate improvement
    in percentage points, ``(ours - baseline) * 100``.

    Args:
        ours: mean score of the best pair.
        baseline: mean score of the plain baseline.
        metric: the task's metric, ``"return"`` or ``"success"``.

    Examples:
        >>> improvement(150.0, 100.0, "return")
        50.0
        >>> improvement(-50.0, -100.0, "return")
        50.0
        >>> round(improvement(0.5, 0.2, "success"), 6)
        30.0
    """
    if metric == "success":
        return (ours - baseline) * 100.0
    if baseline == 0 or not math.isfinite(baseline):
        return float("nan")
    return (ours - baseline) / abs(baseline) * 100.0


# ----------------------------------------------------------------------------- files


def _write_text(path: Path, text: str) -> None:
    """Write-then-rename: a reader (or a resumed run) never sees half a file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _write_json(path: Path, obj: Any) -> None:
    _write_text(path, json.dumps(obj, indent=2, allow_nan=True, default=_json_default) + "\n")


def _json_default(obj: Any) -> Any:
    if hasattr(obj, "tolist"):
        return obj.tolist()
    if dataclasses.is_dataclass(obj):
        return dataclasses.asdict(obj)
    if isinstance(obj, tuple | set):
        return list(obj)
    return repr(obj)


def _read_json(path: Path) -> Any:
    return json.loads(path.read_text(encoding="utf-8"))


def _append_event(run_dir: Path, event: dict[str, Any]) -> None:
    event = {"time": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"), **event}
    with open(run_dir / "events.jsonl", "a", encoding="utf-8") as f:
        f.write(json.dumps(event) + "\n")
        f.flush()
        os.fsync(f.fileno())


def _curve_csv(result: CandidateResult) -> str:
    lines = ["step,score"] + [f"{int(s)},{float(v)!r}" for s, v in result.eval_curve]
    return "\n".join(lines) + "\n"


def _new_run_dir(config: SearchConfig) -> Path:
    if config.out:
        run_dir = Path(config.out)
        if (run_dir / "config.json").exists():
            raise FileExistsError(
                f"{run_dir} already holds a run (config.json is there); continue it with "
                f"`lesr run --resume {run_dir}` or pick another --out"
            )
        run_dir.mkdir(parents=True, exist_ok=True)
        return run_dir
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    base = Path(config.runs_root) / f"{config.task}-{stamp}"
    run_dir, n = base, 1
    while True:
        try:
            run_dir.mkdir(parents=True, exist_ok=False)
            return run_dir
        except FileExistsError:
            n += 1
            run_dir = base.with_name(f"{base.name}-{n}")


# ----------------------------------------------------------------------- the search


def run_search(config: SearchConfig, *, on_progress: ProgressHook | None = None) -> Path:
    """Run a whole search in a new run directory and return the directory.

    Args:
        config: the search's settings.
        on_progress: also called with ``(key, info)`` for every training event
            (``key`` is ``"iter_0/cand_1"`` or ``"final/best_seed0"``; ``info`` holds
            ``event="started"`` with the worker's ``pid``, then the trainer's
            progress dicts), besides the live view.

    The local executor spawns its workers, so a script calling this must guard its
    entry point with ``if __name__ == "__main__":`` (as for any spawned process).

    Examples:
        >>> cfg = SearchConfig.from_preset("smoke", llm="offline")  # doctest: +SKIP
        >>> run_dir = run_search(cfg)  # doctest: +SKIP
        >>> (run_dir / "final" / "summary.json").exists()  # doctest: +SKIP
        True
    """
    if config.llm is None:
        from lesr_torchrl.llm import default_llm_spec

        config = dataclasses.replace(config, llm=default_llm_spec())
    # Before the run directory exists: a typo, a missing key or SDK leaves nothing behind.
    _validate(config)
    _check_llm(config)
    if config.llm == "offline":
        _log.info(
            "the offline proposer writes the code: no LLM is used (set ANTHROPIC_API_KEY "
            "or pass --llm for one)"
        )
    run_dir = _new_run_dir(config)
    meta = {
        "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "argv": sys.argv,
    }
    config_dict = config.to_dict()
    config_dict["out"] = str(run_dir)
    # Absolute, so that a resume from another directory finds them.
    config_dict["task_files"] = [str(Path(p).resolve()) for p in config.task_files]
    _write_json(run_dir / "config.json", {**config_dict, "_meta": meta})
    _run_noting_resume(
        run_dir,
        lambda: _Search(
            run_dir, SearchConfig.from_dict(config_dict), resuming=False, hook=on_progress
        ),
    )
    return run_dir


def resume(
    run_dir: str | os.PathLike[str],
    *,
    on_progress: ProgressHook | None = None,
    llm: str | None = None,
    llm_options: dict[str, Any] | None = None,
) -> Path:
    """Finish an interrupted run in place.

    Answered LLM requests are replayed from ``llm_transcript.jsonl`` (requests past
    the transcript go to the run's LLM), a candidate or final training whose
    ``result.json`` exists is not repeated.

    Args:
        run_dir: the run directory to continue.
        on_progress: as in :func:`run_search`.
        llm: another LLM spec for the requests the transcript does not hold (the
            recorded answers are still replayed, matched on their prompts); the
            change is recorded in ``events.jsonl``. ``None``: the run's own.
        llm_options: options of that backend (``model``, ``base_url``, ...), on top
            of the run's.

    Raises:
        FileNotFoundError: ``run_dir`` holds no ``config.json``.
        ValueError: its ``config.json`` is not a run's configuration.

    Examples:
        >>> resume("runs/Swimmer-v5-20261214-101500")  # doctest: +SKIP
    """
    run_dir = Path(run_dir)
    config = read_run_config(run_dir)
    changed = llm is not None or bool(llm_options)
    if changed:
        recorded = config.llm
        config.llm = llm or config.llm
        config.llm_options = {**config.llm_options, **(llm_options or {})}
        _check_llm(config)
        _append_event(
            run_dir,
            {
                "event": "llm_changed",
                "from": recorded,
                "to": config.llm,
                "options": {k: v for k, v in (llm_options or {}).items() if k != "api_key"},
            },
        )
    _validate(config)
    _run_noting_resume(
        run_dir,
        lambda: _Search(
            run_dir, config, resuming=True, hook=on_progress, prompt_only_replay=changed
        ),
    )
    return run_dir


# What every run's config.json holds (a file without them is not a run's).
_RUN_KEYS = ("task", "method", "samples", "iterations", "n_small", "n_final", "seeds")


def read_run_config(run_dir: str | os.PathLike[str]) -> SearchConfig:
    """The :class:`SearchConfig` of the run in ``run_dir``, validated.

    Raises:
        FileNotFoundError: no ``config.json``.
        ValueError: ``config.json`` is not JSON, or not a run's configuration.

    Examples:
        >>> read_run_config("/nonexistent")  # doctest: +IGNORE_EXCEPTION_DETAIL
        Traceback (most recent call last):
        FileNotFoundError: /nonexistent holds no run (no config.json)
    """
    path = Path(run_dir) / "config.json"
    if not path.is_file():
        raise FileNotFoundError(
            f"{run_dir} holds no run (no config.json); start one with `lesr run`"
        )
    try:
        data = _read_json(path)
    except (ValueError, UnicodeDecodeError) as err:
        raise ValueError(f"{path} is not valid JSON ({err}); it is not a run's config") from None
    missing = [k for k in _RUN_KEYS if not isinstance(data, dict) or k not in data]
    if missing:
        raise ValueError(
            f"{path} is not a run's config (missing {', '.join(missing)}); point --resume "
            "at a directory `lesr run` created"
        )
    try:
        return SearchConfig.from_dict(data)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{path}: {err}") from None


def _validate(config: SearchConfig) -> None:
    """Everything checkable before a request is sent or a file written."""
    from lesr_torchrl.tasks import get_task, load_task_file
    from lesr_torchrl.train import TrainConfig

    for path in config.task_files:
        load_task_file(path, overwrite=True)
    get_task(config.task)  # KeyError listing the known ids
    fields = _train_config_fields()
    for key in config.train_overrides:
        if key not in fields:
            import difflib

            near = difflib.get_close_matches(key, sorted(fields), n=1)
            hint = f"; did you mean {near[0]}?" if near else f"; known: {', '.join(sorted(fields))}"
            raise ValueError(f"--train-set {key}: not a TrainConfig field{hint}")
        if key in _SEARCH_OWNED:
            raise ValueError(
                f"--train-set {key}: the search sets it for every training (use --n-small, "
                "--n-final, --seeds, --search-seed, --algo, --mode, --intrinsic-weight or "
                "--feedback)"
            )
    try:
        TrainConfig(**config.train_overrides)
    except ValueError as err:
        raise ValueError(str(err).replace("TrainConfig.", "--train-set ")) from None
    if config.executor == "ray":
        import importlib.util

        if importlib.util.find_spec("ray") is None:
            raise ValueError(
                "--executor ray needs the ray package: pip install 'lesr-torchrl[ray]'"
            )


def _check_llm(config: SearchConfig) -> None:
    """Build the configured LLM backend once, without a transcript, so that a missing
    key, SDK or replay file is reported before the run directory exists."""
    from lesr_torchrl.llm import make_llm

    spec = config.llm or "offline"
    if spec == "offline":
        return
    options = {k: v for k, v in config.llm_options.items() if k != "resume"}
    make_llm(spec, transcript=None, **options)


def _run_noting_resume(run_dir: Path, make: Callable[[], _Search]) -> None:
    try:
        make().run()
    except BaseException as err:  # Ctrl-C, an LLM outage: tell how to go on
        err.add_note(
            f"the run so far is kept in {run_dir}; continue it with: lesr run --resume {run_dir}"
        )
        raise


@dataclass
class _Slot:
    """One of the K answers of an iteration, through its retries."""

    sample: int
    messages: list[dict[str, str]]
    answers: list[str] = field(default_factory=list)
    reasons: list[str] = field(default_factory=list)
    verdict: Any = None  # the accepted Verdict
    done: bool = False


class _Search:
    def __init__(
        self,
        run_dir: Path,
        config: SearchConfig,
        *,
        resuming: bool,
        hook,
        prompt_only_replay: bool = False,
    ) -> None:
        from lesr_torchrl.tasks import get_task

        self.run_dir = run_dir
        self.config = config  # validated by run_search / resume
        self.task = get_task(config.task)
        self.K, self.I = config.effective_counts()
        self.hook = hook
        self.llm = self._make_llm(resuming, prompt_only_replay)
        # Per-training wall-clock limits go to map() (see _run_jobs).
        self.executor = make_executor(
            config.executor,
            max_workers=config.max_workers,
            heartbeat_s=config.heartbeat_timeout_s,
            memory_mb=config.worker_memory_mb * 1.25,
            ray_address=config.ray_address,
            num_cpus=config.num_cpus,
            num_gpus=config.num_gpus,
        )
        if config.method == "eureka":
            from lesr_torchrl.eureka import EUREKA_INTRINSIC_WEIGHT

            # The reward-only baseline trains on the LLM's reward unscaled.
            self.weight = EUREKA_INTRINSIC_WEIGHT
        elif config.intrinsic_weight is not None:
            self.weight = config.intrinsic_weight
        else:
            self.weight = self.task.intrinsic_weight
        self._train_fields = _train_config_fields()

    def _make_llm(self, resuming: bool, prompt_only_replay: bool):
        from lesr_torchrl.llm import make_llm

        transcript = self.run_dir / "llm_transcript.jsonl"
        spec = self.config.llm or "offline"
        if spec == "offline" and self.config.method == "eureka":
            return _offline_reward_writer(
                transcript, resuming, self.config.llm_options, prompt_only_replay
            )
        if prompt_only_replay and transcript.exists():
            # Another backend than the one that answered: replay on the prompts alone.
            from lesr_torchrl.llm.replay import ReplayThenLive

            live = make_llm(spec, transcript=transcript, **self.config.llm_options)
            return ReplayThenLive(transcript, live, prompt_only=True)
        # resume=True: requests the transcript holds are answered from it, only
        # new ones reach the backend (which appends them to the same file).
        return make_llm(spec, transcript=transcript, resume=resuming, **self.config.llm_options)

    # ------------------------------------------------------------------ the loop

    def run(self) -> None:
        view = _ProgressView(self.hook)
        with view:
            history: list[dict[str, Any]] = []
            everything: list[dict[str, Any]] = []
            for it in range(self.I):
                prompt = self._prompt(it, history, everything)
                view.stage(f"iteration {it + 1}/{self.I}: asking the LLM for {self.K} answers")
                slots = self._propose(it, prompt, everything)
                view.stage(
                    f"iteration {it + 1}/{self.I}: training {self._n_valid(slots)} candidates"
                )
                candidates = self._train_iteration(it, slots, view)
                everything.extend(candidates)
                # The last iteration's analysis would feed no prompt: not asked.
                # EUREKA has no analysis step: its feedback is the next prompt itself.
                if it < self.I - 1 and self.config.method == "lesr":
                    view.stage(f"iteration {it + 1}/{self.I}: feedback analysis")
                    suggestion = self._analysis(it, candidates)
                    codes = [
                        {k: c[k] for k in ("code", "score", "status")}
                        for c in candidates
                        if c["code"]
                    ]
                    history.append({"iteration": it, "codes": codes, "suggestion": suggestion})
            best = self._select(everything)
            view.stage("final evaluation: best pair and baseline")
            self._final(best, view)
        from lesr_torchrl.report import write_report

        try:
            write_report(self.run_dir)
        except Exception:  # the run's results are on disk; a plot must not lose them
            _log.exception("writing the report of %s failed; rerun `lesr report`", self.run_dir)

    # -------------------------------------------------------------------- prompts

    def _prompt(self, it: int, history: list[dict], everything: list[dict[str, Any]]) -> str:
        from lesr_torchrl import prompts

        if self.config.method == "lesr":
            if it == 0:
                return prompts.initial_prompt(self.task)
            return prompts.next_iteration_prompt(self.task, history)
        from lesr_torchrl import eureka

        if it == 0:
            return eureka.eureka_initial_prompt(self.task)
        # EUREKA's reward reflection: the last round, plus the best reward of the
        # earlier rounds so it stays in view.
        last = [c for c in everything if c["iteration"] == it - 1]
        earlier = [c for c in everything if c["iteration"] < it - 1 and c["status"] == "ok"]
        if earlier:
            best = max(earlier, key=lambda c: _finite_or(c["score"], -math.inf))
            last = [*last, best]
        text = eureka.eureka_feedback_prompt(self.task, last)
        _write_text(
            self.run_dir / f"iter_{it - 1}" / "feedback.md",
            f"# Iteration {it - 1}: reward reflection (the prompt of iteration {it})\n\n{text}\n",
        )
        return text

    def _analysis(self, it: int, candidates: list[dict[str, Any]]) -> str:
        from lesr_torchrl import prompts
        from lesr_torchrl.llm.base import Request

        text = prompts.analysis_prompt(self.task, candidates, feedback=self.config.feedback)
        request = Request(
            messages=({"role": "user", "content": text},),
            meta=self._meta(it, -1, "analysis", candidates),
        )
        answer = self.llm.complete(request).text
        _write_text(
            self.run_dir / f"iter_{it}" / "feedback.md",
            f"# Iteration {it}: feedback analysis\n\n## Prompt\n\n{text}\n\n## Answer\n\n{answer}\n",
        )
        return answer

    def _meta(
        self, it: int, sample: int, kind: str, feedback: list[dict[str, Any]], error: str = ""
    ) -> dict:
        return {
            "error": error,
            "task_id": self.task.id,
            "task": self.task,
            "iteration": it,
            "sample": sample,
            "kind": kind,
            "method": self.config.method,
            "feedback": visible_feedback(feedback, self.config.feedback),
            "feedback_mode": self.config.feedback,
        }

    # ----------------------------------------------------------------- proposals

    def _propose(self, it: int, prompt: str, everything: list[dict[str, Any]]) -> list[_Slot]:
        """K answers, each checked; a rejected one is asked again with its reason."""
        from lesr_torchrl.llm.base import Request

        # What the offline proposer reads: the last iteration's candidates.
        last_round = [c for c in everything if c["iteration"] == it - 1]
        slots = [_Slot(k, [{"role": "user", "content": prompt}]) for k in range(self.K)]
        for attempt in range(1 + self.config.max_retries_per_slot):
            todo = [s for s in slots if not s.done]
            if not todo:
                break
            kind = "propose" if attempt == 0 else "retry"
            requests = [
                Request(
                    messages=tuple(dict(m) for m in s.messages),
                    meta=self._meta(
                        it, s.sample, kind, last_round, s.reasons[-1] if s.reasons else ""
                    ),
                )
                for s in todo
            ]
            completions = self.llm.complete_many(requests)
            verdicts = self._check_all([c.text for c in completions])
            for slot, completion, verdict in zip(todo, completions, verdicts, strict=True):
                slot.answers.append(completion.text)
                slot.messages.append({"role": "assistant", "content": completion.text})
                if verdict.accepted:
                    slot.verdict = verdict
                    slot.done = True
                    continue
                slot.reasons.append(verdict.reason)
                slot.messages.append(
                    {"role": "user", "content": self._retry_prompt(completion.text, verdict.reason)}
                )
        for slot in slots:
            self._write_slot(it, slot)
        return slots

    def _retry_prompt(self, answer: str, reason: str) -> str:
        from lesr_torchrl import prompts

        if self.config.method == "lesr":
            return prompts.retry_prompt(self.task, answer, reason)
        quoted = "\n".join(f"> {line}" for line in reason.strip().splitlines())
        return _EUREKA_RETRY.format(reason=quoted, total_dim=self.task.source_dim)

    def _check_all(self, answers: list[str]) -> list[Any]:
        # One after the other: each check validates in its own child process in
        # about a second, and CPython 3.11's ast.parse is not safe to run from
        # several threads at once (SystemError "AST constructor recursion depth").
        return [self._check(answer) for answer in answers]

    def _check(self, answer: str) -> Any:
        from lesr_torchrl.codegen import check_answer, check_code

        timeout = self.config.check_timeout_s
        if self.config.method == "lesr":
            return check_answer(answer, self.task, timeout_s=timeout)
        from lesr_torchrl.codegen.types import CodeRejected, Verdict
        from lesr_torchrl.eureka import eureka_answer_to_pair

        try:
            code = eureka_answer_to_pair(answer)
        except CodeRejected as err:
            return Verdict(accepted=False, stage=err.stage, reason=err.reason, answer=answer)
        return check_code(code, self.task, timeout_s=timeout)

    def _write_slot(self, it: int, slot: _Slot) -> None:
        d = self.run_dir / f"iter_{it}" / f"cand_{slot.sample}"
        parts = [f"# Iteration {it}, sample {slot.sample}\n"]
        for n, answer in enumerate(slot.answers):
            parts.append(f"\n## Answer {n + 1}\n\n{answer}\n")
            if n < len(slot.reasons):
                parts.append(f"\n### Rejected\n\n{slot.reasons[n]}\n")
        _write_text(d / "response.md", "".join(parts))
        check = {"accepted": slot.done, "attempts": len(slot.answers), "reasons": slot.reasons}
        if slot.verdict is not None:
            checked = slot.verdict.checked
            _write_text(d / "code.py", checked.code)
            check["checked"] = dataclasses.asdict(checked)
        _write_json(d / "check.json", check)

    @staticmethod
    def _n_valid(slots: list[_Slot]) -> int:
        return sum(s.done for s in slots)

    # ------------------------------------------------------------------ training

    def _train_payload(self, checked: Any, *, steps: int, seed: int, mode: str) -> dict:
        cfg = dict(self.config.train_overrides)
        cfg.update(
            steps=steps,
            seed=seed,
            algo=self.config.algo,
            mode=mode,
            intrinsic_weight=self.weight,
            lipschitz_mode=_MONITOR_MODE[self.config.feedback],
        )
        limit = training_limit_s(steps, self.config.candidate_timeout_s)
        if limit is not None:
            # The trainer stops itself at the limit and keeps its partial result;
            # the executor kills it only if that fails (see _TIMEOUT_GRACE_S).
            cfg.setdefault("time_limit_s", limit)
        cfg.setdefault("memory_limit_mb", self.config.worker_memory_mb)
        cfg = {k: v for k, v in cfg.items() if k in self._train_fields}
        return {
            "task": self.task.id,
            "task_files": list(self.config.task_files),
            "task_def": self.task.to_dict(),
            "checked": dataclasses.asdict(checked) if checked is not None else None,
            "config": cfg,
            # EUREKA's feedback: statistics of each reward component, computed in
            # the worker since they run the generated code.
            "reward_components": self.config.method == "eureka" and checked is not None,
        }

    def _search_mode(self) -> str:
        # The reward-only baseline trains on the LLM's reward alone.
        return "intrinsic_only" if self.config.method == "eureka" else self.config.mode

    def _run_jobs(self, jobs: dict[str, tuple[Path, dict]], view: _ProgressView) -> None:
        """Train every job whose result.json is missing; write each as it ends."""
        todo = [(key, d, p) for key, (d, p) in jobs.items() if not (d / "result.json").exists()]
        if not todo:
            return
        keys = [key for key, _, _ in todo]
        for key, _, payload in todo:
            _append_event(self.run_dir, {"event": "train_start", "key": key})
            view.add(key, int(payload["config"].get("steps", 0)))

        curves: dict[int, list[tuple[int, float]]] = {i: [] for i in range(len(todo))}

        def on_progress(index: int, info: dict[str, Any]) -> None:
            if "eval" in info:  # kept as the curve of a worker that dies later
                curves[index].append((int(info["eval"][0]), float(info["eval"][1])))
                return
            view.update(keys[index], info)

        kwargs = [{"payload": p} for _, _, p in todo]
        timeouts = []
        for _, _, p in todo:
            limit = p["config"].get("time_limit_s")
            timeouts.append(None if limit is None else limit + _TIMEOUT_GRACE_S)
        outcomes = self.executor.map(
            run_candidate, kwargs, on_progress=on_progress, timeouts=timeouts
        )
        for index, outcome in outcomes:
            key, d, payload = todo[index]
            result = self._as_result(outcome, payload, curves[index])
            _write_text(d / "curve.csv", _curve_csv(result))
            _write_text(d / "result.json", result.to_json() + "\n")
            _append_event(
                self.run_dir,
                {"event": "train_end", "key": key, "status": result.status, "score": result.score},
            )
            view.done(key, result)

    def _as_result(
        self, outcome: Any, payload: dict, curve: list[tuple[int, float]] | None = None
    ) -> CandidateResult:
        if isinstance(outcome, TaskFailure):
            # The worker ended without a record: keep the curve it reported.
            config = {"algo": self.config.algo, **payload["config"]}
            return outcome.to_result(self.task.id, config, curve or ())
        return CandidateResult.from_dict(outcome)

    def _train_iteration(self, it: int, slots: list[_Slot], view) -> list[dict[str, Any]]:
        jobs = {}
        for slot in slots:
            if slot.done:
                d = self.run_dir / f"iter_{it}" / f"cand_{slot.sample}"
                payload = self._train_payload(
                    slot.verdict.checked,
                    steps=self.config.n_small,
                    seed=self.config.search_seed,
                    mode=self._search_mode(),
                )
                jobs[f"iter_{it}/cand_{slot.sample}"] = (d, payload)
        self._run_jobs(jobs, view)
        return [self._candidate_record(it, slot) for slot in slots]

    def _candidate_record(self, it: int, slot: _Slot) -> dict[str, Any]:
        """What the analysis prompt and the selection read about one candidate."""
        d = self.run_dir / f"iter_{it}" / f"cand_{slot.sample}"
        record: dict[str, Any] = {
            "iteration": it,
            "sample": slot.sample,
            "code": "",
            "score": float("nan"),
            "status": "invalid",
            "error": slot.reasons[-1] if slot.reasons else "",
            "lipschitz": [],
            "lipschitz_names": [],
            "source_dim": self.task.source_dim,
            "n_features": 0,
            "spectral_norm": float("nan"),
        }
        if slot.done:
            checked = slot.verdict.checked
            result = CandidateResult.from_json((d / "result.json").read_text(encoding="utf-8"))
            record.update(
                code=checked.code,
                score=result.score,
                status=result.status,
                error=result.error,
                lipschitz=list(result.lipschitz),
                lipschitz_names=list(result.lipschitz_names),
                source_dim=result.lipschitz_source_dim or self.task.source_dim,
                n_features=checked.n_features,
                spectral_norm=result.spectral_norm,
                episode_stats=result.episode_stats,
                components=result.episode_stats.get("reward_components", {}),
            )
        elif slot.answers:
            from lesr_torchrl.codegen import extract_code

            try:
                record["code"] = extract_code(slot.answers[-1])
            except Exception:  # no code block at all: the error says so
                record["code"] = ""
        return record

    # ---------------------------------------------------------- selection, final

    def _select(self, everything: list[dict[str, Any]]) -> dict[str, Any] | None:
        ok = [c for c in everything if c["status"] == "ok" and math.isfinite(c["score"])]
        if not ok:
            _write_json(
                self.run_dir / "best" / "summary.json",
                {"found": False, "reason": "no candidate trained successfully"},
            )
            return None
        # Highest score; the earliest candidate wins a tie.
        best = max(ok, key=lambda c: (c["score"], -c["iteration"], -c["sample"]))
        d = self.run_dir / f"iter_{best['iteration']}" / f"cand_{best['sample']}"
        _write_text(self.run_dir / "best" / "code.py", best["code"])
        summary = {
            "found": True,
            "iteration": best["iteration"],
            "sample": best["sample"],
            "score": best["score"],
            "n_features": best["n_features"],
            "lipschitz": best["lipschitz"],
            "lipschitz_names": best["lipschitz_names"],
            "source_dim": best["source_dim"],
            "candidate_dir": str(d.relative_to(self.run_dir)),
        }
        _write_json(self.run_dir / "best" / "summary.json", summary)
        return best

    def _final(self, best: dict[str, Any] | None, view) -> None:
        final_dir = self.run_dir / "final"
        jobs = {}
        final_mode = "intrinsic_only" if self.config.method == "eureka" else None
        final_mode = final_mode or self.config.final_mode or self.config.mode
        checked = None
        if best is not None:
            check = _read_json(
                self.run_dir / f"iter_{best['iteration']}" / f"cand_{best['sample']}" / "check.json"
            )
            from lesr_torchrl.codegen.types import CheckedCode

            fields = {
                k: tuple(v) if isinstance(v, list) else v for k, v in check["checked"].items()
            }
            checked = CheckedCode(**fields)
        for seed in self.config.seeds:
            if checked is not None:
                payload = self._train_payload(
                    checked, steps=self.config.n_final, seed=seed, mode=final_mode
                )
                jobs[f"final/best_seed{seed}"] = (final_dir / f"best_seed{seed}", payload)
            payload = self._train_payload(
                None, steps=self.config.n_final, seed=seed, mode="baseline"
            )
            jobs[f"final/baseline_seed{seed}"] = (final_dir / f"baseline_seed{seed}", payload)
        self._run_jobs(jobs, view)
        _write_json(final_dir / "summary.json", self._final_summary(best is not None))

    def _final_summary(self, have_best: bool) -> dict[str, Any]:
        final_dir = self.run_dir / "final"

        def arm(name: str) -> dict[str, Any]:
            scores, statuses = [], []
            for seed in self.config.seeds:
                r = CandidateResult.from_json(
                    (final_dir / f"{name}_seed{seed}" / "result.json").read_text(encoding="utf-8")
                )
                scores.append(r.score)
                statuses.append(r.status)
            mean, std = _mean_std(scores)
            return {"scores": scores, "statuses": statuses, "mean": mean, "std": std}

        baseline = arm("baseline")
        ours = arm("best") if have_best else None
        metric = self.task.metric
        summary = {
            "task": self.task.id,
            "metric": metric,
            "improvement_name": "PI" if metric == "success" else "RPI",
            "seeds": list(self.config.seeds),
            "n_final": self.config.n_final,
            "algo": self.config.algo,
            "method": self.config.method,
            "baseline": baseline,
            "best": ours,
            "improvement": (
                improvement(ours["mean"], baseline["mean"], metric) if ours else float("nan")
            ),
        }
        return summary


def _mean_std(values: list[float]) -> tuple[float, float]:
    """Mean and population std (ddof=0) over the finite values; NaN when none."""
    vals = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    if not vals:
        return float("nan"), float("nan")
    mean = sum(vals) / len(vals)
    return mean, math.sqrt(sum((v - mean) ** 2 for v in vals) / len(vals))


def _offline_reward_writer(
    transcript: Path, resuming: bool, options: dict[str, Any], prompt_only: bool = False
):
    """The offline proposer for the EUREKA-style baseline: it answers with a
    ``compute_reward`` written from the task's dimension tags
    (:func:`lesr_torchrl.eureka.offline_reward_answer`), the analysis too is its own."""
    from lesr_torchrl.eureka import offline_reward_answer
    from lesr_torchrl.llm.base import Completion
    from lesr_torchrl.llm.offline import OFFLINE_MARKER, OfflineProposer
    from lesr_torchrl.llm.replay import ReplayThenLive

    class _OfflineRewardWriter(OfflineProposer):
        def _complete(self, request):
            meta = request.meta
            text = offline_reward_answer(
                self._task(request),
                sample=int(meta.get("sample", 0)),
                iteration=int(meta.get("iteration", 0)),
                feedback=meta.get("feedback") or None,
            )
            return Completion(
                text=f"{OFFLINE_MARKER}\n{text}",
                model=self.model,
                usage={"input_tokens": 0, "output_tokens": 0},
                stop_reason="end_turn",
            )

    kwargs = {k: options[k] for k in ("seed", "max_llm_tokens") if options.get(k) is not None}
    llm = _OfflineRewardWriter(transcript=transcript, **kwargs)
    if resuming and transcript.exists():
        return ReplayThenLive(transcript, llm, prompt_only=prompt_only)
    return llm


def _finite_or(value: Any, default: float) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        return default
    return value if math.isfinite(value) else default


def _train_config_fields() -> set[str]:
    from lesr_torchrl.train import TrainConfig

    return {f.name for f in dataclasses.fields(TrainConfig)}


# ------------------------------------------------------------------ progress view


class _ProgressView:
    """A rich live table on a terminal, plain log lines otherwise."""

    def __init__(self, hook: ProgressHook | None, console: Any = None) -> None:
        self.hook = hook
        self.rows: dict[str, dict[str, Any]] = {}
        self.title = ""
        self._live = None
        self._last_log = 0.0
        from rich.console import Console

        self.console = console or Console(stderr=True)
        # LESR_PLAIN_PROGRESS=1 forces the log lines on a terminal too.
        self.live_enabled = self.console.is_terminal and not os.environ.get("LESR_PLAIN_PROGRESS")

    def __enter__(self) -> _ProgressView:
        if self.live_enabled:
            from rich.live import Live

            self._live = Live(self._table(), console=self.console, refresh_per_second=2)
            self._live.__enter__()
        return self

    def __exit__(self, *exc: Any) -> None:
        if self._live is not None:
            self._live.__exit__(*exc)
            self._live = None

    def stage(self, title: str) -> None:
        self.title = title
        _log.info("%s", title)
        self._refresh()

    def add(self, key: str, total: int) -> None:
        self.rows[key] = {"steps": 0, "total": total, "score": None, "status": "queued"}
        self._refresh()

    def update(self, key: str, info: dict[str, Any]) -> None:
        row = self.rows.setdefault(key, {"steps": 0, "total": 0, "score": None, "status": ""})
        now = time.monotonic()
        if info.get("event") in ("started", "submitted"):
            row.update(status="running", t0=now, pid=info.get("pid"))
        steps = info.get("steps")
        if steps is not None:
            row["steps"] = int(steps)
            t0 = row.get("t0", now)
            row["sps"] = info.get("sps") or row["steps"] / max(now - t0, 1e-9)
        if info.get("total"):
            row["total"] = int(info["total"])
        score = info.get("score")
        if isinstance(score, int | float) and math.isfinite(score):
            row["score"] = score
        if self.hook is not None:
            self.hook(key, info)
        self._refresh()

    def done(self, key: str, result: CandidateResult) -> None:
        row = self.rows.setdefault(key, {"total": 0})
        row.update(status=result.status, score=result.score, steps=result.steps or row.get("steps"))
        _log.info(
            "%s: %s, score %.4g, %.0f s", key, result.status, result.score, result.wall_time_s
        )
        if self.hook is not None:
            self.hook(key, {"event": "finished", "status": result.status, "score": result.score})
        self._refresh()

    def _refresh(self) -> None:
        if self._live is not None:
            self._live.update(self._table())
            return
        now = time.monotonic()
        if now - self._last_log >= 30 and any(
            r.get("status") == "running" for r in self.rows.values()
        ):
            self._last_log = now
            for key, r in self.rows.items():
                if r.get("status") == "running":
                    _log.info(
                        "%s: %s/%s steps, %.0f steps/s",
                        key,
                        r.get("steps"),
                        r.get("total"),
                        r.get("sps", 0),
                    )

    def _table(self):
        from rich.table import Table

        table = Table(title=self.title, expand=False)
        for col in ("candidate", "status", "steps", "steps/s", "ETA", "last score"):
            table.add_column(col)
        for key, r in self.rows.items():
            sps = r.get("sps") or 0.0
            total, steps = r.get("total") or 0, r.get("steps") or 0
            eta = (
                f"{(total - steps) / sps:.0f} s" if sps > 0 and r.get("status") == "running" else ""
            )
            score = r.get("score")
            table.add_row(
                key,
                str(r.get("status", "")),
                f"{steps}/{total}",
                f"{sps:.0f}" if sps else "",
                eta,
                f"{score:.4g}" if isinstance(score, int | float) else "",
            )
        return table

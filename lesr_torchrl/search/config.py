"""The search's settings: :class:`SearchConfig`, its presets, the wall-clock limit
of a training, and every check made before a run directory exists.

The choices a search offers are ``Literal`` types here, each with its tuple of
values for the command line: :data:`METHODS`, :data:`CANDIDATE_MODES` (what candidates train with: the transforms' modes without
``"baseline"``, which only the final evaluation's baseline arm uses) and
:data:`EXECUTORS`. The feedback modes and the schedules are registries
(:func:`~lesr_torchrl.prompts.feedback.feedback_names`,
:func:`~lesr_torchrl.search.schedules.schedule_names`).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from lesr_torchrl import rundir
from lesr_torchrl.choices import (  # declared once, re-exported here
    CANDIDATE_MODES,
    EXECUTORS,
    FINAL_BUDGETS,
    METHODS,
    PRECISIONS,
    CandidateMode,
    ExecutorName,
    FinalBudget,
    Method,
    Precision,
)

_log = logging.getLogger(__name__)

__all__ = [
    "CANDIDATE_MODES",
    "EXECUTORS",
    "LIMIT_FACTOR",
    "LIMIT_FLOOR_S",
    "METHODS",
    "PRESETS",
    "REFERENCE_STEPS_PER_S",
    "CandidateMode",
    "ExecutorName",
    "Method",
    "SearchConfig",
    "check_llm",
    "read_run_config",
    "train_config_fields",
    "training_limit_s",
    "validate",
]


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
        algo: the RL algorithm of candidate and final training: a registered one
            (``td3``, ``sac``, ``ppo``, ``ddpg``, ``crossq``, ``redq``, or one added
            with ``register_algorithm``).
        feedback: what the analysis prompt shows: ``"lipschitz"`` (paper: LC),
            ``"return"`` (DR), ``"spectral"`` (SN), ``"none"`` (w/o LC, scores only),
            or a mode added with ``register_feedback``.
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
        final_budget: the TD3 baseline's steps per seed in the final evaluation:
            ``"same"`` (``n_final``, as the paper) or ``"equal"`` (the env steps of the
            whole search, every candidate as trained, plus ``n_final``: LESR against TD3
            at equal compute).
        schedule: how an iteration's candidates train: ``"full"`` (each its
            ``n_small`` steps, as the paper) or ``"halving"`` (successive halving: all
            train to the first rung, the best ``1/eta`` by score continue, from their
            own checkpoints, to the next rung, ..., the last rung's at ``n_small``;
            rungs at ``n_small / eta**k``).
        eta: the halving factor of ``"halving"``: ``1/eta`` of a rung's candidates
            continue (at least one), rungs ``eta`` times apart.
        rungs: the number of rungs of ``"halving"`` (1 trains every candidate fully).
        schedule_options: the options of a schedule added with
            :func:`~lesr_torchrl.search.schedules.register_schedule` (its
            ``options``); ``full`` and ``halving`` take none.
        llm: LLM spec (``anthropic``, ``offline``, ``replay:PATH``, ``openai``);
            ``None`` picks the default (anthropic when a key is set, else offline).
        llm_options: keywords for ``make_llm`` (``model``, ``base_url``,
            ``max_tokens``, ...).
        executor: ``"local"`` (worker processes), ``"ray"`` or ``"inline"``.
        max_workers: concurrent local workers (``None``: the number of cores).
        ray_address: Ray cluster address (``None``: a local Ray instance).
        num_cpus: CPUs per candidate (Ray).
        num_gpus: GPUs (fraction allowed) per candidate (Ray); ``None``: one per
            training when ``device`` is a CUDA one, else none.
        device: where each training's learner trains (``TrainConfig.device``: ``cpu``,
            ``cuda``, ``cuda:N``, ``mps``, ``auto``); the local workers of a machine share
            its GPU, each Ray task gets ``num_gpus`` of its own. Checked on this machine
            before anything is written, unless the trainings run on a Ray cluster.
        precision: the trainings' ``TrainConfig.precision`` (``fp32``, ``bf16-mixed``).
        max_retries_per_slot: follow-up messages an invalid answer gets before its
            slot is recorded as invalid (so at most ``1 + max_retries_per_slot``
            requests per slot).
        candidate_timeout_s: wall-clock limit of one training; ``None`` derives it
            from the budget (:func:`training_limit_s`: 5x the time at 130 steps/s, at
            least 600 s); 0 or ``inf``: none. The trainer stops itself there with its
            partial result (status ``timeout``).
        heartbeat_timeout_s: a worker (local, or a Ray task once it started) that
            reports no progress for this long is killed and its candidate recorded as
            hung (status ``timeout``).
        candidate_retries: times a training whose worker was killed from outside
            (SIGKILL, SIGTERM: the OS's out-of-memory killer, a preemption; a lost Ray
            node) is trained again from its last checkpoint before it is recorded
            ``failed``; a failure of its own (its exception, a crash, a timeout, a
            memory or heartbeat kill, ``invalid``) is not retried.
        checkpoint_dir: where the trainings' checkpoints go: a local directory or a
            URI ``fsspec`` opens (``s3://bucket/ckpt``, ``gs://...``), under
            ``<checkpoint_dir>/<run name>/<candidate>/``; reachable from every worker,
            so the race and the retries work on a Ray cluster without a shared disk.
            ``None``: in each candidate's directory of the run.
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
    method: Method = "lesr"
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
    mode: CandidateMode = "lesr"
    final_mode: CandidateMode | None = None
    final_budget: FinalBudget = "same"
    schedule: str = "full"
    eta: int = 2
    rungs: int = 3
    schedule_options: dict[str, Any] = field(default_factory=dict)
    llm: str | None = None
    llm_options: dict[str, Any] = field(default_factory=dict)
    executor: ExecutorName = "local"
    max_workers: int | None = None
    ray_address: str | None = None
    num_cpus: float = 1.0
    num_gpus: float | None = None
    device: str = "cpu"
    precision: Precision = "fp32"
    max_retries_per_slot: int = 2
    candidate_timeout_s: float | None = None
    heartbeat_timeout_s: float = 300.0
    candidate_retries: int = 2
    checkpoint_dir: str | None = None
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
        from lesr_torchrl.algorithms import algorithm_names
        from lesr_torchrl.prompts.feedback import feedback_names
        from lesr_torchrl.search.schedules import make_schedule, schedule_names

        for name, value, allowed in (
            ("algo", self.algo, algorithm_names()),
            ("method", self.method, METHODS),
            ("feedback", self.feedback, feedback_names()),
            ("mode", self.mode, CANDIDATE_MODES),
            ("executor", self.executor, EXECUTORS),
            ("final_budget", self.final_budget, FINAL_BUDGETS),
            ("schedule", self.schedule, schedule_names()),
        ):
            if value not in allowed:
                raise ValueError(f"{name}={value!r} is not one of {', '.join(allowed)}")
        if self.final_mode is not None and self.final_mode not in CANDIDATE_MODES:
            raise ValueError(
                f"final_mode={self.final_mode!r} is not one of {', '.join(CANDIDATE_MODES)}"
            )
        if self.samples < 1 or self.iterations < 1 or not self.seeds:
            raise ValueError("samples and iterations must be >= 1 and seeds non-empty")
        if self.n_small < 1 or self.n_final < 1:
            raise ValueError("n_small and n_final must be >= 1 training steps")
        for name in ("heartbeat_timeout_s", "worker_memory_mb", "check_timeout_s"):
            value = getattr(self, name)
            if not isinstance(value, int | float) or not value > 0:
                raise ValueError(f"{name} must be a number > 0, got {value!r}")
        for name, low in (("eta", 2), ("rungs", 1)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ValueError(
                    f"{name} (--{name}) must be a whole number >= {low}, got {value!r}"
                )
        if not isinstance(self.schedule_options, dict):
            raise ValueError(f"schedule_options must be a dict, got {self.schedule_options!r}")
        make_schedule(self).check()  # ValueError: e.g. halving's rungs too fine
        if self.max_retries_per_slot < 0:
            raise ValueError("max_retries_per_slot must be >= 0")
        retries = self.candidate_retries
        if isinstance(retries, bool) or not isinstance(retries, int) or retries < 0:
            raise ValueError(
                f"candidate_retries (--candidate-retries) must be a whole number >= 0, "
                f"got {retries!r}"
            )
        if self.checkpoint_dir is not None:
            from lesr_torchrl.checkpoint import check_location

            check_location(self.checkpoint_dir)
        if self.max_workers is not None and self.max_workers < 1:
            raise ValueError("max_workers (--workers) must be >= 1")
        from lesr_torchrl.algorithms import get_algorithm
        from lesr_torchrl.devices import device_problem

        if device_problem(self.device):
            raise ValueError(f"device (--device) {self.device!r}: {device_problem(self.device)}")
        if self.precision not in PRECISIONS:
            raise ValueError(
                f"precision (--precision) {self.precision!r}: must be one of "
                f"{', '.join(PRECISIONS)}"
            )
        if self.precision not in get_algorithm(self.algo).precisions:
            raise ValueError(
                f"precision (--precision) {self.precision!r}: algo {self.algo!r} trains in "
                f"{' or '.join(get_algorithm(self.algo).precisions)} only"
            )
        if self.num_gpus is not None and not (
            isinstance(self.num_gpus, int | float) and self.num_gpus >= 0
        ):
            raise ValueError(f"num_gpus must be a number >= 0, got {self.num_gpus!r}")

    def gpus_per_training(self) -> float:
        """GPUs a Ray task of a training reserves (``num_gpus``; ``None``: one for a
        CUDA ``device``, else none).

        Examples:
            >>> SearchConfig(task="Hopper-v5", device="cuda").gpus_per_training()
            1.0
        """
        if self.num_gpus is not None:
            return float(self.num_gpus)
        return 1.0 if self.device.startswith("cuda") else 0.0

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


# The training budgets of the presets. "smoke" runs the whole loop at the smallest
# budget that still trains (CI); "quick" is a real but small search on Swimmer-v5 in at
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
    path = Path(run_dir) / rundir.CONFIG
    if not path.is_file():
        raise FileNotFoundError(
            f"{run_dir} holds no run (no config.json); start one with `lesr run`"
        )
    try:
        data = rundir.read_json(path)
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


def validate(config: SearchConfig) -> None:
    """Everything checkable before a request is sent or a file written."""
    from lesr_torchrl.tasks import get_task, load_task_file
    from lesr_torchrl.train import TrainConfig

    for path in config.task_files:
        load_task_file(path, overwrite=True)
    task = get_task(config.task)  # KeyError listing the known ids
    fields = train_config_fields()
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
        train_config = TrainConfig(**config.train_overrides)
    except ValueError as err:
        raise ValueError(str(err).replace("TrainConfig.", "--train-set ")) from None
    from lesr_torchrl.search.schedules import make_schedule

    resolved = dataclasses.replace(train_config, algo=config.algo).resolved(task)
    for warning in make_schedule(config).warnings(resolved.random_steps or 0):
        _log.warning("%s", warning)
    if config.executor == "ray":
        import importlib.util

        if importlib.util.find_spec("ray") is None:
            raise ValueError(
                "--executor ray needs the ray package: pip install 'lesr-torchrl[ray]'"
            )


def check_llm(config: SearchConfig) -> None:
    """Build the configured LLM backend once, without a transcript, so that a missing
    key, SDK or replay file is reported before the run directory exists."""
    from lesr_torchrl.llm import make_llm

    spec = config.llm or "offline"
    if spec == "offline":
        return
    options = {k: v for k, v in config.llm_options.items() if k != "resume"}
    make_llm(spec, transcript=None, **options)


def train_config_fields() -> set[str]:
    from lesr_torchrl.train import TrainConfig

    return {f.name for f in dataclasses.fields(TrainConfig)}

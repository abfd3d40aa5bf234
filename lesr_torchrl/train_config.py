"""Every hyperparameter of a training run, validated at construction: :class:`TrainConfig`.

Light (no torch at import), so that the CLI can build its flags from it and a search
can validate a config before anything trains.

Examples:
    >>> TrainConfig(steps=0)
    Traceback (most recent call last):
    ...
    ValueError: TrainConfig.steps=0: must be >= 1
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from lesr_torchrl.algorithms import get_algorithm
from lesr_torchrl.choices import (
    LIPSCHITZ_MODES,
    LOGGERS,
    LOSSES,
    MODES,
    PRECISIONS,
    LipschitzMode,
    LoggerName,
    LossImpl,
    Mode,
    Precision,
)
from lesr_torchrl.tasks.base import Task

__all__ = ["TrainConfig"]


@dataclass
class TrainConfig:
    """Every hyperparameter of a training run, with where its default comes from.

    ``None`` means "the algorithm's reference default" (its registry entry, see
    :mod:`lesr_torchrl.algorithms`). The references: "Fujimoto" is sfujim/TD3 (the TD3
    authors' code, the paper's TD3); "DRL-code-pytorch" is Lizhi-sjtu/DRL-code-pytorch,
    whose SAC and PPO the paper's transfer experiment follows. The fields of one
    algorithm (TD3's ``policy_noise``..., PPO's ``ppo_minibatch``...) are read by that
    algorithm's options; any other algorithm's options go in ``algo_options``.

    Args:
        algo: a registered algorithm: ``"td3"`` (the paper's), ``"sac"``, ``"ppo"``
            (the paper's transfer runs), ``"ddpg"``, ``"crossq"``, ``"redq"``, or one
            registered with :func:`~lesr_torchrl.algorithms.register_algorithm`.
        steps: env steps of training (Fujimoto ``max_timesteps`` 1e6; paper N = 1e6).
        seed: seeds torch, numpy, the env (and ``seed + eval_seed_offset`` the eval env).
        mode: the LESR chain's mode (``lesr``, ``no_intrinsic``, ``no_state``, ...);
            forced to ``"baseline"`` when no code is given.
        intrinsic_weight: ``w`` of ``r + w * r_i``; ``None``: the task's (paper: 0.02
            MuJoCo, 0.2 robotics).
        random_steps: uniform-random steps before learning (Fujimoto
            ``start_timesteps`` 25e3; DRL-code-pytorch SAC ``random_steps`` 25e3; PPO: 0).
        batch_size: TD3/SAC minibatch (Fujimoto 256, DRL-code-pytorch SAC 256); PPO: transitions
            per policy update (DRL-code-pytorch PPO ``batch_size`` 2048).
        buffer_size: replay capacity (Fujimoto ``ReplayBuffer`` ``max_size`` 1e6).
        hidden: hidden layer sizes (TD3/SAC 256-256; PPO 64-64).
        lr: Adam learning rate of every network (Fujimoto 3e-4; DRL-code-pytorch SAC/PPO 3e-4).
        gamma: discount (Fujimoto ``discount`` 0.99; DRL-code-pytorch 0.99).
        tau: Polyak coefficient of the targets (Fujimoto 0.005; DRL-code-pytorch SAC 0.005).
        policy_noise: TD3 target smoothing noise std (Fujimoto 0.2, times max_action).
        noise_clip: TD3 target noise clip (Fujimoto 0.5, times max_action).
        expl_noise: TD3 exploration noise std (Fujimoto 0.1, times max_action).
        policy_delay: TD3 critic updates per actor update (Fujimoto ``policy_freq`` 2).
        loss: TD3 loss implementation: ``"fast"`` (:class:`FastTD3Loss`, tested equal
            to the stock module) or ``"stock"`` (torchrl's ``TD3Loss`` unchanged).
        frames_per_batch: env steps per collector batch for TD3/SAC; each batch is
            followed by as many updates as it has steps, so the update ratio stays
            Fujimoto's one update per env step while the acting policy lags the
            learner by at most ``frames_per_batch - 1`` updates. 1 is Fujimoto's loop
            exactly; 50 (our default) amortises the collector's per-batch cost
            (benchmarks/td3_throughput.py measures both).
        fused: the env's chain: ``True`` the fused one-pass chain on the base env's lean
            step (tested equal to the stock pieces), ``False`` torchrl's stock
            ``GymWrapper``, ``TransformedEnv`` and transforms (``CatTensors``,
            ``RewardSum``); ``None``: fused on the tested torchrl / tensordict versions.
        ppo_minibatch: PPO minibatch (DRL-code-pytorch ``mini_batch_size`` 64).
        ppo_epochs: PPO epochs per batch (DRL-code-pytorch ``K_epochs`` 10).
        gae_lambda: PPO GAE lambda (DRL-code-pytorch ``lamda`` 0.95).
        clip_epsilon: PPO ratio clip (DRL-code-pytorch ``epsilon`` 0.2).
        entropy_coef: PPO entropy bonus (DRL-code-pytorch ``entropy_coef`` 0.01).
        max_grad_norm: PPO gradient clipping (DRL-code-pytorch ``use_grad_clip``: 0.5).
        lr_decay: PPO linear learning-rate decay to 0 (DRL-code-pytorch ``use_lr_decay``).
        eval_every: env steps between evaluations (Fujimoto ``eval_freq`` 5e3).
        eval_episodes: episodes per evaluation; ``None``: 10 (Fujimoto
            ``eval_episodes``) for return tasks, 50 for success-rate tasks.
        eval_seed_offset: the eval env's seed is ``seed + eval_seed_offset``
            (Fujimoto ``eval_env.seed(seed + 100)``).
        score_last: the score is the mean of the last ``score_last`` evaluations
            (our choice: 5, i.e. the last 25k steps at the default ``eval_every``).
        checkpoint_every: env steps between two checkpoints of a training given a
            checkpoint file (``lesr train``, the search): the run's whole state (learner,
            replay buffer, generators, monitor, curve), written atomically over the last
            one, so a killed run continues from there (``lesr train --resume``). ``None``:
            every 50,000 steps for runs of 200,000 steps or more (a write of about 0.5 s
            per ~6 min of training here), none for shorter ones; ``0``: none.
        time_limit_s: wall-clock limit of the run; past it the run stops with status
            ``"timeout"`` and its partial result. ``None``: no limit.
        call_limit_s: per-call time limit of ``revise_state`` / ``intrinsic_reward``; a
            call past it stops the run with status ``"timeout"`` naming the function and
            the state. ``None``: max(1 s, 1000x the checker's slowest call); ``inf``: none.
        memory_limit_mb: resident-memory limit of the training process in MiB; past it
            the run stops with status ``"failed"`` (error ``memory: ...``) and its partial
            result. ``None``: no limit (the search and ``lesr train`` set one per worker).
        max_bad_fraction: the share of states on which a candidate function's output may
            need a replacement (a non-finite value set to 0, a reward beyond the checker's
            bound of 100 clamped to it) before the run stops with status ``"invalid"``;
            judged once the function has seen 1000 states. Every replacement is counted
            in the result's ``nonfinite_counts``.
        num_threads: torch threads (1: one worker per core).
        device: where the learner trains: its networks, losses, target networks,
            optimizers and the replay buffer's storage (``cpu``, ``cuda``, ``cuda:N``,
            ``mps``; ``auto``: an accelerator when present, else the CPU). The env and
            the candidate functions run on the CPU; the policy acts there from a copy
            of the learner's weights, refreshed once per collector batch (and before
            each evaluation). A device the machine lacks is refused when training starts.
        precision: ``fp32``, or ``bf16-mixed``: the networks' matmuls in bfloat16 under
            ``torch.autocast``, master weights, optimizer state, the TD target and the
            losses' reductions in float32 (TD3's fast loss; refused on a device without
            native bfloat16, such as a CPU without AVX512-BF16 or AMX).
        lipschitz_mode: the monitor's mode (``"reward"``, ``"return"`` or ``"spectral"``).
        log_dir: where torchrl's logger writes the curves; ``None``: no logger.
        logger: ``"csv"`` (default), ``"tensorboard"`` or ``"wandb"`` (their packages
            must be installed), ``"none"``.
        log_every: env steps between training-scalar log lines.
        raise_errors: re-raise unexpected exceptions instead of returning status
            ``"failed"`` (for debugging; a candidate's own failure never raises).
        algo_options: options of ``algo`` by name (e.g. ``utd_ratio`` for ``redq``),
            over the fields of the same names and the algorithm's defaults; an unknown
            name or a value of the wrong type is refused naming the accepted ones.

    Examples:
        >>> from lesr_torchrl.tasks import get_task
        >>> cfg = TrainConfig(algo="sac", steps=50_000).resolved(get_task("FetchPush"))
        >>> cfg.batch_size, cfg.random_steps, cfg.eval_episodes, cfg.intrinsic_weight
        (256, 25000, 50, 0.2)
    """

    algo: str = "td3"
    steps: int = 1_000_000
    seed: int = 0
    mode: Mode = "lesr"
    intrinsic_weight: float | None = None
    random_steps: int | None = None
    batch_size: int | None = None
    buffer_size: int = 1_000_000
    hidden: tuple[int, ...] | None = None
    lr: float | None = None
    gamma: float = 0.99
    tau: float = 0.005
    policy_noise: float = 0.2
    noise_clip: float = 0.5
    expl_noise: float = 0.1
    policy_delay: int = 2
    loss: LossImpl = "fast"
    frames_per_batch: int = 50
    fused: bool | None = None
    ppo_minibatch: int = 64
    ppo_epochs: int = 10
    gae_lambda: float = 0.95
    clip_epsilon: float = 0.2
    entropy_coef: float = 0.01
    max_grad_norm: float = 0.5
    lr_decay: bool = True
    eval_every: int = 5_000
    eval_episodes: int | None = None
    eval_seed_offset: int = 100
    score_last: int = 5
    checkpoint_every: int | None = None
    time_limit_s: float | None = None
    call_limit_s: float | None = None
    memory_limit_mb: float | None = None
    max_bad_fraction: float = 0.01
    num_threads: int = 1
    device: str = "cpu"
    precision: Precision = "fp32"
    lipschitz_mode: LipschitzMode = "reward"
    log_dir: str | None = None
    logger: LoggerName = "csv"
    log_every: int = 1_000
    raise_errors: bool = False
    algo_options: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if isinstance(self.hidden, list):
            self.hidden = tuple(self.hidden)
        for f in dataclasses.fields(self):
            problem = _field_problem(f.name, getattr(self, f.name))
            if problem:
                raise ValueError(f"TrainConfig.{f.name}={getattr(self, f.name)!r}: {problem}")
        alg = get_algorithm(self.algo)
        try:
            alg.check_options(self.algo_options)
        except ValueError as err:
            raise ValueError(f"TrainConfig.algo_options: {err}") from None
        if self.precision not in alg.precisions:
            raise ValueError(
                f"TrainConfig.precision={self.precision!r}: algo {self.algo!r} trains in "
                f"{' or '.join(alg.precisions)} only"
            )
        loss = self.algo_options.get("loss", self.loss)
        if self.precision != "fp32" and loss != "fast":
            raise ValueError(
                f"TrainConfig.precision={self.precision!r}: needs loss='fast' (its reductions "
                "and TD target are kept in float32; the stock module's are not)"
            )

    def resolved(self, task: Task) -> TrainConfig:
        """A copy with every ``None`` default filled in for ``task`` and ``algo``."""
        d = get_algorithm(self.algo)
        return dataclasses.replace(
            self,
            random_steps=d.random_steps if self.random_steps is None else self.random_steps,
            batch_size=d.batch_size if self.batch_size is None else self.batch_size,
            hidden=tuple(d.hidden if self.hidden is None else self.hidden),
            lr=d.lr if self.lr is None else self.lr,
            intrinsic_weight=(
                task.intrinsic_weight if self.intrinsic_weight is None else self.intrinsic_weight
            ),
            eval_episodes=(
                (50 if task.metric == "success" else 10)
                if self.eval_episodes is None
                else self.eval_episodes
            ),
            checkpoint_every=(
                auto_checkpoint_every(self.steps)
                if self.checkpoint_every is None
                else self.checkpoint_every
            ),
        )


# The automatic checkpoint period, and the run length from which it applies.
CHECKPOINT_EVERY = 50_000
CHECKPOINT_FROM_STEPS = 200_000


def auto_checkpoint_every(steps: int) -> int:
    """``checkpoint_every=None`` for a run of ``steps``: 50,000 from 200,000 steps on,
    else 0 (none).

    Examples:
        >>> auto_checkpoint_every(800_000), auto_checkpoint_every(10_000)
        (50000, 0)
    """
    return CHECKPOINT_EVERY if steps >= CHECKPOINT_FROM_STEPS else 0


# What each field accepts: (kind, lowest value or allowed choices); "int?" etc. also
# take None. Checked at construction, so a typo'd value fails before any training.
_FIELD_RULES: dict[str, tuple[str, Any]] = {
    "algo": ("algo", None),
    "steps": ("int", 1),
    "seed": ("int", 0),
    "mode": ("choice", MODES),
    "intrinsic_weight": ("float?", None),
    "random_steps": ("int?", 0),
    "batch_size": ("int?", 1),
    "buffer_size": ("int", 1),
    "hidden": ("ints?", 1),
    "lr": ("float?", 0.0),
    "gamma": ("float", 0.0),
    "tau": ("float", 0.0),
    "policy_noise": ("float", 0.0),
    "noise_clip": ("float", 0.0),
    "expl_noise": ("float", 0.0),
    "policy_delay": ("int", 1),
    "loss": ("choice", LOSSES),
    "frames_per_batch": ("int", 1),
    "fused": ("bool?", None),
    "ppo_minibatch": ("int", 1),
    "ppo_epochs": ("int", 1),
    "gae_lambda": ("float", 0.0),
    "clip_epsilon": ("float", 0.0),
    "entropy_coef": ("float", 0.0),
    "max_grad_norm": ("float", 0.0),
    "lr_decay": ("bool", None),
    "eval_every": ("int", 0),
    "eval_episodes": ("int?", 1),
    "eval_seed_offset": ("int", 0),
    "score_last": ("int", 1),
    "checkpoint_every": ("int?", 0),
    "time_limit_s": ("float?", 0.0),
    "call_limit_s": ("float?", 0.0),
    "memory_limit_mb": ("float?", 1.0),
    "max_bad_fraction": ("float", 0.0),
    "num_threads": ("int", 1),
    "device": ("device", None),
    "precision": ("choice", PRECISIONS),
    "lipschitz_mode": ("choice", LIPSCHITZ_MODES),
    "log_dir": ("str?", None),
    "logger": ("choice", LOGGERS),
    "log_every": ("int", 1),
    "raise_errors": ("bool", None),
    "algo_options": ("dict", None),
}


def _field_problem(name: str, value: Any) -> str:
    """Why ``value`` is not a valid ``TrainConfig.<name>`` ("" when it is)."""
    kind, rule = _FIELD_RULES.get(name, ("any", None))
    if kind.endswith("?"):
        if value is None:
            return ""
        kind = kind[:-1]
    if kind == "algo":  # the registry's names, plug-ins included
        from lesr_torchrl.algorithms import algorithm_names

        names = algorithm_names()
        return "" if value in names else f"must be one of {', '.join(names)}"
    if kind == "device":  # its spelling; the hardware is checked when training starts
        from lesr_torchrl.devices import device_problem

        return device_problem(value)
    if kind == "dict":
        ok = isinstance(value, dict) and all(isinstance(k, str) for k in value)
        return "" if ok else "must be a mapping of option names to values"
    if kind == "choice":
        return "" if value in rule else f"must be one of {', '.join(rule)}"
    if kind == "bool":
        return "" if isinstance(value, bool) else "must be true or false"
    if kind == "str":
        return "" if isinstance(value, str) else "must be a string"
    if kind == "ints":
        ok = isinstance(value, tuple) and value and all(_is_int(v) and v >= rule for v in value)
        return "" if ok else "must be a list of positive layer sizes, e.g. [256, 256]"
    if kind == "int":
        if not _is_int(value):
            return "must be an integer"
    elif kind == "float":
        if not (_is_int(value) or isinstance(value, float)) or value != value:
            return "must be a number"
    else:
        return ""
    return "" if rule is None or value >= rule else f"must be >= {rule}"


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)

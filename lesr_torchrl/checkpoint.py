"""A training's state between two processes: the file :func:`lesr_torchrl.train.train`
writes when it stops at ``stop_at`` and reads back to continue the same training.

A checkpoint holds plain values only (tensors, numbers, strings, lists, dicts): the
learner's networks and optimizers, the replay buffer, the random generators, the
Lipschitz monitor and the run's bookkeeping. It is written whole or not at all
(:func:`lesr_torchrl.rundir.write_with`) and read with ``torch.load(...,
weights_only=True)``, so reading one cannot run code. A low module: it imports
nothing of the trainer or the search.

Examples:
    >>> import tempfile, torch
    >>> from pathlib import Path
    >>> path = Path(tempfile.mkdtemp()) / "checkpoint.pt"
    >>> _ = save_checkpoint(path, {"frames": 5, "w": torch.ones(2)})
    >>> state = load_checkpoint(path)
    >>> state["frames"], state["w"].tolist(), state["format"]
    (5, [1.0, 1.0], 1)
"""

from __future__ import annotations

import hashlib
import io
import os
import random
from pathlib import Path
from typing import Any

__all__ = [
    "FORMAT",
    "identity",
    "load_checkpoint",
    "load_for",
    "rng_state",
    "save_checkpoint",
    "set_rng_state",
]

FORMAT = 1

# TrainConfig fields a continued training may change: limits and logging, not training.
PER_PROCESS = frozenset(
    {"time_limit_s", "memory_limit_mb", "call_limit_s", "num_threads", "raise_errors"}
    | {"log_dir", "logger", "log_every"}
)


def identity(task_id: str, code: str, config: dict[str, Any]) -> dict[str, Any]:
    """What a checkpoint must match to be continued: the task, the pair's code (by
    hash) and the training's configuration (less :data:`PER_PROCESS`)."""
    return {
        "task": task_id,
        "code_sha256": hashlib.sha256(code.encode()).hexdigest(),
        "config": {k: _plain(v) for k, v in config.items() if k not in PER_PROCESS},
    }


def load_for(path: str | os.PathLike[str], mine: dict[str, Any]) -> dict[str, Any]:
    """:func:`load_checkpoint`, checked to be of the training ``mine``
    (:func:`identity`).

    Raises:
        ValueError: unreadable, or of another task, pair or configuration (named).
    """
    state = load_checkpoint(path)
    theirs = state.get("identity") or {}
    for key, what in (("task", "task"), ("code_sha256", "pair of functions")):
        if theirs.get(key) != mine[key]:
            raise ValueError(f"checkpoint {path} is of another {what}; not continued")
    saved = theirs.get("config") or {}
    diff = sorted(
        k for k in set(mine["config"]) | set(saved) if mine["config"].get(k) != saved.get(k)
    )
    if diff:
        raise ValueError(
            f"checkpoint {path} was trained with other settings ({', '.join(diff)}); not continued"
        )
    return state


def _plain(value: Any) -> Any:
    return list(value) if isinstance(value, tuple) else value


def save_checkpoint(path: str | os.PathLike[str], state: dict[str, Any]) -> Path:
    """Write ``state`` (plain values and tensors) to ``path`` atomically."""
    import torch

    from lesr_torchrl.rundir import write_with

    return write_with(path, lambda f: torch.save({**state, "format": FORMAT}, f))


def load_checkpoint(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The state :func:`save_checkpoint` wrote.

    Raises:
        FileNotFoundError: no file at ``path``.
        ValueError: the file is not a checkpoint of this format (truncated, another
            program's, or one holding objects other than plain values).
    """
    import torch

    data = Path(path).read_bytes()
    try:
        state = torch.load(io.BytesIO(data), weights_only=True)
    except Exception as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise ValueError(f"{path} is not a readable training checkpoint ({first})") from None
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise ValueError(
            f"{path} is not a training checkpoint of format {FORMAT} "
            f"(found {state.get('format') if isinstance(state, dict) else type(state).__name__!r})"
        )
    return state


def rng_state() -> dict[str, Any]:
    """The torch, numpy and ``random`` global generators' states, as plain values."""
    import numpy as np
    import torch

    name, keys, pos, has_gauss, cached = np.random.get_state()
    return {
        "torch": torch.get_rng_state(),
        "numpy": [name, torch.from_numpy(keys.astype(np.int64)), pos, has_gauss, cached],
        "random": random.getstate(),
    }


def set_rng_state(state: dict[str, Any]) -> None:
    """Restore what :func:`rng_state` returned."""
    import numpy as np
    import torch

    torch.set_rng_state(state["torch"])
    name, keys, pos, has_gauss, cached = state["numpy"]
    np.random.set_state((name, keys.numpy().astype(np.uint32), pos, has_gauss, cached))
    version, internal, gauss = state["random"]
    random.setstate((version, tuple(internal), gauss))

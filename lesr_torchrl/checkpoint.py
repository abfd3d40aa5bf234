"""A training's state between two processes: the file :func:`lesr_torchrl.train.train`
writes when it stops at ``stop_at`` and reads back to continue the same training.

A checkpoint holds plain values only (tensors, numbers, strings, lists, dicts): the
learner's networks and optimizers, the replay buffer (its filled rows only:
:func:`buffer_state`), the random generators, the Lipschitz monitor and the run's
bookkeeping. It is written whole or not at all (:func:`lesr_torchrl.rundir.write_with`,
streamed by ``torch.save`` with no copy in memory) and read with ``torch.load(...,
weights_only=True)``, so reading one cannot run code.

Where: a local path, or a URI of any filesystem ``fsspec`` opens (``s3://``,
``gs://``, ``file://``, ...; the package for the scheme installed), so the workers of
a cluster without a shared disk continue each other's trainings
(:func:`checkpoint_uri`). A low module: it imports nothing of the trainer or the search.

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
import os
import random
import threading
from pathlib import Path
from typing import Any

__all__ = [
    "FORMAT",
    "Preempted",
    "buffer_state",
    "check_location",
    "checkpoint_exists",
    "checkpoint_uri",
    "identity",
    "load_buffer_state",
    "load_checkpoint",
    "load_for",
    "remove_checkpoint",
    "rng_state",
    "save_checkpoint",
    "set_rng_state",
    "stop_on_sigterm",
    "stoppable",
    "stop_requested",
]

FORMAT = 1


class Preempted(BaseException):  # noqa: N818 (a signal, like KeyboardInterrupt)
    """A training stopped at a batch end because its process was asked to stop
    (SIGTERM: a preemption's notice), with its state written to its checkpoint."""

    def __init__(self, step: int, saved: bool):
        super().__init__(f"stopped at step {step} on request (SIGTERM)")
        self.step, self.saved = step, saved


_STOP = threading.Event()  # asked to stop
_STOPPABLE = threading.Event()  # a training with a checkpoint file is running


def stop_requested() -> bool:
    """The process was asked to stop (:func:`stop_on_sigterm`): a training checks this at
    every batch end, writes its checkpoint and raises :class:`Preempted`."""
    return _STOP.is_set()


def stoppable(running: bool) -> None:
    """A training with a checkpoint file starts (``True``) or ends (``False``) here: while
    one runs, SIGTERM waits for its next batch end."""
    (_STOPPABLE.set if running else _STOPPABLE.clear)()


def stop_on_sigterm() -> None:
    """Make SIGTERM a request to stop at the next batch end with a checkpoint while a
    training with a checkpoint file runs (:func:`stoppable`); otherwise the process ends
    by it at once (a worker process; main thread only)."""
    import signal

    def on_sigterm(signum, frame) -> None:
        # a second SIGTERM (the driver's, after a shutdown's) waits as the first does
        if _STOPPABLE.is_set():
            _STOP.set()
            return
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        os.kill(os.getpid(), signal.SIGTERM)

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, on_sigterm)


# TrainConfig fields a continued training may change: limits and logging, not training.
PER_PROCESS = frozenset(
    {"time_limit_s", "memory_limit_mb", "call_limit_s", "num_threads", "raise_errors"}
    | {"log_dir", "logger", "log_every", "checkpoint_every", "device"}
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


def _remote(uri: str | os.PathLike[str]) -> tuple[Any, str] | None:
    """``(filesystem, path)`` of a URI (``scheme://...``); ``None`` for a local path."""
    text = os.fspath(uri)
    if "://" not in text:
        return None
    import fsspec

    try:
        return fsspec.core.url_to_fs(text)
    except (ImportError, ValueError) as err:  # no package for the scheme, or a bad URI
        raise ValueError(f"checkpoint location {text}: {err}") from None


def check_location(directory: str | os.PathLike[str]) -> None:
    """Refuse, in one line, a checkpoint location no filesystem opens.

    Raises:
        ValueError: an empty location, or a URI of an unknown scheme (or one whose
            package is not installed), named.

    Examples:
        >>> check_location("memory://ckpt")
        >>> check_location("nosuch://bucket")
        Traceback (most recent call last):
        ...
        ValueError: checkpoint location nosuch://bucket: Protocol not known: nosuch
    """
    if not os.fspath(directory).strip():
        raise ValueError("checkpoint location '': give a directory or a URI")
    _remote(directory)


def checkpoint_uri(directory: str | os.PathLike[str], *parts: str) -> str:
    """``directory / parts...`` for a local directory or a URI (``s3://bucket/runs``).

    Examples:
        >>> checkpoint_uri("s3://bucket/ckpt", "run", "iter_0", "cand_1.pt")
        's3://bucket/ckpt/run/iter_0/cand_1.pt'
        >>> checkpoint_uri("/tmp/ckpt", "run", "c.pt")
        '/tmp/ckpt/run/c.pt'
    """
    text = os.fspath(directory)
    if "://" in text:  # a URI: joined as text (no filesystem needed for that)
        return "/".join([text.rstrip("/"), *parts])
    return str(Path(text).joinpath(*parts))


def checkpoint_exists(uri: str | os.PathLike[str]) -> bool:
    """There is a checkpoint at ``uri`` (a local path or a URI)."""
    remote = _remote(uri)
    if remote is None:
        return Path(uri).exists()
    fs, path = remote
    return bool(fs.exists(path))


def remove_checkpoint(uri: str | os.PathLike[str]) -> None:
    """Delete the checkpoint at ``uri``; nothing there is fine."""
    remote = _remote(uri)
    if remote is None:
        Path(uri).unlink(missing_ok=True)
        return
    fs, path = remote
    if fs.exists(path):
        fs.rm(path)


def save_checkpoint(path: str | os.PathLike[str], state: dict[str, Any]) -> str:
    """Write ``state`` (plain values and tensors) to ``path`` (a local path or a URI),
    whole or not at all: a file beside it, renamed over it once complete."""
    import torch

    from lesr_torchrl.rundir import write_with

    state = {**state, "format": FORMAT}
    remote = _remote(path)
    if remote is None:
        return str(write_with(path, lambda f: torch.save(state, f)))
    fs, target = remote
    parent = target.rsplit("/", 1)[0] if "/" in target else ""
    if parent:
        fs.makedirs(parent, exist_ok=True)
    tmp = f"{target}.tmp{os.getpid()}"
    try:
        with fs.open(tmp, "wb") as f:
            torch.save(state, f)
        fs.mv(tmp, target)
    finally:
        if fs.exists(tmp):
            fs.rm(tmp)
    return os.fspath(path)


def load_checkpoint(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The state :func:`save_checkpoint` wrote (a local file is memory-mapped, not read
    into memory first).

    Raises:
        FileNotFoundError: no file at ``path``.
        ValueError: the file is not a checkpoint of this format (truncated, another
            program's, or one holding objects other than plain values).
    """
    import torch

    remote = _remote(path)
    try:
        if remote is None:
            if not Path(path).is_file():
                raise FileNotFoundError(f"no checkpoint at {path}")
            # on the CPU whatever device wrote it: the learner's load_state_dict copies
            # into its own device (a checkpoint of a GPU run resumes on a CPU, and back)
            state = torch.load(path, weights_only=True, mmap=True, map_location="cpu")
        else:
            fs, target = remote
            if not fs.exists(target):
                raise FileNotFoundError(f"no checkpoint at {path}")
            with fs.open(target, "rb") as f:
                state = torch.load(f, weights_only=True, map_location="cpu")
    except FileNotFoundError:
        raise
    except Exception as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise ValueError(f"{path} is not a readable training checkpoint ({first})") from None
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise ValueError(
            f"{path} is not a training checkpoint of format {FORMAT} "
            f"(found {state.get('format') if isinstance(state, dict) else type(state).__name__!r})"
        )
    return state


def buffer_state(buffer: Any) -> dict[str, Any]:
    """``buffer.state_dict()`` (a torchrl ``ReplayBuffer`` on a tensor storage) with its
    filled rows only: a buffer allocated for 1e6 transitions and holding 1e4 saves 1e4.
    The rows share the buffer's memory (no copy), so ``torch.save`` streams them."""
    state = buffer.state_dict()
    storage = state["_storage"]
    n = int(storage["_len"])
    storage["_storage"] = {k: _head(v, n) for k, v in storage["_storage"].items()}
    return state


def _head(t: Any, n: int) -> Any:
    import torch

    if not isinstance(t, torch.Tensor) or t.ndim == 0 or t.shape[0] <= n:
        return t
    head = t[:n]
    if head.device.type == "cpu" and head.is_contiguous():
        try:  # a tensor owning a storage of the n rows alone, over the same memory
            return torch.from_numpy(head.numpy())
        except TypeError:  # a dtype numpy lacks (bfloat16)
            pass
    return head.clone()


def load_buffer_state(buffer: Any, state: dict[str, Any]) -> None:
    """Load what :func:`buffer_state` (or ``state_dict()``) returned into a fresh
    ``buffer`` of the same capacity: its rows are written in, then its counters set."""
    from tensordict import TensorDict

    storage = state["_storage"]
    n = int(storage["_len"])
    rows = storage["_storage"]
    if n and rows:
        data = TensorDict({k: v[:n] for k, v in rows.items()}, batch_size=[n]).unflatten_keys(".")
        buffer.extend(data)
    buffer.load_state_dict({**state, "_storage": {**storage, "_storage": {}}})


def rng_state(device: Any = None) -> dict[str, Any]:
    """The torch, numpy and ``random`` global generators' states, as plain values, and
    the generator of ``device`` (a ``torch.device``) when it is a CUDA one."""
    import numpy as np
    import torch

    name, keys, pos, has_gauss, cached = np.random.get_state()
    state = {
        "torch": torch.get_rng_state(),
        "numpy": [name, torch.from_numpy(keys.astype(np.int64)), pos, has_gauss, cached],
        "random": random.getstate(),
    }
    if device is not None and device.type == "cuda":
        state["cuda"] = torch.cuda.get_rng_state(device)
    return state


def set_rng_state(state: dict[str, Any], device: Any = None) -> None:
    """Restore what :func:`rng_state` returned. A CUDA generator's state is restored on
    a CUDA ``device``; continued on another device, that device's generator goes on
    from where it is (the training continues; its random stream is another one)."""
    import numpy as np
    import torch

    torch.set_rng_state(state["torch"])
    if "cuda" in state and device is not None and device.type == "cuda":
        torch.cuda.set_rng_state(state["cuda"], device)
    name, keys, pos, has_gauss, cached = state["numpy"]
    np.random.set_state((name, keys.numpy().astype(np.uint32), pos, has_gauss, cached))
    version, internal, gauss = state["random"]
    random.setstate((version, tuple(internal), gauss))

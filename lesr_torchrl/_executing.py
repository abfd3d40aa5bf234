"""What every executor shares: the :class:`TaskFailure` record, the retry rule and
the set-up of a worker process (torch threads, quiet logs). A low module: the
executors (:mod:`lesr_torchrl.executors`, :mod:`lesr_torchrl.ray_executor`) import it.
"""

from __future__ import annotations

import logging
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

__all__ = ["ProgressFn", "TaskFailure"]

_log = logging.getLogger("lesr_torchrl.executors")

ProgressFn = Callable[[int, dict[str, Any]], None]

# Seconds between two progress messages from one worker: enough for a live view,
# few enough that the pipe never fills.
_PROGRESS_INTERVAL_S = 0.5


@dataclass(frozen=True)
class TaskFailure:
    """Why a call produced no result.

    Args:
        kind: ``"died"`` (the worker process ended without answering: killed,
            segfault), ``"timeout"`` (past the wall-clock limit, the worker was
            killed), ``"hung"`` (no heartbeat for ``heartbeat_s``, killed),
            ``"memory"`` (past the memory limit, killed) or ``"raised"`` (``fn`` raised;
            ``error`` holds the traceback).
        error: a readable explanation.
        exitcode: the worker's exit code where known (negative: the signal number).
        retryable: the worker was killed from outside (SIGKILL, SIGTERM, a lost Ray
            node): the same call may well succeed again.
    """

    kind: str
    error: str
    exitcode: int | None = None
    retryable: bool = False


def _throttled(send: Callable[[dict[str, Any]], None]) -> Callable[[dict[str, Any]], None]:
    """A worker's ``progress`` callable: ``send(info)`` at most every
    :data:`_PROGRESS_INTERVAL_S`, except what is never dropped (a final report, an
    evaluation point, a checkpoint: the driver keeps them as the partial curve and the
    step a retry goes on from)."""
    import time

    last = [0.0]

    def progress(info: dict[str, Any]) -> None:
        now = time.monotonic()
        urgent = bool(info.get("final")) or "eval" in info or "checkpoint" in info
        if urgent or now - last[0] >= _PROGRESS_INTERVAL_S:
            last[0] = now
            send(dict(info))

    return progress


def _set_torch_threads(n: int) -> None:
    """One torch thread per worker: K workers share the cores, oversubscription
    would slow all of them down. Torch reads OMP_NUM_THREADS when first imported;
    a torch already imported (by the unpickled function's module) is set directly."""
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(n)
    else:
        os.environ["OMP_NUM_THREADS"] = str(n)
        os.environ["MKL_NUM_THREADS"] = str(n)


def _quiet_worker_logs() -> None:
    # torchrl logs each buffer's creation at INFO to stdout; from K workers at once
    # it buries the driver's progress lines.
    # torchrl reads RL_LOGGING_LEVEL when imported; a torchrl already imported (the
    # fork server preloads it) is set directly. A level the user chose is kept.
    level = os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")
    logging.getLogger("torchrl").setLevel(level)


def _killed_from_outside() -> frozenset[int]:
    import signal

    return frozenset(-int(s) for s in (signal.SIGKILL, signal.SIGTERM, signal.SIGHUP))


# Exit codes of a worker killed by someone else (the OOM killer's SIGKILL, a
# preemption's SIGTERM): the call itself may well succeed when made again.
_KILLED_FROM_OUTSIDE = _killed_from_outside()


def _retry(outcome: Any, attempts: list[int], index: int, retries: int, on_progress) -> bool:
    """Whether call ``index`` is made again (its worker killed from outside, retries
    left); counts the attempt and reports it."""
    if not (isinstance(outcome, TaskFailure) and outcome.retryable):
        return False
    if attempts[index] >= retries:
        return False
    attempts[index] += 1
    _log.warning("call %d: %s; calling it again (retry %d)", index, outcome.error, attempts[index])
    if on_progress is not None:
        on_progress(index, {"event": "retry", "attempt": attempts[index], "error": outcome.error})
    return True

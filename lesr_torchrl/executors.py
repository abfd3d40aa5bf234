"""Where calls execute: local worker processes, Ray tasks, or inline.

All three executors share one method, ``map(fn, list_of_kwargs)``, which calls
``fn(**kwargs)`` for every entry and yields ``(index, result)`` pairs in completion
order. A call that could not produce a result (the worker was killed, ran out of
memory, segfaulted, raised, went silent, or passed its wall-clock limit) yields a
:class:`TaskFailure` in place of the result, so one bad call never stops the
others.

Local workers are also watched while they run: a worker that sends no message for
``heartbeat_s`` (the trainer reports after every collector batch and every few
hundred evaluation steps) is killed as hung, and one whose resident memory passes
``memory_mb`` is killed as out of memory. Both limits are off unless given. The
function a training runs is :func:`lesr_torchrl.jobs.run_candidate` (plain dict in,
plain dict out), the same in every executor.

Ray tasks are watched the same way for silence (``heartbeat_s``): their progress
reaches the driver through a queue actor on the driver's node.

Progress: when ``map`` is given ``on_progress``, ``fn`` is called with an extra
``progress`` keyword, a callable taking one dict; every dict it receives reaches
``on_progress(index, info)`` in the driver. Local workers send it over their own
result pipe (one pipe per worker, so a killed worker can corrupt nothing shared);
Ray tasks put it on the queue.

Retries: ``map(..., retries=N)`` calls again, up to N times, a call whose worker was
killed from outside (SIGKILL or SIGTERM: the OS's out-of-memory killer, a
preemption; on Ray a lost node or worker) with the same keywords, after reporting
``{"event": "retry", "attempt": k, "error": ...}``. A call that failed on its own
(raised, crashed with a signal of its own such as SIGSEGV, past its time or memory
limit, hung) is not called again: it would fail the same way.
"""

from __future__ import annotations

import functools
import logging
import multiprocessing as mp
import os
import sys
import time
import traceback
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from multiprocessing.connection import wait as _wait
from typing import Any

from lesr_torchrl._executing import (
    _KILLED_FROM_OUTSIDE,
    ProgressFn,
    TaskFailure,
    _quiet_worker_logs,
    _retry,
    _set_torch_threads,
    _throttled,
)
from lesr_torchrl.ray_executor import RayExecutor

__all__ = [
    "InlineExecutor",
    "LocalExecutor",
    "RayExecutor",
    "TaskFailure",
    "make_executor",
]

_log = logging.getLogger(__name__)

# Seconds a worker asked to stop (SIGTERM) gets to write its checkpoint and end.
_STOP_GRACE_S = 10.0

# Seconds a local worker may take to start before its heartbeat clock runs.
_STARTUP_S = 60.0


class InlineExecutor:
    """Runs every call in the current process, one after the other (debugging).

    Examples:
        >>> list(InlineExecutor().map(pow, [{"base": 2, "exp": 3}, {"base": 3, "exp": 2}]))
        [(0, 8), (1, 9)]
    """

    name = "inline"

    def map(
        self,
        fn: Callable[..., Any],
        kwargs_list: Sequence[dict[str, Any]],
        *,
        on_progress: ProgressFn | None = None,
        timeouts: Sequence[float | None] | None = None,
        retries: int = 0,
    ) -> Iterator[tuple[int, Any]]:
        # In-process: no wall-clock kill (``timeouts`` is accepted and not applied;
        # the trainer's own time_limit_s and per-call watchdog still stop it), and no
        # worker to lose (``retries`` is accepted and never needed).
        for index, kwargs in enumerate(kwargs_list):
            kwargs = dict(kwargs)
            if on_progress is not None:
                on_progress(index, {"event": "started", "pid": os.getpid()})
                kwargs["progress"] = functools.partial(on_progress, index)
            try:
                result = fn(**kwargs)
            except Exception:  # one call's failure is its own result
                yield index, TaskFailure("raised", traceback.format_exc())
                continue
            yield index, result


def _die_with_parent() -> None:
    """Linux: the kernel kills this worker when the process that started it ends, so a
    killed driver leaves no training running that a resumed one would race with."""
    if not sys.platform.startswith("linux"):
        return
    import ctypes
    import signal

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGKILL))  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # no prctl: the worker ends at its next report
        pass


def _worker_main(fn, kwargs, conn, torch_threads: int, with_progress: bool) -> None:
    _die_with_parent()
    _set_torch_threads(torch_threads)
    _quiet_worker_logs()
    if with_progress:
        conn.send(("progress", {"event": "running", "pid": os.getpid()}))  # first heartbeat
        kwargs = dict(kwargs, progress=_throttled(lambda info: conn.send(("progress", info))))
    from lesr_torchrl.checkpoint import Preempted, stop_on_sigterm

    stop_on_sigterm()  # a SIGTERM: a training saves its checkpoint, then we end by it
    try:
        result = fn(**kwargs)
    except Preempted:
        conn.close()
        import signal

        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        os.kill(os.getpid(), signal.SIGTERM)  # ended by SIGTERM: the driver may retry
    except BaseException:
        conn.send(("raised", traceback.format_exc()))
    else:
        conn.send(("result", result))
    conn.close()


@dataclass
class _Running:
    process: Any
    conn: Any
    started: float
    timeout_s: float | None = None
    heard: float = 0.0  # when the worker last sent anything


def _signal_name(code: int | None) -> str:
    """``"signal 11 (SIGSEGV)"`` for a negative exit code, ``"exit 3"`` otherwise."""
    if code is None or code >= 0:
        return f"exit {code}"
    import signal

    try:
        return f"signal {-code} ({signal.Signals(-code).name})"
    except ValueError:
        return f"signal {-code}"


# What the fork server imports once, so that each worker starts with torch and the
# trainer loaded instead of importing them again (seconds per candidate).
# Its _forkserver module makes the server ignore SIGTERM (the workers' to handle).
_PRELOAD = ("__main__", "torch", "lesr_torchrl.train", "lesr_torchrl._forkserver")


def _default_start_method() -> str:
    # forkserver: a fresh process per call, forked from a clean single-threaded
    # server that has the heavy modules imported; spawn where there is none.
    if sys.platform.startswith("linux") and "forkserver" in mp.get_all_start_methods():
        return "forkserver"
    return "spawn"


class LocalExecutor:
    """One fresh worker process per call, at most ``max_workers`` at a time, one
    torch thread each.

    A fresh process per call isolates candidates: state leaks nothing from one to
    the next, and a worker that dies (SIGKILL, segfault, out of memory) fails only
    its own call, reported as a :class:`TaskFailure`. On Linux workers are forked
    from a fork server that imported torch and the trainer once (``preload``);
    elsewhere they are spawned. Either way ``fn`` must be importable by name (a
    module-level function), and a script using this executor must guard its entry
    point with ``if __name__ == "__main__":``.

    Args:
        max_workers: concurrent workers; ``None`` uses ``os.cpu_count()``.
        timeout_s: wall-clock limit per call; the worker is killed past it (``map``'s
            ``timeouts`` sets one per call instead).
        heartbeat_s: a worker silent this long is killed as hung (``fn`` is then
            given a ``progress`` callable even without ``on_progress``; every call
            of it is a heartbeat). ``None``: not watched.
        memory_mb: a worker whose resident memory passes this many MiB is killed.
            ``None``: no limit.
        torch_threads: ``torch.set_num_threads`` in each worker.
        start_method: ``"forkserver"`` or ``"spawn"``; ``None`` picks forkserver on
            Linux, else spawn.
        preload: modules the fork server imports before forking workers (it is
            started once per process, so the first executor's list counts).

    Examples:
        >>> ex = LocalExecutor(max_workers=2)
        >>> sorted(ex.map(pow, [{"base": 2, "exp": 3}, {"base": 3, "exp": 2}]))
        [(0, 8), (1, 9)]
    """

    name = "local"

    def __init__(
        self,
        max_workers: int | None = None,
        *,
        timeout_s: float | None = None,
        heartbeat_s: float | None = None,
        memory_mb: float | None = None,
        torch_threads: int = 1,
        start_method: str | None = None,
        preload: Sequence[str] = _PRELOAD,
    ) -> None:
        self.max_workers = max(1, int(max_workers or os.cpu_count() or 1))
        self.timeout_s = timeout_s
        self.heartbeat_s = heartbeat_s
        self.memory_mb = memory_mb
        self.torch_threads = torch_threads
        self.start_method = start_method or _default_start_method()
        self.preload = list(preload)

    def map(
        self,
        fn: Callable[..., Any],
        kwargs_list: Sequence[dict[str, Any]],
        *,
        on_progress: ProgressFn | None = None,
        timeouts: Sequence[float | None] | None = None,
        retries: int = 0,
    ) -> Iterator[tuple[int, Any]]:
        """Yields ``(index, result or TaskFailure)`` in completion order.

        Args:
            fn: a module-level function.
            kwargs_list: the keywords of each call.
            on_progress: receives ``(index, info)`` for every progress dict.
            timeouts: a wall-clock limit per call (``None`` entries: no limit),
                instead of the executor's ``timeout_s``.
            retries: calls again, up to this many times, a call whose worker was
                killed from outside (see the module's text).
        """
        ctx = mp.get_context(self.start_method)
        with_progress = on_progress is not None or self.heartbeat_s is not None
        if self.start_method == "forkserver":
            ctx.set_forkserver_preload(self.preload)
        pending = deque(enumerate(kwargs_list))
        attempts = [0] * len(kwargs_list)
        running: dict[int, _Running] = {}
        exiting: list[Any] = []  # workers that answered and are shutting down
        try:
            while pending or running:
                # A worker that answered may take seconds to exit (torch and env
                # finalizers): the next one starts meanwhile.
                while pending and len(running) < self.max_workers:
                    index, kwargs = pending.popleft()
                    recv, send = ctx.Pipe(duplex=False)
                    process = ctx.Process(
                        target=_worker_main,
                        args=(fn, dict(kwargs), send, self.torch_threads, with_progress),
                        name=f"lesr-worker-{index}",
                    )
                    process.start()
                    send.close()  # the child holds the write end; EOF when it dies
                    now = time.monotonic()
                    limit = self.timeout_s if timeouts is None else timeouts[index]
                    running[index] = _Running(process, recv, now, limit, now)
                    if on_progress is not None:
                        on_progress(index, {"event": "started", "pid": process.pid})
                handles = [r.conn for r in running.values()]
                handles += [r.process.sentinel for r in running.values()]
                _wait(handles, timeout=0.5)
                for index in list(running):
                    outcome = self._poll(index, running[index], on_progress)
                    if outcome is None:
                        continue
                    exiting.append(running.pop(index).process)
                    if _retry(outcome, attempts, index, retries, on_progress):
                        pending.appendleft((index, kwargs_list[index]))
                        continue
                    yield index, outcome
                exiting = [p for p in exiting if p.is_alive()]
        finally:
            # Reached on normal end, on an exception in the consumer, and on
            # Ctrl-C or SIGTERM: no worker outlives the map. A training asked to stop
            # (SIGTERM) writes its checkpoint at its next batch end first.
            for r in running.values():
                if r.process.is_alive():
                    r.process.terminate()
            deadline = time.monotonic() + _STOP_GRACE_S
            for r in running.values():
                r.process.join(timeout=max(0.0, deadline - time.monotonic()))
                if r.process.is_alive():
                    r.process.kill()
                r.process.join(timeout=5)
                r.conn.close()
            for process in exiting:
                process.join(timeout=10)  # answered already: let it finish exiting
                if process.is_alive():
                    process.kill()
                    process.join(timeout=5)

    def _poll(self, index: int, r: _Running, on_progress: ProgressFn | None) -> Any | None:
        """Read what the worker sent; return its outcome once it has one."""
        try:
            while r.conn.poll():
                kind, value = r.conn.recv()
                r.heard = time.monotonic()
                if kind == "progress":
                    if on_progress is not None:
                        on_progress(index, value)
                    continue
                # No join here: the worker's own teardown (torch, envs) can take
                # seconds, the result is already in hand. map() reaps it later.
                r.conn.close()
                if kind == "raised":
                    return TaskFailure("raised", value, r.process.exitcode)
                return value
        except (EOFError, OSError):
            pass  # the pipe closed without a result: the worker died (below)
        if not r.process.is_alive():
            r.process.join()
            r.conn.close()
            code = r.process.exitcode
            how = f"killed by {_signal_name(code)}" if code is not None and code < 0 else None
            return TaskFailure(
                "died",
                f"the worker process ended without a result ({how or _signal_name(code)}); "
                "it crashed (a segfault in native code), ran out of memory or was killed",
                code,
                retryable=code in _KILLED_FROM_OUTSIDE,
            )
        now = time.monotonic()
        if r.timeout_s is not None and now - r.started > r.timeout_s:
            return self._stop(
                r,
                "timeout",
                f"the candidate ran past its wall-clock limit of {r.timeout_s:g} s and "
                "was stopped; raise --candidate-timeout or lower the step budget",
            )
        # Until its first message a worker may still be starting (the fork server's
        # first start imports torch): it gets _STARTUP_S more.
        silent_limit = self.heartbeat_s
        if silent_limit is not None and r.heard == r.started:
            silent_limit += _STARTUP_S
        if silent_limit is not None and now - r.heard > silent_limit:
            return self._stop(
                r,
                "hung",
                f"hung: the worker sent no progress for {self.heartbeat_s:g} s and was "
                "stopped (a call stuck inside native code, or a deadlock); raise "
                "--heartbeat-timeout if a step of this task can take that long",
            )
        if self.memory_mb is not None:
            from lesr_torchrl.watchdog import current_rss_mb

            rss = current_rss_mb(r.process.pid)
            if rss > self.memory_mb:
                return self._stop(
                    r,
                    "memory",
                    f"memory: the worker used {rss:.0f} MiB, past its limit of "
                    f"{self.memory_mb:g} MiB, and was stopped; raise --worker-memory-mb if "
                    "the run needs it (a replay buffer of buffer_size transitions)",
                )
        return None

    @staticmethod
    def _stop(r: _Running, kind: str, error: str) -> TaskFailure:
        r.process.kill()
        r.process.join(timeout=5)
        r.conn.close()
        return TaskFailure(kind, error, r.process.exitcode)


def make_executor(
    kind: str,
    *,
    max_workers: int | None = None,
    timeout_s: float | None = None,
    heartbeat_s: float | None = None,
    memory_mb: float | None = None,
    ray_address: str | None = None,
    num_cpus: float = 1,
    num_gpus: float = 0,
) -> InlineExecutor | LocalExecutor | RayExecutor:
    """The executor named by ``--executor``.

    Args:
        kind: ``"local"``, ``"ray"`` or ``"inline"``.
        max_workers: local workers (default: the number of cores).
        timeout_s: wall-clock limit per candidate (local and Ray).
        heartbeat_s: kill a silent worker (local or Ray) after this many seconds.
        memory_mb: kill a local worker past this resident memory.
        ray_address: cluster address for ``"ray"``.
        num_cpus: CPUs per candidate for ``"ray"``.
        num_gpus: GPUs per candidate for ``"ray"``.

    Examples:
        >>> make_executor("inline").name
        'inline'
    """
    if kind == "local":
        return LocalExecutor(
            max_workers, timeout_s=timeout_s, heartbeat_s=heartbeat_s, memory_mb=memory_mb
        )
    if kind == "ray":
        init = {"num_cpus": max_workers} if max_workers and not ray_address else {}
        return RayExecutor(
            ray_address,
            num_cpus=num_cpus,
            num_gpus=num_gpus,
            timeout_s=timeout_s,
            heartbeat_s=heartbeat_s,
            init_kwargs=init,
        )
    if kind == "inline":
        return InlineExecutor()
    raise ValueError(f"unknown executor {kind!r}; use one of: local, ray, inline")

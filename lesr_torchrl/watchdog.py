"""Bounds on candidate code inside the process that runs it: a per-call time limit and
a memory limit, enforced by one daemon thread.

A pair that passed the checker still runs on states the checker never saw. A call
of ``revise_state`` or ``intrinsic_reward`` that runs past its limit, or a process
whose resident memory passes its limit, gets an exception raised *in the thread
that is running it* (``PyThreadState_SetAsyncExc``): :class:`CallTimeout` or
:class:`MemoryLimitExceeded`. Both derive from ``BaseException``, which candidate
code cannot catch (the checker rejects ``except BaseException`` and bare
``except``), so they unwind the candidate's frames and reach the training loop,
which records the run as ``timeout`` or ``failed`` with its partial result.

What one process cannot do: an asynchronous exception is delivered between Python
bytecodes, so a call stuck inside one C function that holds the GIL (a huge
``math.factorial``, say) is stopped only when that function returns, and a
segfault ends the process. Training that runs in a worker process (``lesr run``,
``lesr train``) is therefore also watched from outside: the executor kills a
worker that sends no heartbeat and names the signal of one that dies
(:mod:`lesr_torchrl.executors`).

What a watched call leaves behind is finished inside it where that is cheap: when the
call leaves new objects the garbage collector tracks (``gc.get_count()`` grew), and
at every 16th call, a young-generation collection runs before the call ends, still
under its limit, so the finalizers of its garbage run there. An exception raised in a
finalizer of generated code ("unraisable": Python would print "Exception ignored in
..." and go on) is kept by the process's ``sys.unraisablehook`` (installed on the first
watched call; it hands every other unraisable to the hook it replaced) and raised when
the call, or the next watched call, ends, as :class:`UnraisableInCall`. The checker
refuses what could leave such work (classes, generators), so this is the second line.

The cost on the hot path is two ``time.monotonic()`` reads, two dict stores and two
``gc.get_count()`` reads per watched call; the thread wakes every ``poll_s`` (0.05 s).

Examples:
    >>> import time
    >>> def spin():
    ...     while True:
    ...         pass
    >>> try:
    ...     call_with_limit(spin, 0.2)
    ... except CallTimeout:
    ...     print("stopped")
    stopped
"""

from __future__ import annotations

import ctypes
import gc
import logging
import os
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

from lesr_torchrl.codegen.policy import GENERATED_FILENAME

__all__ = [
    "CallTimeout",
    "UnraisableInCall",
    "MemoryLimitExceeded",
    "call_with_limit",
    "current_rss_mb",
    "memory_limit",
    "watch_call",
]

_log = logging.getLogger(__name__)

# Every this many watched calls, the young generation is collected at a call's end even
# when the call left no net new objects (a cycle that replaced others it freed).
_COLLECT_EVERY = 16


class CallTimeout(BaseException):  # noqa: N818 (a signal, like KeyboardInterrupt)
    """Raised in the thread whose watched call ran past its limit."""


class MemoryLimitExceeded(BaseException):  # noqa: N818
    """Raised in the thread that set a memory limit its process has passed."""


class UnraisableInCall(RuntimeError):  # noqa: N818 (the call's own failure)
    """Raised when a watched call ends if code it left behind (a finalizer) raised
    an exception Python could not raise anywhere (an "unraisable" one)."""


def current_rss_mb(pid: int | str = "self") -> float:
    """Resident memory of a process (this one by default) in MiB (Linux ``/proc``; 0
    where unknown).

    Examples:
        >>> current_rss_mb() > 0, current_rss_mb(2**30)
        (True, 0.0)
    """
    try:
        with open(f"/proc/{pid}/statm", "rb") as f:
            pages = int(f.read().split()[1])
    except (OSError, ValueError, IndexError):
        return 0.0
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def _from_generated(unraisable: Any) -> bool:
    """Whether an unraisable error came from generated code (on its traceback, or the
    object being finalized is generated code's)."""
    tb = unraisable.exc_traceback
    while tb is not None:
        if tb.tb_frame.f_code.co_filename == GENERATED_FILENAME:
            return True
        tb = tb.tb_next
    code = getattr(unraisable.object, "__code__", None) or getattr(
        unraisable.object, "gi_code", None
    )
    return getattr(code, "co_filename", None) == GENERATED_FILENAME


def _raise_in(thread_id: int, exc: type[BaseException] | None) -> None:
    """Schedule ``exc`` in thread ``thread_id`` (``None`` clears a pending one)."""
    ctypes.pythonapi.PyThreadState_SetAsyncExc(
        ctypes.c_ulong(thread_id), ctypes.py_object(exc) if exc is not None else None
    )


class _Guard:
    """The process's watchdog thread and what it watches."""

    poll_s = 0.05

    def __init__(self) -> None:
        self._lock = threading.Lock()
        # thread id -> [deadline, limit_s, fired, unraisable messages]
        self._calls: dict[int, list[Any]] = {}
        self._hook = self._unraisable  # one bound method, so `is` finds it installed
        self._pending: list[str] = []  # the candidate's unraisable errors between calls
        self._ended = 0
        self._previous_hook: Any = getattr(self, "_previous_hook", None)
        # thread id -> (limit_mb, details dict it fills when it fires)
        self._memory: dict[int, tuple[float, dict[str, Any]]] = {}
        self._thread: threading.Thread | None = None
        self._last_memory_check = 0.0

    def _ensure_thread(self) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._loop, name="lesr-watchdog", daemon=True)
            self._thread.start()

    def _after_fork(self) -> None:
        # A forked child has no watchdog thread, whatever the parent had.
        self.__init__()

    # -- the watched call -----------------------------------------------------------
    def begin(self, limit_s: float) -> int:
        tid = threading.get_ident()
        if self._thread is None or sys.unraisablehook is not self._hook:
            with self._lock:
                self._ensure_thread()
                current = sys.unraisablehook
                if getattr(current, "__func__", None) is not _Guard._unraisable:
                    self._previous_hook = current  # not ours (ours survives a fork)
                sys.unraisablehook = self._hook
        self._calls[tid] = [time.monotonic() + limit_s, limit_s, False, []]
        return tid

    def end(self, tid: int, count: int) -> None:
        """End the watched call of thread ``tid``, which began at ``gc.get_count()[0]``
        ``count``: its garbage finalized, its timeout or unraisable error raised."""
        try:
            self._ended += 1
            if gc.get_count()[0] > count or not self._ended % _COLLECT_EVERY:
                gc.collect(0)  # what the call left: finalized under its limit
        finally:
            with self._lock:
                entry = self._calls.pop(tid, None)
            if entry is not None and entry[2]:
                # Fired while the call was finishing: the exception may still be pending
                # in this thread; clear it and raise it here, where the caller expects it.
                _raise_in(tid, None)
                raise CallTimeout()
        errors = (entry[3] if entry is not None else []) + self._pending
        if errors:
            self._pending.clear()
            raise UnraisableInCall(
                f"code a call left behind raised when it was finalized ({errors[0]})"
            )

    def _unraisable(self, unraisable: Any) -> None:
        # sys.unraisablehook: the candidate's own (its code on the traceback) is kept for
        # the watched call of this thread, or for the next one; any other is passed on.
        if not _from_generated(unraisable):
            (self._previous_hook or sys.__unraisablehook__)(unraisable)
            return
        value = unraisable.exc_value
        entry = self._calls.get(threading.get_ident())
        if entry is None:
            self._pending.append(f"{type(value).__name__}: {str(value)[:200]}")
            return
        entry[3].append(f"{type(value).__name__}: {str(value)[:200]}")
        if isinstance(value, CallTimeout):
            entry[2] = True  # the limit fired inside a finalizer: still a timeout

    # -- the memory limit ------------------------------------------------------------
    def set_memory(self, limit_mb: float | None, details: dict[str, Any]) -> None:
        tid = threading.get_ident()
        with self._lock:
            if limit_mb is None:
                self._memory.pop(tid, None)
                return
            self._memory[tid] = (float(limit_mb), details)
            self._ensure_thread()

    # -- the thread --------------------------------------------------------------------
    def _loop(self) -> None:
        while True:
            time.sleep(self.poll_s)
            now = time.monotonic()
            with self._lock:
                for tid, entry in list(self._calls.items()):
                    if now >= entry[0]:
                        entry[2] = True
                        entry[0] = now + self.poll_s  # again, soon: a finalizer ignores it
                        _raise_in(tid, CallTimeout)
                if self._memory and now - self._last_memory_check >= 0.25:
                    self._last_memory_check = now
                    rss = current_rss_mb()
                    for tid, (limit, details) in list(self._memory.items()):
                        if rss > limit:
                            details.update(rss_mb=rss, limit_mb=limit)
                            del self._memory[tid]
                            _raise_in(tid, MemoryLimitExceeded)


_GUARD = _Guard()
os.register_at_fork(after_in_child=_GUARD._after_fork)


class watch_call:  # noqa: N801 (used as a context manager, like a function)
    """``with watch_call(limit_s): ...`` raises :class:`CallTimeout` in this thread
    once the block has run ``limit_s`` seconds (again every ``poll_s`` after that,
    should the block go on: a finalizer that ignores it).

    Examples:
        >>> with watch_call(5.0):
        ...     x = sum(range(10))
        >>> x
        45
    """

    __slots__ = ("limit_s", "_tid", "_count")

    def __init__(self, limit_s: float):
        self.limit_s = float(limit_s)

    def __enter__(self) -> watch_call:
        self._tid = _GUARD.begin(self.limit_s)
        self._count = gc.get_count()[0]
        return self

    def __exit__(self, *exc: Any) -> None:
        _GUARD.end(self._tid, self._count)


def call_with_limit(fn: Callable[..., Any], limit_s: float, *args: Any) -> Any:
    """``fn(*args)``, raising :class:`CallTimeout` once it has run ``limit_s`` seconds.

    Examples:
        >>> call_with_limit(sum, 1.0, [1, 2, 3])
        6
    """
    tid = _GUARD.begin(limit_s)
    count = gc.get_count()[0]
    try:
        return fn(*args)
    finally:
        _GUARD.end(tid, count)


class memory_limit:  # noqa: N801
    """``with memory_limit(mb): ...`` raises :class:`MemoryLimitExceeded` in this
    thread once the process's resident memory passes ``mb`` MiB (checked every
    0.25 s); ``details`` then holds ``rss_mb`` and ``limit_mb``. ``None``: no limit.

    Examples:
        >>> with memory_limit(None) as guard:
        ...     pass
        >>> guard.details
        {}
    """

    def __init__(self, limit_mb: float | None):
        self.limit_mb = limit_mb
        self.details: dict[str, Any] = {}

    def __enter__(self) -> memory_limit:
        _GUARD.set_memory(self.limit_mb, self.details)
        return self

    def __exit__(self, *exc: Any) -> None:
        _GUARD.set_memory(None, self.details)

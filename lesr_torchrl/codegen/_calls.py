"""Calling generated code in the checker's child process: guarded, timed, described.

Each call of a generated function goes through :func:`call`, which turns whatever the
code raises into a :class:`Reject` that names the function, the state and the line
of the answer; :func:`check_time` judges the per-call limit on the slowest state,
re-timing slow calls before it rejects; :class:`timer` bounds the optional phases.
Imported by the child only (numpy, no torch).
"""

from __future__ import annotations

import gc
import signal
import time
import traceback
from typing import Any

import numpy as np

from lesr_torchrl._inert import inert, quoted
from lesr_torchrl.codegen.policy import GENERATED_FILENAME, answer_line

__all__ = [
    "PhaseTimeout",
    "Reject",
    "StateLabel",
    "call",
    "finish_leftovers",
    "record_unraisable",
    "check_time",
    "describe",
    "fmt_state",
    "set_line_map",
    "timed",
    "timer",
]

_RETIMED_STATES = 8  # slow calls timed again (best of 2) before the limit is applied


class PhaseTimeout(BaseException):
    """Raised by the interval timer in the optional phases (not an ``Exception``)."""


class Reject(Exception):
    """A rejection of the generated code: ``reason`` goes back to the LLM verbatim,
    ``stage`` names the check (``validate``, ``memory``, ``timeout``, ...)."""

    def __init__(self, reason: str, stage: str = "validate"):
        super().__init__(reason)
        self.reason = reason
        self.stage = stage


_LINE_MAP: tuple[int, ...] = ()  # where each code line sits in the answer (request)


def set_line_map(line_map: tuple[int, ...]) -> None:
    """Where each code line sits in the answer: reasons name the answer's lines."""
    global _LINE_MAP
    _LINE_MAP = tuple(line_map)


def _code_line(code_lines: list[str], tb: Any) -> str:
    lineno = None
    for frame, line in traceback.walk_tb(tb):
        if frame.f_code.co_filename == GENERATED_FILENAME:
            lineno = line
    if lineno is None:
        return ""
    text = code_lines[lineno - 1].strip() if 1 <= lineno <= len(code_lines) else ""
    return f" at line {answer_line(_LINE_MAP, lineno)} (`{inert(text, 80)}`)"


def fmt_state(s: Any) -> str:
    """A state as the reasons quote it."""
    return np.array2string(np.asarray(s), precision=3, separator=", ", max_line_width=10_000)


class StateLabel:
    """``state i of n (s = ...)``, formatted only when a reason quotes it (formatting a
    state costs as much as a call; most labels are never shown)."""

    __slots__ = ("_text", "_state")

    def __init__(self, text: str, state: Any):
        self._text = text  # with one ``{}`` where the state goes
        self._state = state

    def __str__(self) -> str:
        return self._text.format(fmt_state(self._state))

    def __format__(self, spec: str) -> str:
        return format(str(self), spec)


def describe(err: BaseException, code_lines: list[str]) -> str:
    """What generated code raised, in one line, with the answer's line it came from."""
    # The message is the candidate's text: a quoted, escaped fragment (never markup,
    # never a line of its own).
    msg = quoted(str(err), 200)
    return f"{type(err).__name__}: {msg}{_code_line(code_lines, err.__traceback__)}"


def _hint(err: BaseException) -> str:
    if isinstance(err, ValueError) and "read-only" in str(err):
        # numpy's words for a write into a frozen module-level array.
        return (
            ". Module-level arrays are read-only: the functions must keep no state "
            "between calls, so copy first (`w = _W.copy()`) or build a new array"
        )
    return ""


def call(fn: Any, arg: Any, name: str, where: object, code_lines: list[str]) -> Any:
    """``fn(arg)``; whatever the generated code raises becomes a :class:`Reject`."""
    try:
        return fn(arg)
    except PhaseTimeout:
        raise
    except MemoryError:
        raise Reject(
            f"{name} ran out of memory on {where}: it tried to allocate more than the "
            "memory limit; build only small arrays from the state",
            "memory",
        ) from None
    except RecursionError as err:
        raise Reject(
            f"{name} recursed too deeply on {where} ({describe(err, code_lines)}); "
            "write it without recursion"
        ) from None
    except Exception as err:  # generated code may raise anything
        raise Reject(f"{name} raised {describe(err, code_lines)} on {where}{_hint(err)}") from None


_UNRAISABLE: list[str] = []  # what finalizers raised in this process (sys.unraisablehook)


def record_unraisable(unraisable: Any) -> None:
    """The child's ``sys.unraisablehook``: an error in a finalizer is kept, not printed."""
    value = unraisable.exc_value
    _UNRAISABLE.append(f"{type(value).__name__}: {str(value)[:200]}")
    if isinstance(value, PhaseTimeout):
        signal.setitimer(signal.ITIMER_REAL, 0.01)  # the next finalizer that loops, too


def finish_leftovers(timeout: float) -> None:
    """Finalize whatever the calls left behind, under a timer; reject what it raised.

    A generator, cycle or object with a finalizer left by a call runs its cleanup when
    the garbage collector frees it, in training outside any call; here it runs now.
    """
    try:
        with timer(timeout):
            gc.collect()
    except PhaseTimeout:
        _UNRAISABLE.append("PhaseTimeout")
    if _UNRAISABLE:
        what = _UNRAISABLE[0]
        if what.startswith("PhaseTimeout"):
            raise Reject(
                f"code the functions left behind (a finalizer run by the garbage "
                f"collector) did not finish within {timeout:g} s; the functions must "
                "only compute and return",
                "timeout",
            )
        raise Reject(
            f"code the functions left behind raised {what} when the garbage collector "
            "finalized it, after the call had returned; the functions must only compute "
            "and return"
        )


def check_time(
    name: str,
    times_us: list[float],
    max_us: float,
    retime: Any = None,
    labels: list[Any] | None = None,
) -> None:
    """Judge on the slowest state: the function runs on every env step, every state.

    A call over the limit is timed again (best of two more, through ``retime(i)``,
    for the slowest :data:`_RETIMED_STATES` states) so that one scheduler or
    garbage-collector pause on a shared machine is not taken for the code's cost.
    """
    order = sorted(range(len(times_us)), key=lambda i: -times_us[i])
    for rank, i in enumerate(order):
        best = times_us[i]
        if best <= max_us:
            return
        if retime is not None and rank < _RETIMED_STATES:
            best = min(best, *(retime(i) for _ in range(2)))
            if best <= max_us:
                continue
        where = labels[i] if labels else f"state {i}"
        raise Reject(
            f"{name} takes {best / 1000:.2f} ms per call on {where} (the slowest of "
            f"{len(times_us)} states; the limit is {max_us / 1000:g} ms on every state): "
            "it runs every env step, so vectorize with numpy instead of Python loops and "
            "avoid large intermediate arrays and loops whose length depends on the values"
        )


def timed(fn: Any, arg: Any) -> float:
    """Microseconds of one ``fn(arg)`` call (a call that already succeeded once)."""
    t0 = time.perf_counter()
    try:
        fn(arg)
    except Exception:  # the timed call already succeeded once; only its time matters
        pass
    return (time.perf_counter() - t0) * 1e6


class timer:  # noqa: N801 - used as a context manager
    """Raise :class:`PhaseTimeout` in this thread after ``seconds`` (an interval timer)."""

    def __init__(self, seconds: float):
        self.seconds = seconds

    def __enter__(self) -> None:
        def _fire(signum: int, frame: Any) -> None:
            raise PhaseTimeout()

        signal.signal(signal.SIGALRM, _fire)
        signal.setitimer(signal.ITIMER_REAL, self.seconds)

    def __exit__(self, *exc: Any) -> None:
        signal.setitimer(signal.ITIMER_REAL, 0)

"""The child process that runs generated code: ``python -m lesr_torchrl.codegen._worker``.

It imports numpy and RestrictedPython only (no torch), reads one JSON request on
stdin (the code, the real source states, the limits), sets its own memory, CPU and
file-size limits, loads the code restricted and validates it. It writes JSON lines
on stdout: first the verdict of the required checks (``"phase": "main"``: real
states and edge states, with a digest of the outputs), flushed at once, then the
optional facts (``"phase": "extra"``: the batched flag). A child killed during the
optional phase therefore still yields a verdict. With ``"mode": "outputs"`` it only
computes the pair on the states and writes their digest (``"phase": "outputs"``):
the parent runs that under another hash seed and compares. The parent treats every
byte from here as untrusted data.
"""

from __future__ import annotations

import hashlib
import json
import os
import resource
import signal
import sys
import time
import traceback
from typing import Any

__all__ = ["main", "validate"]

_MAX_FEATURE_DIM = 4096  # a representation longer than this is a bug, not a feature set
_RETIMED_STATES = 8  # slow calls timed again (best of 2) before the limit is applied
# Byte sizes whose freed blocks are filled with a known byte before a repeated call:
# numpy's small-block cache and malloc hand such blocks back first, so memory the code
# never writes shows the fill and two fills give two different outputs.
_POISON_SIZES = (*range(1, 64), *range(64, 1024, 8), *(1024 * k for k in (1, 2, 4, 8, 16, 32)))
_POISON_COPIES = 7  # numpy caches up to 7 freed blocks per size


class _PhaseTimeout(BaseException):
    """Raised by the interval timer in the optional phases (not an ``Exception``)."""


class _Reject(Exception):
    def __init__(self, reason: str, stage: str = "validate"):
        super().__init__(reason)
        self.reason = reason
        self.stage = stage


def _set_limits(memory_mb: float, cpu_s: float) -> None:
    # Address space: the baseline (interpreter + numpy) plus what the code may use.
    base = 0
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmSize:"):
                    base = int(line.split()[1]) * 1024
    except OSError:
        base = 512 * 2**20
    limit = int(base + memory_mb * 2**20)
    cpu = max(1, int(cpu_s + 0.999))
    for which, value in (
        (resource.RLIMIT_AS, (limit, limit)),
        (resource.RLIMIT_CPU, (cpu, cpu + 1)),
        (resource.RLIMIT_FSIZE, (0, 0)),  # no file writes at all
        (resource.RLIMIT_CORE, (0, 0)),  # a crash leaves no core file
    ):
        try:
            resource.setrlimit(which, value)
        except (ValueError, OSError):  # a platform without this limit (RLIMIT_AS on macOS)
            continue


_LINE_MAP: tuple[int, ...] = ()  # where each code line sits in the answer (request)


def _code_line(code_lines: list[str], tb: Any) -> str:
    from lesr_torchrl.codegen.sandbox import GENERATED_FILENAME
    from lesr_torchrl.codegen.static import answer_line

    lineno = None
    for frame, line in traceback.walk_tb(tb):
        if frame.f_code.co_filename == GENERATED_FILENAME:
            lineno = line
    if lineno is None:
        return ""
    text = code_lines[lineno - 1].strip() if 1 <= lineno <= len(code_lines) else ""
    return f" at line {answer_line(_LINE_MAP, lineno)} (`{text[:80]}`)"


def _fmt_state(s: Any) -> str:
    import numpy as np

    return np.array2string(np.asarray(s), precision=3, separator=", ", max_line_width=10_000)


def _describe(err: BaseException, code_lines: list[str]) -> str:
    msg = str(err)
    if len(msg) > 200:
        msg = msg[:197] + "..."
    return f"{type(err).__name__}: {msg}{_code_line(code_lines, err.__traceback__)}"


def _hint(err: BaseException) -> str:
    if isinstance(err, ValueError) and "read-only" in str(err):
        # numpy's words for a write into a frozen module-level array.
        return (
            ". Module-level arrays are read-only: the functions must keep no state "
            "between calls, so copy first (`w = _W.copy()`) or build a new array"
        )
    return ""


def _call(fn: Any, arg: Any, name: str, where: str, code_lines: list[str]) -> Any:
    try:
        return fn(arg)
    except _PhaseTimeout:
        raise
    except MemoryError:
        raise _Reject(
            f"{name} ran out of memory on {where}: it tried to allocate more than the "
            "memory limit; build only small arrays from the state",
            "memory",
        ) from None
    except RecursionError as err:
        raise _Reject(
            f"{name} recursed too deeply on {where} ({_describe(err, code_lines)}); "
            "write it without recursion"
        ) from None
    except Exception as err:  # generated code may raise anything
        raise _Reject(
            f"{name} raised {_describe(err, code_lines)} on {where}{_hint(err)}"
        ) from None


def _first_bad(mask: Any) -> int:
    import numpy as np

    return int(np.flatnonzero(mask)[0])


def _check_time(
    name: str,
    times_us: list[float],
    max_us: float,
    retime: Any = None,
    labels: list[str] | None = None,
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
        raise _Reject(
            f"{name} takes {best / 1000:.2f} ms per call on {where} (the slowest of "
            f"{len(times_us)} states; the limit is {max_us / 1000:g} ms on every state): "
            "it runs every env step, so vectorize with numpy instead of Python loops and "
            "avoid large intermediate arrays and loops whose length depends on the values"
        )


def _timed(fn: Any, arg: Any) -> float:
    t0 = time.perf_counter()
    try:
        fn(arg)
    except Exception:  # the timed call already succeeded once; only its time matters
        pass
    return (time.perf_counter() - t0) * 1e6


def _poison(byte: int) -> None:
    import numpy as np

    keep = []
    for size in _POISON_SIZES:
        for _ in range(_POISON_COPIES):
            block = np.empty(size, dtype=np.uint8)
            block.fill(byte)
            keep.append(block)
    del keep


def _uninitialised(fn: Any, name: str, args: list[tuple[str, Any]], lines: list[str]) -> None:
    """Reject a function whose output shows memory it never wrote.

    The function is called twice on the same argument, after freed memory was filled
    with two different bytes; a pure function of its argument gives the same bits.
    Any route to uninitialised memory shows (``np.pad(mode="empty")``, a ufunc with
    ``where=`` and no ``out=``, whatever numpy adds), not only the ones the static
    check names.
    """
    import numpy as np

    from lesr_torchrl.codegen.sandbox import as_reward, as_vector

    convert = as_vector if name == "revise_state" else as_reward
    for where, arg in args:
        results = []
        for byte in (0xFF, 0x7F):
            _poison(byte)
            raw = _call(fn, arg.copy(), name, where, lines)
            try:
                results.append(np.asarray(convert(raw), dtype=np.float64))
            except ValueError:
                return  # the main checks report the output itself
        a, b = results
        if a.shape != b.shape or a.tobytes() != b.tobytes():
            raise _Reject(
                f"{name} gives different results on the same input ({where}) depending "
                "on what was in memory before: it returns uninitialised memory. "
                "np.pad(mode='empty'), a ufunc called with where= but no out= "
                "(np.add(x, y, where=m)) and the like leave entries unwritten; use "
                "np.where(m, x + y, 0.0), np.pad(mode='constant') or np.zeros(...)"
            )


def _hash_varies(value: Any) -> bool:
    # Values whose hash, hence set position, changes with PYTHONHASHSEED.
    if isinstance(value, (str, bytes)):
        return True
    if isinstance(value, (tuple, frozenset)):
        return any(_hash_varies(v) for v in value)
    return False


class _ReversedSets:
    """``_getiter_`` for a repeat pass: sets of strings iterate in reverse order.

    Their order depends on the hash seed, which differs between the checker and the
    training processes; a result that depends on it is caught deterministically here
    for loops and comprehensions (and by a second process under another hash seed for
    every other route).
    """

    def __init__(self) -> None:
        self.used = False

    def __call__(self, obj: Any) -> Any:
        if isinstance(obj, (set, frozenset)) and len(obj) > 1:
            items = list(obj)
            if any(_hash_varies(v) for v in items):
                self.used = True
                return iter(items[::-1])
        return iter(obj)


def _fingerprint(value: Any) -> Any:
    import numpy as np

    if isinstance(value, np.ndarray):
        if value.dtype == object:
            return ("array", value.shape, tuple(_fingerprint(v) for v in value.flat))
        return ("array", value.dtype.str, value.shape, value.tobytes())
    if isinstance(value, (list, tuple)):
        return (type(value).__name__, tuple(_fingerprint(v) for v in value))
    if isinstance(value, dict):
        return ("dict", tuple((repr(k), _fingerprint(v)) for k, v in value.items()))
    if isinstance(value, (set, frozenset)):
        return ("set", tuple(sorted(repr(v) for v in value)))
    if value is None or isinstance(value, (int, float, complex, str, bytes, np.generic)):
        return repr(value)
    return ("object", id(value))  # functions, restricted modules: by identity


def _module_state(ns: dict[str, Any], base: set[str]) -> dict[str, Any]:
    try:
        return {k: _fingerprint(v) for k, v in ns.items() if k not in base}
    except RecursionError:
        return {k: ("object", id(v)) for k, v in ns.items() if k not in base}


def _digest(outs: Any, rewards: Any) -> str:
    import numpy as np

    h = hashlib.sha256()
    for out in outs:
        h.update(np.ascontiguousarray(out, dtype=np.float64).tobytes())
    h.update(np.asarray(rewards, dtype=np.float64).tobytes())
    return h.hexdigest()


def outputs(request: dict[str, Any]) -> dict[str, Any]:
    """Compute the pair on the request's states only (the second-hash-seed run).

    Args:
        request: ``code`` and ``states``.

    Returns:
        ``{"phase": "outputs", "digest": ...}`` (the same digest :func:`validate`
        reports for the same results), or ``{"phase": "outputs", "error": ...}``.
    """
    import numpy as np

    from lesr_torchrl.codegen.sandbox import as_reward, as_vector, exec_module

    try:
        ns = exec_module(request["code"])
        f, g = ns["revise_state"], ns["intrinsic_reward"]
        states = np.asarray(request["states"], dtype=np.float64)
        outs = [as_vector(f(s.copy())) for s in states]
        rewards = [as_reward(g(u.copy())) for u in outs]
    except BaseException as err:  # any failure here is a difference from the main run
        return {"phase": "outputs", "error": f"{type(err).__name__}: {str(err)[:200]}"}
    return {"phase": "outputs", "digest": _digest(outs, rewards)}


def validate(request: dict[str, Any], emit: Any) -> None:
    """Load and validate generated code; call ``emit(dict)`` for each result line.

    Args:
        request: ``code``, ``states`` (list of lists), ``source_dim``,
            ``max_call_us``, ``reward_bound``, ``prefix_rtol``, ``prefix_atol``,
            ``phase_timeout_s``.
        emit: receives the ``main`` result, then (when the code passed) the ``extra``
            result.
    """
    import numpy as np

    from lesr_torchrl.codegen.sandbox import LOADER_NAMES, as_reward, as_vector, exec_module
    from lesr_torchrl.codegen.types import CodeRejected

    global _LINE_MAP
    _LINE_MAP = tuple(int(x) for x in request.get("line_map") or ())
    code = request["code"]
    lines = code.splitlines()
    states = np.asarray(request["states"], dtype=np.float64)
    n, d = states.shape
    bound = float(request["reward_bound"])
    rtol, atol = float(request["prefix_rtol"]), float(request["prefix_atol"])
    max_us = float(request["max_call_us"])

    try:
        ns = exec_module(code)
    except CodeRejected as err:
        raise _Reject(err.reason, "static") from None
    except MemoryError:
        raise _Reject("loading the module ran out of memory", "memory") from None
    except Exception as err:
        raise _Reject(
            f"loading the module raised {_describe(err, lines)}; module-level code may only "
            "define constants and functions",
            "load",
        ) from None
    f, g = ns["revise_state"], ns["intrinsic_reward"]
    module_state = _module_state(ns, LOADER_NAMES)
    timeout = float(request.get("phase_timeout_s", 1.0))

    probes = sorted({0, n - 1})  # states the uninitialised-memory probe runs on
    _uninitialised(f, "revise_state", [(f"state {i} of {n}", states[i]) for i in probes], lines)

    # Pass 1: in order, timed.
    outs: list[np.ndarray] = []
    f_us: list[float] = []
    length = None
    for i in range(n):
        s = states[i].copy()
        where = f"state {i} of {n} (s = {_fmt_state(states[i])})"
        t0 = time.perf_counter()
        raw = _call(f, s, "revise_state", where, lines)
        f_us.append((time.perf_counter() - t0) * 1e6)
        if i == 7 and min(f_us) > 3 * max_us:  # clearly too slow: no need for 64 calls
            _check_time("revise_state", f_us, max_us)
        try:
            out = as_vector(raw)
        except ValueError as err:
            raise _Reject(f"revise_state {err} on {where}") from None
        if out.ndim != 1:
            raise _Reject(
                f"revise_state returned an array of shape {out.shape} on {where}; it must "
                "return a 1-D array: np.concatenate([s, features])"
            )
        if not np.array_equal(s, states[i]):
            k = _first_bad(s != states[i])
            raise _Reject(
                f"revise_state modifies its input in place (s[{k}] changed from "
                f"{states[i][k]:.6g} to {s[k]:.6g} on {where}); work on a copy: "
                "`s = np.array(s, dtype=float)`"
            )
        if out.shape[0] < d:
            raise _Reject(
                f"revise_state returned {out.shape[0]} values on {where}, fewer than the "
                f"{d} source dimensions; return the source state followed by the extra "
                "features: np.concatenate([s, features])"
            )
        if out.shape[0] > _MAX_FEATURE_DIM:
            raise _Reject(
                f"revise_state returned {out.shape[0]} values (limit {_MAX_FEATURE_DIM}); "
                "return a compact set of features"
            )
        if length is None:
            length = out.shape[0]
        elif out.shape[0] != length:
            raise _Reject(
                f"revise_state returned {out.shape[0]} values on {where} but {length} on "
                "state 0; it must return the same number of features for every state"
            )
        bad = ~np.isfinite(out)
        if bad.any():
            k = _first_bad(bad)
            part = "source entry" if k < d else f"feature {k - d} (entry"
            tail = "" if k < d else ")"
            raise _Reject(
                f"revise_state returned {out[k]} in {part} {k}{tail} on {where}: every "
                "output must be finite on real states (guard divisions and logs, e.g. "
                "x / (norm + 1e-8), np.log(x + 1e-8), clip arguments of arcsin/arccos)"
            )
        if not np.allclose(out[:d], states[i], rtol=rtol, atol=atol):
            k = _first_bad(~np.isclose(out[:d], states[i], rtol=rtol, atol=atol))
            raise _Reject(
                f"the first {d} entries of revise_state's output must equal the input "
                f"state s, but entry {k} is {out[k]:.6g} instead of {states[i][k]:.6g} on "
                f"{where}; put s first: np.concatenate([s, features])"
            )
        outs.append(out)
    labels = [f"state {i} of {n} (s = {_fmt_state(states[i])})" for i in range(n)]
    _check_time("revise_state", f_us, max_us, lambda i: _timed(f, states[i].copy()), labels)

    rewards: list[float] = []
    g_us: list[float] = []
    for i, u in enumerate(outs):
        where = f"state {i} of {n} (updated_s = revise_state(s) with s = {_fmt_state(states[i])})"
        arg = u.copy()
        t0 = time.perf_counter()
        raw = _call(g, arg, "intrinsic_reward", where, lines)
        g_us.append((time.perf_counter() - t0) * 1e6)
        if i == 7 and min(g_us) > 3 * max_us:
            _check_time("intrinsic_reward", g_us, max_us)
        try:
            r = as_reward(raw)
        except ValueError as err:
            raise _Reject(f"intrinsic_reward {err} on {where}") from None
        if not np.isfinite(r):
            raise _Reject(
                f"intrinsic_reward returned {r} on {where}; it must be finite on real "
                "states (guard divisions and logs)"
            )
        if abs(r) > bound:
            raise _Reject(
                f"intrinsic_reward returned {r:.6g} on {where}; |r| must be at most "
                f"{bound:g}: scale it down or squash it (e.g. np.tanh)"
            )
        if not np.array_equal(arg, u):
            raise _Reject(
                f"intrinsic_reward modifies its input in place on {where}; work on a copy"
            )
        rewards.append(r)
    _check_time("intrinsic_reward", g_us, max_us, lambda i: _timed(g, outs[i].copy()), labels)
    _uninitialised(g, "intrinsic_reward", [(f"state {i} of {n}", outs[i]) for i in probes], lines)

    # Pass 2: the same states in reverse order must give the same results (purity),
    # with sets of strings iterated the other way round (their order is the hash seed's).
    reversed_sets = _ReversedSets()
    ns["_getiter_"] = reversed_sets
    for i in reversed(range(n)):
        where = f"state {i} of {n}"
        again = as_vector(_call(f, states[i].copy(), "revise_state", where, lines))
        if again.shape != outs[i].shape or not np.array_equal(again, outs[i]):
            k = 0
            if again.shape == outs[i].shape:
                k = _first_bad(again != outs[i])
            if reversed_sets.used:
                raise _Reject(_set_order_reason("revise_state", where))
            raise _Reject(
                f"revise_state is not deterministic: called again on {where} (after "
                f"other states) it gave a different result (entry {k}). It must be a "
                "pure function of s: no randomness and no state kept between calls. A "
                "'previous state' kept between calls breaks under batched envs and "
                "across episodes, because the function is called on states of many "
                "environments and episodes in any order."
            )
        r2 = as_reward(_call(g, outs[i].copy(), "intrinsic_reward", where, lines))
        if r2 != rewards[i]:
            if reversed_sets.used:
                raise _Reject(_set_order_reason("intrinsic_reward", where))
            raise _Reject(
                f"intrinsic_reward is not deterministic: called again on {where} it gave "
                f"{r2:.6g} instead of {rewards[i]:.6g}. It must be a pure function of "
                "updated_s: no randomness and no state kept between calls (a 'previous "
                "state' breaks under batched envs and across episodes)."
            )

    ns["_getiter_"] = iter
    assert length is not None

    # Edge states: odd results are warnings, but a hang or a slow call is a rejection
    # (training meets such states too).
    warnings, edge_us = _edge_states(f, g, states, d, length, bound, timeout, max_us)

    changed = [k for k, v in _module_state(ns, LOADER_NAMES).items() if module_state.get(k) != v]
    if changed:
        raise _Reject(
            f"the functions changed the module-level variable `{changed[0]}` while being "
            "called. They must keep no state between calls: a 'previous state', counter, "
            "cache or history in a module-level variable breaks under batched envs and "
            "across episodes. Compute every feature from the argument alone."
        )

    f_med, g_med = float(np.median(f_us)), float(np.median(g_us))
    f_max, g_max = max(f_us + edge_us[0]), max(g_us + edge_us[1])
    emit(
        {
            "phase": "main",
            "ok": True,
            "feature_dim": int(length),
            "revise_state_us": f_med,
            "intrinsic_reward_us": g_med,
            "revise_state_max_us": f_max,
            "intrinsic_reward_max_us": g_max,
            "digest": _digest(outs, rewards),
            "warnings": warnings,
        }
    )

    # Optional phase under an interval timer.
    batched = False
    extra_warnings: list[str] = []
    with _timer(timeout):
        try:
            batched = _is_batched(f, g, states, np.stack(outs), np.asarray(rewards))
        except _PhaseTimeout:
            extra_warnings.append("the batched call (a 2-D array of states) took too long")
    emit({"phase": "extra", "batched": bool(batched), "warnings": extra_warnings})


def _set_order_reason(name: str, where: str) -> str:
    return (
        f"{name} depends on the iteration order of a set of strings (called again on "
        f"{where} with the set iterated in another order, it gave a different result). "
        "That order depends on the process's hash seed, which differs between the "
        "checker and every training process; iterate a list or tuple, or sorted(the_set)."
    )


class _timer:  # noqa: N801 - used as a context manager
    def __init__(self, seconds: float):
        self.seconds = seconds

    def __enter__(self) -> None:
        def _fire(signum: int, frame: Any) -> None:
            raise _PhaseTimeout()

        signal.signal(signal.SIGALRM, _fire)
        signal.setitimer(signal.ITIMER_REAL, self.seconds)

    def __exit__(self, *exc: Any) -> None:
        signal.setitimer(signal.ITIMER_REAL, 0)


def _is_batched(f: Any, g: Any, states: Any, outs: Any, rewards: Any) -> bool:
    import numpy as np

    from lesr_torchrl.codegen.sandbox import as_vector

    batch = states.copy()
    try:
        fb = as_vector(f(batch))
        if fb.shape != outs.shape or not np.allclose(fb, outs, rtol=1e-6, atol=1e-9):
            return False
        if not np.array_equal(batch, states):
            return False
        gb = as_vector(g(outs.copy()))
        if gb.size != rewards.size or gb.shape[0] != rewards.size:
            return False
        return bool(np.allclose(gb.reshape(-1), rewards, rtol=1e-6, atol=1e-9))
    except _PhaseTimeout:
        raise
    except BaseException:
        return False  # per-row code often indexes s[i] as a scalar; that is fine


def _edge_problem(name: str, raw: Any, label: str, length: int, bound: float) -> list[str]:
    import numpy as np

    from lesr_torchrl.codegen.sandbox import as_vector

    if name == "intrinsic_reward":
        r = raw
        if not np.isfinite(r) or abs(r) > bound:
            return [f"intrinsic_reward gives {r:.6g} on {label}"]
        return []
    out = as_vector(raw)
    if out.ndim != 1 or out.shape[0] != length:
        return [f"revise_state returns {out.shape} on {label}"]
    if not np.isfinite(out).all():
        k = int(np.flatnonzero(~np.isfinite(out))[0])
        return [f"revise_state gives {out[k]} in entry {k} on {label}"]
    return []


def _edge_states(
    f: Any,
    g: Any,
    states: Any,
    d: int,
    length: int,
    bound: float,
    timeout: float,
    max_us: float,
) -> tuple[list[str], tuple[list[float], list[float]]]:
    """Run the pair on edge states: warnings for odd results, rejection for a hang.

    Returns:
        The warnings and the per-call times in microseconds ``(revise_state,
        intrinsic_reward)``.
    """
    import numpy as np

    from lesr_torchrl.codegen.sandbox import as_reward, as_vector

    scale = np.abs(states).max(axis=0) + 1.0
    edges = {
        "the all-zeros state": np.zeros(d),
        "a large state (10x the largest magnitude seen per dimension)": 10.0 * scale,
        "a large negative state": -10.0 * scale,
    }
    found: list[str] = []
    times: tuple[list[float], list[float]] = ([], [])
    for label, s in edges.items():
        measured: list[tuple[str, Any, Any, float]] = []
        name = "revise_state"
        try:
            with _timer(timeout):
                t0 = time.perf_counter()
                raw = f(s.copy())
                measured.append((name, f, s, (time.perf_counter() - t0) * 1e6))
                problems = _edge_problem(name, raw, label, length, bound)
                found.extend(problems)
                if not problems:
                    out = as_vector(raw)
                    name = "intrinsic_reward"
                    t0 = time.perf_counter()
                    raw = g(out.copy())
                    measured.append((name, g, out, (time.perf_counter() - t0) * 1e6))
                    found.extend(_edge_problem(name, as_reward(raw), label, length, bound))
        except _PhaseTimeout:
            raise _Reject(
                f"{name} did not finish within {timeout:g} s on {label} (s = "
                f"{_fmt_state(s)}): every state training can meet must be handled in a "
                "few milliseconds; a loop whose length depends on the values (a `while` "
                "that never ends on large or zero values) is the usual cause",
                "timeout",
            ) from None
        except BaseException as err:
            found.append(f"{type(err).__name__} on {label}: {str(err)[:120]}")
        for fname, fn, arg, us in measured:
            times[0 if fname == "revise_state" else 1].append(us)
            if us > max_us:
                try:
                    with _timer(timeout):
                        us = min(us, *(_timed(fn, arg.copy()) for _ in range(2)))
                except _PhaseTimeout:
                    pass
                _check_time(fname, [us], max_us, labels=[label])
    return found, times


def main() -> int:
    """Entry point of the child process (stdin: one JSON request; stdout: JSON lines)."""
    out = sys.stdout

    def emit(obj: dict[str, Any]) -> None:
        out.write(json.dumps(obj) + "\n")
        out.flush()

    request = json.loads(sys.stdin.read())
    sys.stdin.close()
    import warnings

    import numpy as np

    import lesr_torchrl.codegen.sandbox  # noqa: F401 - import before the limits apply
    import lesr_torchrl.codegen.static  # noqa: F401

    np.seterr(all="ignore")  # NaN/inf are reported by the checks, not as warnings
    warnings.simplefilter("ignore")  # stderr is for the worker's own failures
    _set_limits(float(request["memory_mb"]), float(request["cpu_s"]))
    emit({"phase": "start"})  # from here on, a failure is the generated code's
    if request.get("mode") == "outputs":
        emit(outputs(request))
        out.flush()
        os._exit(0)
    try:
        validate(request, emit)
    except _Reject as err:
        emit({"phase": "main", "ok": False, "stage": err.stage, "reason": err.reason})
    except _PhaseTimeout:
        emit({"phase": "main", "ok": False, "stage": "timeout", "reason": "timed out"})
    except MemoryError:
        emit(
            {
                "phase": "main",
                "ok": False,
                "stage": "memory",
                "reason": "the code ran out of memory; build only small arrays",
            }
        )
    except BaseException as err:  # anything else is a failure of the code, reported as such
        emit(
            {
                "phase": "main",
                "ok": False,
                "stage": "validate",
                "reason": f"the code raised {type(err).__name__}: {str(err)[:200]}",
            }
        )
    out.flush()
    os._exit(0)  # skip interpreter teardown (and any finalizer the code left behind)


if __name__ == "__main__":
    sys.exit(main())

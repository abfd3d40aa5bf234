"""The child process that runs generated code: ``python -m lesr_torchrl.codegen._worker``.

It imports numpy and RestrictedPython only (no torch), reads one JSON request on
stdin (the code, the real source states, the limits), sets its own memory, CPU and
file-size limits, loads the code restricted and validates it. It writes JSON lines
on stdout: first the verdict of the required checks (``"phase": "main"``), flushed
at once, then the optional facts (``"phase": "extra"``: batched flag, edge-state
warnings). A child killed during the optional phase therefore still yields a
verdict. The parent treats every byte from here as untrusted data.
"""

from __future__ import annotations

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


def _code_line(code_lines: list[str], tb: Any) -> str:
    from lesr_torchrl.codegen.sandbox import GENERATED_FILENAME

    lineno = None
    for frame, line in traceback.walk_tb(tb):
        if frame.f_code.co_filename == GENERATED_FILENAME:
            lineno = line
    if lineno is None:
        return ""
    text = code_lines[lineno - 1].strip() if 1 <= lineno <= len(code_lines) else ""
    return f" at line {lineno} (`{text[:80]}`)"


def _fmt_state(s: Any) -> str:
    import numpy as np

    return np.array2string(np.asarray(s), precision=3, separator=", ", max_line_width=10_000)


def _describe(err: BaseException, code_lines: list[str]) -> str:
    msg = str(err)
    if len(msg) > 200:
        msg = msg[:197] + "..."
    return f"{type(err).__name__}: {msg}{_code_line(code_lines, err.__traceback__)}"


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
        raise _Reject(f"{name} raised {_describe(err, code_lines)} on {where}") from None


def _first_bad(mask: Any) -> int:
    import numpy as np

    return int(np.flatnonzero(mask)[0])


def _check_time(name: str, times_us: list[float], max_us: float) -> None:
    import numpy as np

    med = float(np.median(times_us))
    if med > max_us:
        raise _Reject(
            f"{name} takes {med / 1000:.2f} ms per call (median over {len(times_us)} "
            f"states; the limit is {max_us / 1000:g} ms): it runs every env step, so "
            "vectorize with numpy instead of Python loops and avoid large intermediate arrays"
        )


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

    from lesr_torchrl.codegen.sandbox import as_reward, as_vector, exec_module
    from lesr_torchrl.codegen.types import CodeRejected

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
    _check_time("revise_state", f_us, max_us)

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
    _check_time("intrinsic_reward", g_us, max_us)

    # Pass 2: the same states in reverse order must give the same results (purity).
    for i in reversed(range(n)):
        where = f"state {i} of {n}"
        again = as_vector(_call(f, states[i].copy(), "revise_state", where, lines))
        if again.shape != outs[i].shape or not np.array_equal(again, outs[i]):
            k = 0
            if again.shape == outs[i].shape:
                k = _first_bad(again != outs[i])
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
            raise _Reject(
                f"intrinsic_reward is not deterministic: called again on {where} it gave "
                f"{r2:.6g} instead of {rewards[i]:.6g}. It must be a pure function of "
                "updated_s: no randomness and no state kept between calls (a 'previous "
                "state' breaks under batched envs and across episodes)."
            )

    f_med, g_med = float(np.median(f_us)), float(np.median(g_us))
    assert length is not None
    emit(
        {
            "phase": "main",
            "ok": True,
            "feature_dim": int(length),
            "revise_state_us": f_med,
            "intrinsic_reward_us": g_med,
        }
    )

    # Optional phases, each under an interval timer.
    timeout = float(request.get("phase_timeout_s", 1.0))
    batched = False
    warnings: list[str] = []
    with _timer(timeout):
        try:
            batched = _is_batched(f, g, states, np.stack(outs), np.asarray(rewards))
        except _PhaseTimeout:
            warnings.append("the batched call (a 2-D array of states) took too long")
    with _timer(timeout):
        try:
            warnings.extend(_edge_warnings(f, g, states, d, length, bound))
        except _PhaseTimeout:
            warnings.append("the edge-state checks took too long")
    emit({"phase": "extra", "batched": bool(batched), "warnings": warnings})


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


def _edge_warnings(f: Any, g: Any, states: Any, d: int, length: int, bound: float) -> list[str]:
    import numpy as np

    from lesr_torchrl.codegen.sandbox import as_reward, as_vector

    scale = np.abs(states).max(axis=0) + 1.0
    edges = {
        "the all-zeros state": np.zeros(d),
        "a large state (10x the largest magnitude seen per dimension)": 10.0 * scale,
        "a large negative state": -10.0 * scale,
    }
    found: list[str] = []
    for label, s in edges.items():
        try:
            out = as_vector(f(s.copy()))
            if out.ndim != 1 or out.shape[0] != length:
                found.append(f"revise_state returns {out.shape} on {label}")
                continue
            if not np.isfinite(out).all():
                k = int(np.flatnonzero(~np.isfinite(out))[0])
                found.append(f"revise_state gives {out[k]} in entry {k} on {label}")
                continue
            r = as_reward(g(out.copy()))
            if not np.isfinite(r) or abs(r) > bound:
                found.append(f"intrinsic_reward gives {r:.6g} on {label}")
        except _PhaseTimeout:
            raise
        except BaseException as err:
            found.append(f"{type(err).__name__} on {label}: {str(err)[:120]}")
    return found


def main() -> int:
    """Entry point of the child process (stdin: one JSON request; stdout: JSON lines)."""
    out = sys.stdout

    def emit(obj: dict[str, Any]) -> None:
        out.write(json.dumps(obj) + "\n")
        out.flush()

    request = json.loads(sys.stdin.read())
    sys.stdin.close()
    import numpy as np

    import lesr_torchrl.codegen.sandbox  # noqa: F401 - import before the limits apply

    np.seterr(all="ignore")  # NaN/inf are reported by the checks, not as warnings
    _set_limits(float(request["memory_mb"]), float(request["cpu_s"]))
    emit({"phase": "start"})  # from here on, a failure is the generated code's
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

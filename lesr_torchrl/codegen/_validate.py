"""Validation of generated code on real states, in the checker's child process.

:func:`validate` loads the code restricted and runs the pair on the task's real
states in the form training hands them over (float32 values in float64;
``intrinsic_reward`` on the joint state with float32 features,
:mod:`~lesr_torchrl.codegen._order`): in order and timed, then again in reverse order
for purity, then after a few hundred other calls and in a shuffled order (the same
bits, whatever came before); on edge states (zeros, large values: odd results are
warnings, a hang or a slow call a rejection), and finally, under a timer, on the whole
batch (the batched flag). Outputs are judged as training casts them (features finite
in float32). Every message says what was returned, on which state, and what to return
instead. Imported by the child only (numpy, no torch).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from lesr_torchrl._inert import quoted
from lesr_torchrl.codegen._calls import (
    PhaseTimeout,
    Reject,
    StateLabel,
    call,
    check_time,
    describe,
    finish_leftovers,
    fmt_state,
    set_line_map,
    timed,
    timer,
)
from lesr_torchrl.codegen._order import as_training_states, joint_state, order_pass
from lesr_torchrl.codegen._probes import (
    ReversedSets,
    digest,
    module_state,
    set_order_reason,
    uninitialised,
)
from lesr_torchrl.codegen.convert import as_reward, as_vector
from lesr_torchrl.codegen.sandbox import LOADER_NAMES, exec_module
from lesr_torchrl.codegen.types import CodeRejected

__all__ = ["validate"]

_MAX_FEATURE_DIM = 4096  # a representation longer than this is a bug, not a feature set
_F32_MAX = float(np.finfo(np.float32).max)  # training casts features to float32


def _first_bad(mask: Any) -> int:
    return int(np.flatnonzero(mask)[0])


def validate(request: dict[str, Any], emit: Any) -> None:
    """Load and validate generated code; call ``emit(dict)`` for each result line.

    Args:
        request: ``code``, ``states`` (list of lists), ``source_dim``,
            ``max_call_us``, ``reward_bound``, ``prefix_rtol``, ``prefix_atol``,
            ``phase_timeout_s``.
        emit: receives the ``main`` result, then (when the code passed) the ``extra``
            result.
    """
    set_line_map(tuple(int(x) for x in request.get("line_map") or ()))
    code = request["code"]
    lines = code.splitlines()
    states = as_training_states(request["states"])
    n, d = states.shape
    bound = float(request["reward_bound"])
    rtol, atol = float(request["prefix_rtol"]), float(request["prefix_atol"])
    max_us = float(request["max_call_us"])

    ns = _load(code, lines)
    f, g = ns["revise_state"], ns["intrinsic_reward"]
    state_before = module_state(ns, LOADER_NAMES)
    timeout = float(request.get("phase_timeout_s", 1.0))

    probes = sorted({0, n - 1})  # states the uninitialised-memory probe runs on
    uninitialised(f, "revise_state", [(f"state {i} of {n}", states[i]) for i in probes], lines)

    outs, f_us, length = _revise_pass(f, states, lines, rtol, atol, max_us)
    labels = [StateLabel(f"state {i} of {n} (s = {{}})", states[i]) for i in range(n)]
    check_time("revise_state", f_us, max_us, lambda i: timed(f, states[i].copy()), labels)

    # intrinsic_reward's argument as training builds it: s, then the float32 features.
    joints = [joint_state(states[i], outs[i], d) for i in range(n)]
    rewards, g_us = _reward_pass(g, joints, states, lines, bound, max_us)
    check_time("intrinsic_reward", g_us, max_us, lambda i: timed(g, joints[i].copy()), labels)
    uninitialised(g, "intrinsic_reward", [(f"state {i} of {n}", joints[i]) for i in probes], lines)

    _repeat_pass(ns, f, g, states, outs, joints, rewards, lines)
    assert length is not None

    # Edge states: odd results are warnings, but a hang or a slow call is a rejection
    # (training meets such states too).
    warnings, edge_us = _edge_states(f, g, states, d, length, bound, timeout, max_us)

    # The same bits after a few hundred other calls and in a shuffled order.
    first = [("ok", outs[i].tobytes() + np.float64(rewards[i]).tobytes()) for i in range(n)]
    per_state_us = float(np.median(f_us)) + float(np.median(g_us))
    order_pass(f, g, states, first, d, per_state_us, max(timeout, 1.0))

    finish_leftovers(timeout)
    changed = [k for k, v in module_state(ns, LOADER_NAMES).items() if state_before.get(k) != v]
    if changed:
        raise Reject(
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
            "digest": digest(first),
            "warnings": warnings,
        }
    )

    # Optional phase under an interval timer.
    batched = False
    extra_warnings: list[str] = []
    with timer(timeout):
        try:
            batched = _is_batched(f, g, states, np.stack(outs), np.stack(joints), rewards)
        except PhaseTimeout:
            extra_warnings.append("the batched call (a 2-D array of states) took too long")
    emit({"phase": "extra", "batched": bool(batched), "warnings": extra_warnings})


def _load(code: str, lines: list[str]) -> dict[str, Any]:
    """The module namespace, loaded restricted; a failure to load is a rejection."""
    try:
        return exec_module(code)
    except CodeRejected as err:
        raise Reject(err.reason, err.stage) from None
    except MemoryError:
        raise Reject("loading the module ran out of memory", "memory") from None
    except Exception as err:
        raise Reject(
            f"loading the module raised {describe(err, lines)}; module-level code may only "
            "define constants and functions",
            "load",
        ) from None


def _revise_pass(
    f: Any, states: np.ndarray, lines: list[str], rtol: float, atol: float, max_us: float
) -> tuple[list[np.ndarray], list[float], int | None]:
    """Pass 1: ``revise_state`` on every state in order, timed, each output judged.

    Returns:
        The outputs, the per-call times in microseconds, and the output length.
    """
    n, d = states.shape
    outs: list[np.ndarray] = []
    f_us: list[float] = []
    length = None
    for i in range(n):
        s = states[i].copy()
        where = StateLabel(f"state {i} of {n} (s = {{}})", states[i])
        t0 = time.perf_counter()
        raw = call(f, s, "revise_state", where, lines)
        f_us.append((time.perf_counter() - t0) * 1e6)
        if i == 7 and min(f_us) > 3 * max_us:  # clearly too slow: no need for 64 calls
            check_time("revise_state", f_us, max_us)
        try:
            out = as_vector(raw)
        except ValueError as err:
            raise Reject(f"revise_state {err} on {where}") from None
        if out.ndim != 1:
            raise Reject(
                f"revise_state returned an array of shape {out.shape} on {where}; it must "
                "return a 1-D array: np.concatenate([s, features])"
            )
        if not np.array_equal(s, states[i]):
            k = _first_bad(s != states[i])
            raise Reject(
                f"revise_state modifies its input in place (s[{k}] changed from "
                f"{states[i][k]:.6g} to {s[k]:.6g} on {where}); work on a copy: "
                "`s = np.array(s, dtype=float)`"
            )
        if out.shape[0] < d:
            raise Reject(
                f"revise_state returned {out.shape[0]} values on {where}, fewer than the "
                f"{d} source dimensions; return the source state followed by the extra "
                "features: np.concatenate([s, features])"
            )
        if out.shape[0] > _MAX_FEATURE_DIM:
            raise Reject(
                f"revise_state returned {out.shape[0]} values (limit {_MAX_FEATURE_DIM}); "
                "return a compact set of features"
            )
        if length is None:
            length = out.shape[0]
        elif out.shape[0] != length:
            raise Reject(
                f"revise_state returned {out.shape[0]} values on {where} but {length} on "
                "state 0; it must return the same number of features for every state"
            )
        bad = ~(np.abs(out) <= _F32_MAX)  # NaN, inf, and beyond float32's range
        if bad.any():
            k = _first_bad(bad)
            part = "source entry" if k < d else f"feature {k - d} (entry"
            tail = "" if k < d else ")"
            cast = ""
            if np.isfinite(out[k]):
                kind = getattr(raw, "dtype", None)
                cast = (
                    f" (finite{f' as {kind}' if kind is not None else ''}, but inf as "
                    "float32, the dtype training casts features to)"
                )
            raise Reject(
                f"revise_state returned {out[k]:.6g} in {part} {k}{tail}{cast} on {where}: "
                "every output must be finite on real states, in float32 as training "
                "uses it (guard divisions and logs, e.g. x / (norm + 1e-8), "
                "np.log(x + 1e-8), clip arguments of arcsin/arccos)"
            )
        if not np.allclose(out[:d], states[i], rtol=rtol, atol=atol):
            k = _first_bad(~np.isclose(out[:d], states[i], rtol=rtol, atol=atol))
            raise Reject(
                f"the first {d} entries of revise_state's output must equal the input "
                f"state s, but entry {k} is {out[k]:.6g} instead of {states[i][k]:.6g} on "
                f"{where}; put s first: np.concatenate([s, features])"
            )
        outs.append(out)
    return outs, f_us, length


def _reward_pass(
    g: Any,
    outs: list[np.ndarray],
    states: np.ndarray,
    lines: list[str],
    bound: float,
    max_us: float,
) -> tuple[list[float], list[float]]:
    """``intrinsic_reward`` on every joint state of pass 1 (as training builds it),
    timed, each reward judged.

    Returns:
        The rewards and the per-call times in microseconds.
    """
    n = states.shape[0]
    rewards: list[float] = []
    g_us: list[float] = []
    for i, u in enumerate(outs):
        where = StateLabel(
            f"state {i} of {n} (updated_s = revise_state(s) with s = {{}})", states[i]
        )
        arg = u.copy()
        t0 = time.perf_counter()
        raw = call(g, arg, "intrinsic_reward", where, lines)
        g_us.append((time.perf_counter() - t0) * 1e6)
        if i == 7 and min(g_us) > 3 * max_us:
            check_time("intrinsic_reward", g_us, max_us)
        try:
            r = as_reward(raw)
        except ValueError as err:
            raise Reject(f"intrinsic_reward {err} on {where}") from None
        if not np.isfinite(r):
            raise Reject(
                f"intrinsic_reward returned {r} on {where}; it must be finite on real "
                "states (guard divisions and logs)"
            )
        if abs(r) > bound:
            kind = getattr(raw, "dtype", None)
            shown = "" if kind is None else f" as {kind}"
            if kind is not None and kind.kind == "u":
                shown += " (an unsigned integer wraps around below 0)"
            raise Reject(
                f"intrinsic_reward returned {r:.6g}{shown} on {where}; |r| must be at most "
                f"{bound:g}: scale it down or squash it (e.g. np.tanh)"
            )
        if not np.array_equal(arg, u):
            raise Reject(f"intrinsic_reward modifies its input in place on {where}; work on a copy")
        rewards.append(r)
    return rewards, g_us


def _repeat_pass(
    ns: dict[str, Any],
    f: Any,
    g: Any,
    states: np.ndarray,
    outs: list[np.ndarray],
    joints: list[np.ndarray],
    rewards: list[float],
    lines: list[str],
) -> None:
    """Pass 2: the same states in reverse order must give the same results (purity),
    with sets of strings iterated the other way round (their order is the hash seed's)."""
    n = states.shape[0]
    reversed_sets = ReversedSets()
    ns["_getiter_"] = reversed_sets
    for i in reversed(range(n)):
        where = f"state {i} of {n}"
        again = as_vector(call(f, states[i].copy(), "revise_state", where, lines))
        if again.shape != outs[i].shape or not np.array_equal(again, outs[i]):
            k = 0
            if again.shape == outs[i].shape:
                k = _first_bad(again != outs[i])
            if reversed_sets.used:
                raise Reject(set_order_reason("revise_state", where))
            raise Reject(
                f"revise_state is not deterministic: called again on {where} (after "
                f"other states) it gave a different result (entry {k}). It must be a "
                "pure function of s: no randomness and no state kept between calls. A "
                "'previous state' kept between calls breaks under batched envs and "
                "across episodes, because the function is called on states of many "
                "environments and episodes in any order."
            )
        r2 = as_reward(call(g, joints[i].copy(), "intrinsic_reward", where, lines))
        if r2 != rewards[i]:
            if reversed_sets.used:
                raise Reject(set_order_reason("intrinsic_reward", where))
            raise Reject(
                f"intrinsic_reward is not deterministic: called again on {where} it gave "
                f"{r2:.6g} instead of {rewards[i]:.6g}. It must be a pure function of "
                "updated_s: no randomness and no state kept between calls (a 'previous "
                "state' breaks under batched envs and across episodes)."
            )

    ns["_getiter_"] = iter


def _is_batched(f: Any, g: Any, states: Any, outs: Any, joints: Any, rewards: Any) -> bool:
    batch = states.copy()
    rewards = np.asarray(rewards)
    try:
        fb = as_vector(f(batch))
        if fb.shape != outs.shape or not np.allclose(fb, outs, rtol=1e-6, atol=1e-9):
            return False
        if not np.array_equal(batch, states):
            return False
        gb = as_vector(g(joints.copy()))
        if gb.size != rewards.size or gb.shape[0] != rewards.size:
            return False
        return bool(np.allclose(gb.reshape(-1), rewards, rtol=1e-6, atol=1e-9))
    except PhaseTimeout:
        raise
    except BaseException:
        return False  # per-row code often indexes s[i] as a scalar; that is fine


def _edge_problem(name: str, raw: Any, label: str, length: int, bound: float) -> list[str]:
    if name == "intrinsic_reward":
        r = raw
        if not np.isfinite(r) or abs(r) > bound:
            return [f"intrinsic_reward gives {r:.6g} on {label}"]
        return []
    out = as_vector(raw)
    if out.ndim != 1 or out.shape[0] != length:
        return [f"revise_state returns {out.shape} on {label}"]
    if not (np.abs(out) <= _F32_MAX).all():
        k = int(np.flatnonzero(~(np.abs(out) <= _F32_MAX))[0])
        return [f"revise_state gives {out[k]:.6g} in entry {k} on {label} (not finite in float32)"]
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
    scale = np.minimum(10.0 * (np.abs(states).max(axis=0) + 1.0), _F32_MAX)
    edges = {  # in training's form too: float32 values
        "the all-zeros state": np.zeros(d),
        "a large state (10x the largest magnitude seen per dimension)": as_training_states(scale),
        "a large negative state": as_training_states(-scale),
    }
    found: list[str] = []
    times: tuple[list[float], list[float]] = ([], [])
    for label, s in edges.items():
        measured: list[tuple[str, Any, Any, float]] = []
        name = "revise_state"
        try:
            with timer(timeout):
                t0 = time.perf_counter()
                raw = f(s.copy())
                measured.append((name, f, s, (time.perf_counter() - t0) * 1e6))
                problems = _edge_problem(name, raw, label, length, bound)
                found.extend(problems)
                if not problems:
                    u = joint_state(s, as_vector(raw), d)
                    name = "intrinsic_reward"
                    t0 = time.perf_counter()
                    raw = g(u.copy())
                    measured.append((name, g, u, (time.perf_counter() - t0) * 1e6))
                    found.extend(_edge_problem(name, as_reward(raw), label, length, bound))
        except PhaseTimeout:
            raise Reject(
                f"{name} did not finish within {timeout:g} s on {label} (s = "
                f"{fmt_state(s)}): every state training can meet must be handled in a "
                "few milliseconds; a loop whose length depends on the values (a `while` "
                "that never ends on large or zero values) is the usual cause",
                "timeout",
            ) from None
        except BaseException as err:
            found.append(f"{type(err).__name__} on {label}: {quoted(str(err), 120)}")
        for fname, fn, arg, us in measured:
            times[0 if fname == "revise_state" else 1].append(us)
            if us > max_us:
                try:
                    with timer(timeout):
                        us = min(us, *(timed(fn, arg.copy()) for _ in range(2)))
                except PhaseTimeout:
                    pass
                check_time(fname, [us], max_us, labels=[label])
    return found, times

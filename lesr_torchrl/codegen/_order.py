"""The pair as training calls it, and whether its results depend on the calls before.

Training hands ``revise_state`` a float64 copy of a float32 observation (float32-exact
values) and ``intrinsic_reward`` the joint state as the transforms write it: the
source state followed by the features cast to float32 (:func:`joint_state`). A pure
pair gives the same bits on a state whatever was called before it, how often and in
what order: :func:`order_pass` calls it on a state, then on a few hundred others
(states mixed from the real ones, :func:`mixed_states`), then on the first again and
on all of them in a shuffled order, and compares bit for bit; the second worker
(:func:`pair_outputs` in another order) compares across processes. Imported by the
child only (numpy, no torch).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from lesr_torchrl.codegen._calls import PhaseTimeout, Reject, fmt_state, timer
from lesr_torchrl.codegen.convert import as_reward, as_vector

__all__ = ["as_training_states", "joint_state", "mixed_states", "order_pass", "pair_outputs"]

MIN_MIXED, MAX_MIXED = 32, 160  # states mixed from the real ones for the order pass
_ORDER_BUDGET_S = 0.1  # what the order pass may cost a healthy pair (sets the count)


def as_training_states(states: np.ndarray) -> np.ndarray:
    """``states`` as training hands them to ``revise_state``: float32 values, in float64."""
    return np.asarray(states, dtype=np.float32).astype(np.float64)


def joint_state(s: np.ndarray, out: np.ndarray, d: int) -> np.ndarray:
    """``intrinsic_reward``'s argument as the transforms build it: ``s`` followed by the
    features ``out[d:]`` cast to float32, in float64 (what ``LesrTransform`` and
    ``StateRepresentation`` write)."""
    features = np.asarray(out[d:], dtype=np.float64).astype(np.float32)
    return np.concatenate([s, features]).astype(np.float64)


def mixed_states(states: np.ndarray, m: int, seed: int = 0) -> np.ndarray:
    """``m`` states whose every entry is the same dimension of another real state."""
    rng = np.random.default_rng(seed)
    rows = rng.integers(0, states.shape[0], size=(m, states.shape[1]))
    return states[rows, np.arange(states.shape[1])]


def _outcome(f: Any, g: Any, s: np.ndarray, d: int) -> tuple[str, bytes]:
    """One state's results as bits (or what was raised): what determinism compares."""
    try:
        out = as_vector(f(s.copy()))
        if out.ndim != 1 or out.shape[0] < d:
            return ("shape", repr(out.shape).encode())
        r = np.float64(as_reward(g(joint_state(s, out, d))))
        return ("ok", out.tobytes() + r.tobytes())
    except PhaseTimeout:
        raise
    except Exception as err:  # a pure function raises the same way every time
        return ("raised", type(err).__name__.encode())


def pair_outputs(f: Any, g: Any, states: np.ndarray, d: int) -> list[tuple[str, bytes]]:
    """The second worker's run: the mixed states first (reversed), then the real states
    in another shuffled order; the real states' results returned in their order."""
    for s in mixed_states(states, MIN_MIXED)[::-1]:  # the main worker's first ones
        _outcome(f, g, s, d)
    order = np.random.default_rng(2).permutation(states.shape[0])
    results: dict[int, tuple[str, bytes]] = {}
    for i in order:
        results[int(i)] = _outcome(f, g, states[i], d)
    return [results[i] for i in range(states.shape[0])]


def order_pass(
    f: Any,
    g: Any,
    states: np.ndarray,
    first: list[tuple[str, bytes]],
    d: int,
    per_call_us: float,
    timeout: float,
) -> None:
    """Reject a pair whose results depend on how many calls came before, or in what order.

    Args:
        f: ``revise_state``.
        g: ``intrinsic_reward``.
        states: the real states (training form).
        first: each state's results from the first pass (:func:`_outcome` form).
        d: the source dimension.
        per_call_us: the median cost of one state (both functions), sets the count.
        timeout: the pass's time limit.
    """
    n = states.shape[0]
    m = int(np.clip(_ORDER_BUDGET_S * 1e6 / max(per_call_us, 1.0) / 3, MIN_MIXED, MAX_MIXED))
    mixed = mixed_states(states, m)
    everything = np.concatenate([states, mixed])
    try:
        with timer(timeout):
            seen = [_outcome(f, g, s, d) for s in mixed]
            again = _outcome(f, g, states[0], d)
            if again != first[0]:
                raise Reject(_reason(0, n, states[0], f"after {m} calls on other states"))
            expected = first + seen
            for i in np.random.default_rng(0).permutation(len(everything)):
                if _outcome(f, g, everything[i], d) != expected[i]:
                    label = i if i < n else None
                    raise Reject(_reason(label, n, everything[i], "in a shuffled order"))
    except PhaseTimeout:
        raise Reject(
            f"revise_state/intrinsic_reward did not finish within {timeout:g} s on "
            f"{m} states mixed from the real ones (each entry taken from another real "
            "state); every call must take a few milliseconds on every state",
            "timeout",
        ) from None


def _reason(i: int | None, n: int, s: np.ndarray, when: str) -> str:
    where = f"state {i} of {n}" if i is not None else "a state mixed from the real ones"
    return (
        f"the pair is not a function of its argument alone: called again on {where} "
        f"(s = {fmt_state(s)}) {when}, it gave a different result; its results depend on "
        "how many times or in what order it was called (training calls it millions of "
        "times, on states of many environments in any order). Compute every value from "
        "the argument alone."
    )

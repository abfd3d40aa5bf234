"""Calling a candidate's numpy functions on torch batches: batched or per row, with
the checker's bounds applied to every value training sees, each call under a time
limit, and exceptions turned into a clear error.

The run-time bounds (the same as the checker's, in the dtype training uses):

- a feature that is not finite *as float32* (NaN, inf, or a float64 beyond
  float32's range) becomes 0 and is counted;
- an intrinsic reward that is not finite becomes 0, one beyond ``reward_bound``
  (the checker's 100) is clamped to ``+-reward_bound``; both are counted;
- :meth:`FunctionCaller.bad_fraction` is the share of states that needed a
  replacement; training stops with status ``invalid`` when it passes its threshold.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from lesr_torchrl._inert import inert, quoted
from lesr_torchrl.watchdog import CallTimeout, watch_call

__all__ = ["CandidateFunctionError", "CandidateTimeoutError", "FunctionCaller"]

_F32_MAX = float(np.finfo(np.float32).max)


class CandidateFunctionError(RuntimeError):
    """A candidate's ``revise_state`` or ``intrinsic_reward`` failed on a state.

    Raised at training time (validation passed, but a state reached during training
    breaks the function); the training loop records it as the candidate's failure.

    Args:
        function: ``"revise_state"`` or ``"intrinsic_reward"``.
        state: the offending input (one state vector).
        reason: what went wrong (the exception text or the shape mismatch).

    Examples:
        >>> err = CandidateFunctionError("revise_state", np.zeros(2), "ValueError: bad")
        >>> "revise_state" in str(err) and "[0. 0.]" in str(err)
        True
    """

    def __init__(self, function: str, state: np.ndarray, reason: str):
        self.function = function
        self.state = np.asarray(state)
        self.reason = reason = inert(reason)  # it quotes what the candidate raised
        super().__init__(
            f"{function} failed on state {_shown(self.state)}: {reason}. The function passed "
            f"validation but this state (reached during training) breaks it; fix the code so "
            f"it handles such states (e.g. guard divisions and out-of-domain math)."
        )


def _shown(state: np.ndarray) -> str:
    with np.printoptions(precision=6, threshold=200):
        return np.array2string(np.asarray(state), separator=" ")


class CandidateTimeoutError(CandidateFunctionError):
    """A call of a candidate function ran past its per-call time limit.

    Examples:
        >>> err = CandidateTimeoutError("intrinsic_reward", np.ones(2), 1.5)
        >>> "intrinsic_reward" in str(err) and "1.5 s" in str(err)
        True
    """

    def __init__(self, function: str, state: np.ndarray, limit_s: float):
        self.function = function
        self.state = np.asarray(state)
        self.limit_s = float(limit_s)
        self.reason = f"one call ran past its limit of {limit_s:g} s"
        RuntimeError.__init__(
            self,
            f"{function} ran past its per-call limit of {limit_s:g} s on state "
            f"{_shown(self.state)} (reached during training, not among the checked states); "
            f"the call was stopped. Make sure every loop ends on every state.",
        )


class FunctionCaller:
    """Calls one candidate function on a ``[*batch, k]`` float array.

    With ``batched`` the function is called once on the 2-D ``[B, k]`` array (the
    checker verified it gives the same values as per-row calls); else once per row.
    A single state (``batch == ()``) is always one call on the 1-D vector.

    Output of ``revise_state`` is ``[..., out_dim]``; of ``intrinsic_reward`` a scalar per
    state (``out_dim=None``). A value that is not finite in float32 becomes 0 and is
    counted per output dimension in :attr:`counts`; with ``bound`` a finite value
    beyond ``+-bound`` is clamped to it and counted in :attr:`clamped`.

    Args:
        fn: the function.
        name: its name, for errors.
        batched: whether one call on a 2-D batch is allowed.
        out_dim: length of the output vector, ``None`` for a scalar output.
        bound: largest magnitude let through (the checker's reward bound); ``None``:
            float32's range only.
        call_limit_s: a call running longer raises :class:`CandidateTimeoutError`
            (see :mod:`lesr_torchrl.watchdog`, which also finalizes what a call leaves
            for the garbage collector within it: a finalizer's error is the call's
            :class:`CandidateFunctionError`); ``None``: no limit.

    Examples:
        >>> f = FunctionCaller(lambda u: u[0] * 1e9, "intrinsic_reward", batched=False,
        ...                    out_dim=None, bound=100.0)
        >>> f(np.array([[1.0], [-1.0], [1e-9]]))
        array([ 100., -100.,    1.])
        >>> int(f.clamped[0]), f.bad_fraction()
        (2, 0.6666666666666666)
    """

    def __init__(
        self,
        fn: Callable,
        name: str,
        *,
        batched: bool,
        out_dim: int | None,
        bound: float | None = None,
        call_limit_s: float | None = None,
    ):
        self.fn = fn
        self.name = name
        self.batched = batched
        self.out_dim = out_dim
        self.bound = _F32_MAX if bound is None else float(bound)
        self.call_limit_s = call_limit_s
        width = 1 if out_dim is None else out_dim
        self.counts = np.zeros(width, dtype=np.int64)
        self.clamped = np.zeros(width, dtype=np.int64)
        self.states = 0  # states the function was called on
        self.bad_states = 0  # states of which a value was replaced

    def bad_fraction(self) -> float:
        """The share of states so far of which a value was replaced (0 before any)."""
        return self.bad_states / self.states if self.states else 0.0

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Returns ``[*batch, out_dim]`` (vector output) or ``[*batch]`` (scalar output)."""
        if x.ndim == 1:
            out = self._one(x)
            self.states += 1
        else:
            flat = x.reshape(-1, x.shape[-1])
            if self.batched:
                out = self._many(flat)
            else:
                out = np.stack([self._one(row) for row in flat])
            self.states += flat.shape[0]
            out = out.reshape(*x.shape[:-1], *out.shape[1:])
        # One comparison covers NaN, inf, float32 overflow and the bound (NaN fails it).
        if not (np.abs(out) <= self.bound).all():
            out = self._replace(out)
        return out

    def _replace(self, out: np.ndarray) -> np.ndarray:
        nonfinite = ~(np.abs(out) <= _F32_MAX)
        large = ~nonfinite & ~(np.abs(out) <= self.bound)
        width = self.counts.shape[0]
        per_state_bad = (nonfinite | large).reshape(-1, width)
        self.bad_states += int(per_state_bad.any(1).sum())
        self.counts += nonfinite.reshape(-1, width).sum(0)
        self.clamped += large.reshape(-1, width).sum(0)
        out = np.where(nonfinite, 0.0, out)
        return np.clip(out, -self.bound, self.bound) if large.any() else out

    def _invoke(self, x: np.ndarray):
        if self.call_limit_s is None:
            return self.fn(x)
        with watch_call(self.call_limit_s):
            return self.fn(x)

    def _one(self, x: np.ndarray) -> np.ndarray:
        try:
            out = self._invoke(x)
        except CallTimeout:
            raise CandidateTimeoutError(self.name, x, self.call_limit_s) from None
        except Exception as err:  # the candidate's code: any exception is its failure
            raise CandidateFunctionError(
                self.name, x, f"{type(err).__name__}: {quoted(str(err))}"
            ) from err
        return self._check(out, x, ())

    def _many(self, flat: np.ndarray) -> np.ndarray:
        try:
            out = self._invoke(flat)
        except CallTimeout:
            raise CandidateTimeoutError(self.name, flat, self.call_limit_s) from None
        except Exception as err:
            # Find the first state that breaks it, so the error names one state.
            for row in flat:
                self._one(row)
            raise CandidateFunctionError(
                self.name, flat, f"{type(err).__name__} on the batch: {quoted(str(err))}"
            ) from err
        return self._check(out, flat, (flat.shape[0],))

    def _check(self, out, x: np.ndarray, lead: tuple[int, ...]) -> np.ndarray:
        out = np.asarray(out)
        if out.dtype.kind not in "biuf":
            # No silent casts: complex values would lose their imaginary part,
            # strings would be parsed.
            raise CandidateFunctionError(
                self.name, x, f"returned a non-real value (dtype {out.dtype})"
            )
        out = out.astype(np.float64, copy=False)
        if self.out_dim is None:
            # intrinsic_reward: a scalar per state; [B, 1] is accepted for a batch.
            if out.size != (lead[0] if lead else 1):
                raise CandidateFunctionError(
                    self.name, x, f"returned shape {out.shape}, expected one number per state"
                )
            return out.reshape(lead)
        if out.shape != (*lead, self.out_dim):
            raise CandidateFunctionError(
                self.name, x, f"returned shape {out.shape}, expected {(*lead, self.out_dim)}"
            )
        return out

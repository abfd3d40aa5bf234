"""Calling a candidate's numpy functions on torch batches: batched or per row, with
non-finite values replaced by 0 and counted, and exceptions turned into a clear error.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

__all__ = ["CandidateFunctionError", "FunctionCaller"]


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
        self.reason = reason
        with np.printoptions(precision=6, threshold=200):
            shown = np.array2string(self.state, separator=" ")
        super().__init__(
            f"{function} failed on state {shown}: {reason}. The function passed validation "
            f"but this state (reached during training) breaks it; fix the code so it handles "
            f"such states (e.g. guard divisions and out-of-domain math)."
        )


class FunctionCaller:
    """Calls one candidate function on a ``[*batch, k]`` float array.

    With ``batched`` the function is called once on the 2-D ``[B, k]`` array (the
    checker verified it gives the same values as per-row calls); else once per row.
    A single state (``batch == ()``) is always one call on the 1-D vector.

    Output of ``revise_state`` is ``[..., out_dim]``; of ``intrinsic_reward`` a scalar per
    state (``out_dim=None``). Non-finite outputs become 0 and are counted per output
    dimension in :attr:`counts`.

    Args:
        fn: the function.
        name: its name, for errors.
        batched: whether one call on a 2-D batch is allowed.
        out_dim: length of the output vector, ``None`` for a scalar output.
    """

    def __init__(self, fn: Callable, name: str, *, batched: bool, out_dim: int | None):
        self.fn = fn
        self.name = name
        self.batched = batched
        self.out_dim = out_dim
        self.counts = np.zeros(1 if out_dim is None else out_dim, dtype=np.int64)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Returns ``[*batch, out_dim]`` (vector output) or ``[*batch]`` (scalar output)."""
        if x.ndim == 1:
            out = self._one(x)
        else:
            flat = x.reshape(-1, x.shape[-1])
            if self.batched:
                out = self._many(flat)
            else:
                out = np.stack([self._one(row) for row in flat])
            out = out.reshape(*x.shape[:-1], *out.shape[1:])
        if not np.isfinite(out).all():
            out = self._zero_nonfinite(out)
        return out

    def _zero_nonfinite(self, out: np.ndarray) -> np.ndarray:
        bad = ~np.isfinite(out)
        if self.out_dim is None:
            self.counts[0] += int(bad.sum())
        else:
            self.counts += bad.reshape(-1, self.out_dim).sum(0)
        return np.where(bad, 0.0, out)

    def _one(self, x: np.ndarray) -> np.ndarray:
        try:
            out = self.fn(x)
        except Exception as err:  # the candidate's code: any exception is its failure
            raise CandidateFunctionError(self.name, x, f"{type(err).__name__}: {err}") from err
        return self._check(out, x, ())

    def _many(self, flat: np.ndarray) -> np.ndarray:
        try:
            out = self.fn(flat)
        except Exception as err:
            # Find the first state that breaks it, so the error names one state.
            for row in flat:
                self._one(row)
            raise CandidateFunctionError(
                self.name, flat, f"{type(err).__name__} on the batch: {err}"
            ) from err
        return self._check(out, flat, (flat.shape[0],))

    def _check(self, out, x: np.ndarray, lead: tuple[int, ...]) -> np.ndarray:
        try:
            out = np.asarray(out, dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise CandidateFunctionError(
                self.name, x, f"returned a non-numeric value ({err})"
            ) from err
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

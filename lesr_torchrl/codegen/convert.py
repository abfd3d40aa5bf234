"""What the generated functions return, judged and converted: one way for every caller.

``revise_state``'s output becomes a float64 array and ``intrinsic_reward``'s a
float, with the dtype judged before any cast (float64 would parse ``'1.0'`` and drop
imaginary parts without a word). The validating child and the loader's wrappers both
convert through here, so what the checker accepts is what training gets.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["as_reward", "as_vector"]


def as_vector(out: Any) -> np.ndarray:
    """Convert ``revise_state``'s output to a float64 array (1-D for one state).

    Lists and tuples of numbers are accepted; ``None``, strings, complex numbers,
    dates and durations, and ragged nests are not (judged before any cast: float64
    would parse ``'1.0'`` and drop imaginary parts), nor a value finite in its own type
    that the cast to float64 makes infinite (a ``longdouble``, a huge integer).

    Args:
        out: what ``revise_state`` returned.

    Returns:
        ``np.ndarray`` of float64.

    Raises:
        ValueError: with a sentence saying what was returned and what to return.

    Examples:
        >>> as_vector([1, 2.5]).tolist()
        [1.0, 2.5]
    """
    if out is None:
        raise ValueError("returned None: end the function with `return updated_s`")
    if isinstance(out, (str, bytes, dict, set)):
        raise ValueError(f"returned a {type(out).__name__}, not an array of numbers")
    try:
        arr = np.asarray(out)
    except (TypeError, ValueError) as err:
        raise ValueError(
            f"returned a {type(out).__name__} that is not a flat sequence of numbers "
            f"({err}); build it with np.concatenate([s, [f1, f2, ...]])"
        ) from None
    return _real_float64(arr, type(out).__name__)


def _real_float64(arr: np.ndarray, what: str) -> np.ndarray:
    # The dtype is judged before any cast: float64 would parse numeric strings
    # ('1.0' -> 1.0) and drop imaginary parts without a word.
    kind = arr.dtype.kind
    if kind == "O":
        items = arr.reshape(-1).tolist()
        bad = [v for v in items if not _is_real_number(v)]
        if not bad:
            # A Python int is finite, however large (np.isfinite cannot take a huge one).
            finite = [isinstance(v, int) or bool(np.isfinite(v)) for v in items]
            return _cast(arr, what, finite)
        kind = "c" if isinstance(bad[0], complex) else "U" if isinstance(bad[0], str) else "O"
        if kind == "O":
            raise ValueError(
                f"returned a {what} holding a {type(bad[0]).__name__}, not only real "
                "numbers; return floats: np.concatenate([s, [f1, f2, ...]])"
            )
    if kind == "c":
        raise ValueError(
            f"returned complex values (a {what} of dtype {arr.dtype}); the output must be "
            "real: take np.real(x), np.abs(x) or np.angle(x) of complex intermediates"
        )
    if kind in "US":
        raise ValueError(
            f"returned strings (a {what} of dtype {arr.dtype}), not numbers; return "
            "floats computed from the state, never text"
        )
    if kind not in "biuf":
        raise ValueError(f"returned a {what} of dtype {arr.dtype}, not real numbers; return floats")
    if arr.dtype == np.float64:
        return arr
    return _cast(arr, what, np.isfinite(arr).reshape(-1).tolist())


def _cast(arr: np.ndarray, what: str, finite: list[bool]) -> np.ndarray:
    # The value training gets is the cast one: a number finite in its own type
    # (longdouble, a huge int) but not in float64 is refused here, naming its type.
    try:
        with np.errstate(over="ignore", invalid="ignore"):
            out = arr.astype(np.float64)
    except OverflowError:
        raise ValueError(
            f"returned a {what} holding an integer too large for float64; return floats"
        ) from None
    lost = np.isinf(out).reshape(-1) & np.asarray(finite, dtype=bool)
    if lost.any():
        raise ValueError(
            f"returned a {what} of dtype {arr.dtype} whose value is finite in its own type "
            "but not in float64 (nor in float32, which training uses); return float64 "
            "values of moderate size"
        )
    return out


def _is_real_number(value: Any) -> bool:
    # ``np.timedelta64`` is a numpy integer, but a duration, not a number.
    return isinstance(value, (int, float, np.integer, np.floating, np.bool_)) and not isinstance(
        value, (complex, np.timedelta64)
    )


def as_reward(out: Any) -> float:
    """Convert ``intrinsic_reward``'s output (one state) to a Python float.

    Numbers, numpy scalars, 0-d and 1-element arrays (or lists) are accepted.

    Args:
        out: what ``intrinsic_reward`` returned.

    Returns:
        The reward as ``float``.

    Raises:
        ValueError: when the output is not one number.

    Examples:
        >>> as_reward([0.5])
        0.5
    """
    if out is None:
        raise ValueError("returned None: end the function with `return reward`")
    if isinstance(out, (str, bytes, dict, set)):
        raise ValueError(f"returned a {type(out).__name__}, not a number")
    try:
        arr = _real_float64(np.asarray(out), type(out).__name__)
    except (TypeError, ValueError) as err:
        if str(err).startswith("returned"):
            raise
        raise ValueError(f"returned a {type(out).__name__} that is not a number") from None
    if arr.size != 1:
        raise ValueError(
            f"returned an array of shape {arr.shape}, not one number: return a scalar "
            "such as float(np.sum(...))"
        )
    return float(arr.reshape(()))

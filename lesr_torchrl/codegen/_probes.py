"""The purity probes of the checker's child: what one call cannot show, two can.

A pure function of its argument gives the same bits whatever was in memory before
(:func:`uninitialised`: freed memory is filled with two different bytes between two
calls), whatever order sets of strings iterate in (:class:`ReversedSets`: the hash
seed differs between the checker and training), and leaves the module's values as they
were (:func:`module_state`). :func:`digest` is what the run under a second hash seed
is compared by. Imported by the child only (numpy, no torch).
"""

from __future__ import annotations

import hashlib
from typing import Any

import numpy as np

from lesr_torchrl.codegen._calls import Reject, call
from lesr_torchrl.codegen.convert import as_reward, as_vector

__all__ = ["ReversedSets", "digest", "module_state", "set_order_reason", "uninitialised"]

# Byte sizes whose freed blocks are filled with a known byte before a repeated call:
# numpy's small-block cache and malloc hand such blocks back first, so memory the code
# never writes shows the fill and two fills give two different outputs.
_POISON_SIZES = (*range(1, 64), *range(64, 1024, 8), *(1024 * k for k in (1, 2, 4, 8, 16, 32)))
_POISON_COPIES = 7  # numpy caches up to 7 freed blocks per size


def _poison(byte: int) -> None:
    keep = []
    for size in _POISON_SIZES:
        for _ in range(_POISON_COPIES):
            block = np.empty(size, dtype=np.uint8)
            block.fill(byte)
            keep.append(block)
    del keep


def uninitialised(fn: Any, name: str, args: list[tuple[str, Any]], lines: list[str]) -> None:
    """Reject a function whose output shows memory it never wrote.

    The function is called twice on the same argument, after freed memory was filled
    with two different bytes; a pure function of its argument gives the same bits.
    Any route to uninitialised memory shows (``np.pad(mode="empty")``, a ufunc with
    ``where=`` and no ``out=``, whatever numpy adds), not only the ones the static
    check names.
    """
    convert = as_vector if name == "revise_state" else as_reward
    for where, arg in args:
        results = []
        for byte in (0xFF, 0x7F):
            _poison(byte)
            raw = call(fn, arg.copy(), name, where, lines)
            try:
                results.append(np.asarray(convert(raw), dtype=np.float64))
            except ValueError:
                return  # the main checks report the output itself
        a, b = results
        if a.shape != b.shape or a.tobytes() != b.tobytes():
            raise Reject(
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


class ReversedSets:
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


def module_state(ns: dict[str, Any], base: set[str]) -> dict[str, Any]:
    """Fingerprints of the module's own values (not the loader's names, nor the
    ``__warningregistry__`` Python's warnings write there when numpy warns)."""
    names = [k for k in ns if k not in base and k != "__warningregistry__"]
    try:
        return {k: _fingerprint(ns[k]) for k in names}
    except RecursionError:
        return {k: ("object", id(ns[k])) for k in names}


def digest(outcomes: list[tuple[str, bytes]]) -> str:
    """One hash of every state's results (:func:`~lesr_torchrl.codegen._order.pair_outputs`
    form), compared between the two workers."""
    h = hashlib.sha256()
    for kind, bits in outcomes:
        h.update(kind.encode() + len(bits).to_bytes(8, "little") + bits)
    return h.hexdigest()


def set_order_reason(name: str, where: str) -> str:
    return (
        f"{name} depends on the iteration order of a set of strings (called again on "
        f"{where} with the set iterated in another order, it gave a different result). "
        "That order depends on the process's hash seed, which differs between the "
        "checker and every training process; iterate a list or tuple, or sorted(the_set)."
    )

"""The module stand-ins generated code gets: numpy, math and typing, and ``import``.

``np``/``numpy`` and ``math`` are proxies that hand out only the names in
:data:`~lesr_torchrl.codegen.policy.NUMPY_ALLOWED` (plus ``np.linalg`` and ``np.fft``
restricted the same way), the public functions and constants of ``math``, and the
type-hint names of ``typing``. The proxies answer every native attribute read too
(``from numpy import _items`` and numpy's own probing see only the allowed names), and
cannot be modified. ``np.ndarray`` is a stand-in that keeps ``isinstance`` and type
hints but cannot be called, ``np.errstate`` takes the modes ignore/warn/raise only
(:func:`~lesr_torchrl.codegen.callbacks.errstate`), ``np.empty``/``np.empty_like`` give zeros,
``np.pad(mode="empty")`` and the string directives of ``np.r_``/``np.c_`` are refused.
:func:`guarded_import` is the ``__import__`` of generated code: ``import`` statements
get the proxies and nothing else.
"""

from __future__ import annotations

import builtins
import math
import sys
import typing
from types import MappingProxyType
from typing import Any

import numpy as np

from lesr_torchrl.codegen.callbacks import errstate
from lesr_torchrl.codegen.policy import NUMPY_ALLOWED, allowed_names

__all__ = [
    "MATH_PROXY",
    "NUMPY_PROXY",
    "TYPING_PROXY",
    "guarded_import",
    "is_proxy",
    "proxy_attribute",
]


class _Proxy:
    """A module stand-in that hands out only allowlisted names, by every route.

    ``from numpy import x`` and numpy's own C code read attributes natively (not
    through the guard), so the proxy answers ``__getattribute__`` itself: its slots
    (the label and the read-only mapping of names) are reachable only through
    ``object.__getattribute__``, which generated code cannot spell.
    """

    __slots__ = ("_label", "_items")

    def __init__(self, label: str, items: dict[str, Any]):
        object.__setattr__(self, "_label", label)
        object.__setattr__(self, "_items", MappingProxyType(dict(items)))

    def __getattribute__(self, name: str) -> Any:
        items = object.__getattribute__(self, "_items")
        if name in items:
            return items[name]
        if name == "__class__":
            return _Proxy  # for the host's isinstance/ABC checks; code cannot spell it
        label = object.__getattribute__(self, "_label")
        raise AttributeError(f"`{label}.{name}` is not available to generated code")

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError("a restricted module cannot be modified")

    def __delattr__(self, name: str) -> None:
        raise AttributeError("a restricted module cannot be modified")

    def __repr__(self) -> str:
        return f"<restricted module {object.__getattribute__(self, '_label')}>"


def _proxy_parts(proxy: _Proxy) -> tuple[str, MappingProxyType]:
    return object.__getattribute__(proxy, "_label"), object.__getattribute__(proxy, "_items")


def is_proxy(obj: Any) -> bool:
    """Whether ``obj`` is one of the restricted module stand-ins."""
    return type(obj) is _Proxy


def proxy_attribute(proxy: Any, name: str) -> Any:
    """``proxy.name`` as generated code reads it (through the attribute guard).

    Raises:
        AttributeError: ``name`` is not in the module's allowlist, saying so.
    """
    label, items = _proxy_parts(proxy)
    if name in items:
        return items[name]
    raise AttributeError(
        f"`{label}.{name}` is not available to generated code (only pure "
        f"numerical functions of {label} are; no file, process or random routes)"
    )


class _NdarrayMeta(type):
    """``np.ndarray`` for generated code: ``isinstance`` and type hints work, calls do not.

    The real constructor builds an array over uninitialised memory or over another
    object's buffer with chosen offset and strides (what ``np.lib.stride_tricks``
    does, which is refused too); arrays come from ``np.zeros``/``np.array`` instead.
    """

    def __instancecheck__(cls, obj: Any) -> bool:
        return isinstance(obj, np.ndarray)

    def __subclasscheck__(cls, sub: Any) -> bool:
        return isinstance(sub, type) and issubclass(sub, np.ndarray)

    def __call__(cls, *args: Any, **kwargs: Any) -> Any:
        raise TypeError(
            "`np.ndarray(...)` is not available to generated code (it builds arrays over "
            "raw memory); use np.zeros(shape) or np.array(values)"
        )

    def __repr__(cls) -> str:
        return "<class 'numpy.ndarray' (restricted)>"


class _Ndarray(metaclass=_NdarrayMeta):
    __slots__ = ()

    def __class_getitem__(cls, item: Any) -> Any:
        return cls  # ``np.ndarray[Any, np.dtype]`` in a type hint


class _Concatenator:
    """``np.r_`` / ``np.c_`` for generated code: numeric indices only.

    A string index (``np.r_['0,2', a, b]``, ``np.r_['r', ...]``) makes numpy parse
    it as a directive, and the matrix directives evaluate names in the *calling*
    frame, which hands host objects back; numbers, slices and arrays are all that
    feature code needs.
    """

    __slots__ = ("_real", "_label")

    def __init__(self, real: Any, label: str):
        object.__setattr__(self, "_real", real)
        object.__setattr__(self, "_label", label)

    def __getitem__(self, key: Any) -> Any:
        parts = key if isinstance(key, tuple) else (key,)
        if any(isinstance(p, (str, bytes)) for p in parts):
            label = object.__getattribute__(self, "_label")
            raise TypeError(
                f"`{label}[...]` with a string directive is not available to generated "
                f"code; use np.concatenate / np.stack (or {label}[a, b] with arrays only)"
            )
        return object.__getattribute__(self, "_real")[key]

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError("a restricted object cannot be modified")

    def __repr__(self) -> str:
        return f"<restricted {object.__getattribute__(self, '_label')}>"


def _pad(array: Any, pad_width: Any, mode: Any = "constant", **kwargs: Any) -> Any:
    """``np.pad`` without ``mode="empty"`` (which leaves the padding uninitialised)."""
    if isinstance(mode, str) and mode == "empty":
        raise ValueError(
            "np.pad(..., mode='empty') leaves the padding uninitialised (stale memory); "
            "use mode='constant' (zeros) or mode='edge'"
        )
    return np.pad(array, pad_width, mode, **kwargs)


# Names whose numpy object is swapped for a safer one with the same signature:
# ``np.errstate``'s print/log/call modes run Python or write from C;
# ``np.empty`` hands out uninitialised memory (stale heap contents of this process),
# ``np.pad(mode="empty")`` too; string directives of ``np.r_``/``np.c_`` read the
# caller's frame.
_NUMPY_SUBSTITUTES: dict[str, Any] = {
    "errstate": errstate,  # the computing modes only: no print, log or call from C
    "ndarray": _Ndarray,
    "empty": np.zeros,
    "empty_like": np.zeros_like,
    "pad": _pad,
    "r_": _Concatenator(np.r_, "np.r_"),
    "c_": _Concatenator(np.c_, "np.c_"),
}


def _make_proxy(label: str, module: Any, names: frozenset[str], **subs: Any) -> _Proxy:
    items = {n: getattr(module, n) for n in names if hasattr(module, n) and n not in subs}
    items.update(subs)
    return _Proxy(label, items)


_LINALG = _make_proxy("numpy.linalg", np.linalg, allowed_names("numpy.linalg"))
_FFT = _make_proxy("numpy.fft", np.fft, allowed_names("numpy.fft"))
NUMPY_PROXY = _make_proxy(
    "numpy", np, NUMPY_ALLOWED, linalg=_LINALG, fft=_FFT, **_NUMPY_SUBSTITUTES
)
MATH_PROXY = _make_proxy("math", math, allowed_names("math"))
TYPING_PROXY = _make_proxy("typing", typing, allowed_names("typing"))
_MODULES = {"numpy": NUMPY_PROXY, "math": MATH_PROXY, "typing": TYPING_PROXY}
_SUBMODULES = {"numpy.linalg": _LINALG, "numpy.fft": _FFT}


def guarded_import(
    name: str,
    globals: Any = None,
    locals: Any = None,
    fromlist: Any = None,
    level: int = 0,
) -> Any:
    if isinstance(fromlist, list):
        # Not an import statement (those pass a tuple or None): numpy's C code
        # importing its own modules lazily through the calling frame's builtins
        # (``ndarray.mean`` -> ``numpy._core._methods``). CPython's PyImport_Import
        # reads the module from ``sys.modules`` and drops what this returns, so the
        # import happens for real but nothing real is handed back.
        if name.split(".")[0] != "numpy" and name not in sys.modules:
            raise ImportError(
                f"`import {name}` is not allowed: only numpy and math may be imported"
            )
        builtins.__import__(name, None, None, (), 0)
        return _Proxy(name, {})
    if level != 0:
        raise ImportError("relative imports are not available to generated code")
    if name in _SUBMODULES or name in _MODULES:
        # ``import numpy.linalg`` binds ``numpy``; ``from numpy.linalg import x`` reads x.
        module = _SUBMODULES[name] if name in _SUBMODULES and fromlist else None
        module = module or _MODULES.get(name) or NUMPY_PROXY
        label, items = _proxy_parts(module)
        for item in fromlist or ():
            if item not in items:
                # Refused here, with a reason: Python's own fallback would report an
                # unknown module instead (the proxy has no ``__name__``, on purpose:
                # with one, ``from numpy import lib`` would read ``sys.modules``).
                raise ImportError(f"`{label}.{item}` is not available to generated code")
        return module
    raise ImportError(
        f"`import {name}` is not allowed: only numpy and math may be imported "
        "(numpy.linalg and numpy.fft included)"
    )

"""Restricted execution of generated code: compile, guards, and the allowed namespace.

Generated code is compiled with RestrictedPython (a policy that rewrites every
attribute read into ``_getattr_(obj, name)``, every item access into
``_getitem_``, every write into ``_write_``, iteration into ``_getiter_``) and runs
against a namespace built here. What it can reach:

* **builtins**: ``abs all any bool callable chr complex dict divmod enumerate filter
  float frozenset int isinstance iter len list map max min next ord pow range repr
  reversed round set slice sorted str sum tuple zip``, ``True False None``, the
  common exception classes (``Exception ValueError TypeError ZeroDivisionError
  ArithmeticError FloatingPointError OverflowError IndexError KeyError LookupError
  RuntimeError NotImplementedError AssertionError AttributeError StopIteration
  RecursionError``) and ``print`` (output discarded). Not ``type``, ``object``,
  ``getattr``, ``open``, ``__import__``, ``eval``, ``exec``, ``globals``, ``vars``,
  ``SystemExit``, ``BaseException`` or any other name.
* **modules**: ``np``/``numpy`` and ``math`` as proxies that hand out only the names
  in :data:`NUMPY_ALLOWED` (plus ``np.linalg`` and ``np.fft`` restricted the same
  way), the public functions and constants of ``math``, and the type-hint names
  ``Any Dict List Optional Sequence Tuple Union Iterable Callable`` of ``typing``
  (``from typing import List``: LLM code often annotates). numpy's file, process
  and system routes (``load``, ``save``, ``savetxt``, ``loadtxt``, ``fromfile``,
  ``memmap``, ``genfromtxt``, ``lib``, ``ctypeslib``, ``f2py``, ``testing``,
  ``random``, ``set_printoptions``, ``seterr`` ...) are simply not in the list.
  The proxies answer every native attribute read too (``from numpy import _items``
  and numpy's own probing see only the allowed names), and cannot be modified.
  ``np.ndarray`` is a stand-in that keeps ``isinstance`` and type hints but cannot
  be called (the constructor builds arrays over raw memory or another buffer with
  chosen strides), and ``np.empty``/``np.empty_like`` give zeros (no stale heap
  contents). ``import`` statements get the proxies and nothing else:
  ``import numpy.lib``, ``from numpy.lib.npyio import savetxt`` and every other
  module are refused; numpy's C code, which imports its private modules through the
  calling frame's ``__import__``, still gets them imported but receives an empty
  proxy back.
* **attributes**: an allowlist per type (:data:`ATTRIBUTE_ALLOWED`): numeric and
  shape methods of ``ndarray`` and numpy scalars (no ``tofile``, ``dump``,
  ``dumps``, ``ctypes``, ``data``, ``base``, ``view``), the usual methods of
  ``list``/``dict``/``tuple``/``set``/``str`` (no ``str.format``/``format_map``,
  which traverse attributes), ``dtype``/``finfo``/``iinfo`` facts, ufunc
  ``reduce``/``accumulate``/``outer``, exception ``args``. Functions, generators,
  frames, tracebacks, types and every other object expose no attribute at all, and
  a name starting with ``_`` is refused at compile time. Writes are item writes into
  a ``list``, ``dict`` or ``ndarray`` only: no attribute can be set or deleted.

The compile policy (:class:`_Policy`, RestrictedPython's plus a few rules) is a
boundary of its own, not only a second opinion behind
:func:`~lesr_torchrl.codegen.static_check`, because :func:`exec_module` and
:func:`load_pair` run code in the calling process with no limit. It refuses: any
module-level statement other than imports, function definitions, constants and
docstrings; module-level values that call or name a function the module defines,
contain a lambda call, comprehension or walrus, call a builtin other than the
converters in ``_LOAD_TIME_BUILTINS``, or build huge integers or sequences
(``10 ** 10 ** 10``, ``[0] * 10 ** 9``), so loading runs no generated code and no
loop; ``global``; ``return``/``break``/``continue`` in ``finally``; classes,
``async``, ``match``, ``except*``, dunder names. A bare ``except:`` is compiled as
``except Exception:``, so generated code never swallows KeyboardInterrupt,
SystemExit or a timer. The module body and every call through :func:`load_pair`
run in a copy of the caller's :mod:`contextvars` context, so numpy settings the code
changes (``np.errstate`` held open in a suspended generator) never reach the
caller.
"""

from __future__ import annotations

import ast
import builtins
import contextvars
import math
import operator
import sys
import typing
from collections.abc import Callable
from types import MappingProxyType
from typing import Any

import numpy as np
from RestrictedPython import compile_restricted_exec
from RestrictedPython.Guards import guarded_iter_unpack_sequence, guarded_unpack_sequence
from RestrictedPython.PrintCollector import PrintCollector
from RestrictedPython.transformer import RestrictingNodeTransformer

from lesr_torchrl.codegen.types import CheckedCode, CodeRejected

__all__ = [
    "ATTRIBUTE_ALLOWED",
    "AVAILABLE_NAMES",
    "GENERATED_FILENAME",
    "LOADER_NAMES",
    "NUMPY_ALLOWED",
    "allowed_names",
    "as_reward",
    "as_vector",
    "compile_module",
    "exec_module",
    "is_dunder_all",
    "load_pair",
]

# The filename given to compiled generated code; tracebacks use it to find the line.
GENERATED_FILENAME = "<generated>"

NUMPY_ALLOWED = frozenset(
    """
    pi e inf nan newaxis euler_gamma
    ndarray dtype generic number integer floating float64 float32 float16 double
    int64 int32 int16 int8 uint8 int_ intc bool_ complex128
    array asarray asanyarray ascontiguousarray copy zeros zeros_like ones ones_like
    empty empty_like full full_like arange linspace logspace geomspace eye identity
    diag diagflat tri tril triu meshgrid vander
    concatenate stack hstack vstack dstack column_stack append insert delete reshape
    ravel squeeze expand_dims atleast_1d atleast_2d atleast_3d transpose swapaxes
    moveaxis flip fliplr flipud roll rot90 tile repeat split array_split hsplit vsplit
    broadcast_to broadcast_arrays pad sort argsort unique take take_along_axis where
    select choose extract compress nonzero flatnonzero argwhere searchsorted digitize
    histogram bincount resize trim_zeros partition argpartition lexsort
    abs absolute fabs sign sqrt cbrt square exp exp2 expm1 log log2 log10 log1p
    sin cos tan arcsin arccos arctan arctan2 sinh cosh tanh arcsinh arccosh arctanh
    hypot degrees radians deg2rad rad2deg unwrap floor ceil trunc rint round around
    fix clip maximum minimum fmax fmin mod fmod remainder divmod power float_power
    add subtract multiply divide true_divide floor_divide negative positive reciprocal
    sum nansum prod nanprod cumsum cumprod diff ediff1d gradient mean nanmean median
    nanmedian average std nanstd var nanvar min max amin amax nanmin nanmax ptp
    argmin argmax nanargmin nanargmax percentile quantile nanpercentile nanquantile
    dot vdot inner outer matmul cross tensordot einsum kron trace convolve correlate
    interp polyfit polyval isnan isinf isfinite isclose allclose array_equal
    nan_to_num logical_and logical_or logical_not logical_xor all any greater less
    equal not_equal greater_equal less_equal heaviside sinc count_nonzero cov
    corrcoef real imag conj conjugate angle signbit copysign errstate vectorize
    apply_along_axis shape size ndim result_type finfo iinfo issubdtype isscalar
    trapezoid cumulative_sum cumulative_prod unravel_index ravel_multi_index indices
    uint16 uint32 uint64 complex64 array_equiv histogram2d diag_indices triu_indices
    tril_indices logaddexp logaddexp2 frexp ldexp isposinf isneginf roots r_ c_ s_
    mgrid ogrid index_exp
    linalg fft
    """.split()
)

_LINALG_ALLOWED = frozenset(
    """
    norm det inv pinv eig eigh eigvals eigvalsh svd qr solve lstsq matrix_rank cond
    cholesky matrix_power slogdet multi_dot cross vector_norm matrix_norm LinAlgError
    """.split()
)

_FFT_ALLOWED = frozenset(
    "fft ifft rfft irfft fft2 ifft2 rfft2 irfft2 fftn ifftn rfftn irfftn fftfreq "
    "rfftfreq fftshift ifftshift".split()
)

_MATH_ALLOWED = frozenset(n for n in dir(math) if not n.startswith("_"))

_ARRAY_ATTRS = frozenset(
    """
    shape ndim size dtype T real imag flat nbytes itemsize strides
    all any argmax argmin argsort astype clip conj conjugate copy cumprod cumsum
    diagonal dot fill flatten item max mean min nonzero prod ptp ravel repeat
    reshape round searchsorted sort squeeze std sum swapaxes take tolist trace
    transpose var
    """.split()
)
_SCALAR_ATTRS = frozenset(
    "shape ndim size dtype real imag item tolist astype round conjugate conj is_integer".split()
)
_NUMBER_ATTRS = frozenset("real imag conjugate is_integer bit_length".split())
_STR_ATTRS = frozenset(
    """
    join split rsplit strip lstrip rstrip lower upper startswith endswith replace
    find rfind index count isdigit isalpha ljust rjust center zfill title capitalize
    """.split()
)
_LIST_ATTRS = frozenset(
    "append extend insert pop remove clear index count sort reverse copy".split()
)
_TUPLE_ATTRS = frozenset("index count".split())
_DICT_ATTRS = frozenset("keys values items get pop setdefault update copy clear".split())
_SET_ATTRS = frozenset(
    "add discard remove pop clear union intersection difference symmetric_difference "
    "issubset issuperset isdisjoint copy update".split()
)
_DTYPE_ATTRS = frozenset("name kind itemsize char".split())
_FINFO_ATTRS = frozenset("eps max min tiny resolution bits smallest_normal".split())
_UFUNC_ATTRS = frozenset("reduce accumulate outer reduceat nin nout".split())
_EXC_ATTRS = frozenset(["args"])

ATTRIBUTE_ALLOWED: dict[str, frozenset[str]] = {
    "numpy.ndarray": _ARRAY_ATTRS,
    "numpy scalar": _SCALAR_ATTRS,
    "int/float/bool/complex": _NUMBER_ATTRS,
    "str": _STR_ATTRS,
    "list": _LIST_ATTRS,
    "tuple": _TUPLE_ATTRS,
    "dict": _DICT_ATTRS,
    "set/frozenset": _SET_ATTRS,
    "numpy.dtype": _DTYPE_ATTRS,
    "numpy.finfo/iinfo": _FINFO_ATTRS,
    "numpy.ufunc": _UFUNC_ATTRS,
    "exception": _EXC_ATTRS,
}

_EXCEPTIONS = (
    Exception,
    ValueError,
    TypeError,
    ZeroDivisionError,
    ArithmeticError,
    FloatingPointError,
    OverflowError,
    IndexError,
    KeyError,
    LookupError,
    RuntimeError,
    NotImplementedError,
    AssertionError,
    AttributeError,
    StopIteration,
    RecursionError,
)

_BUILTIN_FUNCS = (
    abs,
    all,
    any,
    bool,
    callable,
    chr,
    complex,
    dict,
    divmod,
    enumerate,
    filter,
    float,
    frozenset,
    int,
    isinstance,
    iter,
    len,
    list,
    map,
    max,
    min,
    next,
    ord,
    pow,
    range,
    repr,
    reversed,
    round,
    set,
    slice,
    sorted,
    str,
    sum,
    tuple,
    zip,
)
_BUILTIN_NAMES = frozenset(f.__name__ for f in _BUILTIN_FUNCS)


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
# ``np.empty`` hands out uninitialised memory (stale heap contents of this process),
# ``np.pad(mode="empty")`` too; string directives of ``np.r_``/``np.c_`` read the
# caller's frame.
_NUMPY_SUBSTITUTES: dict[str, Any] = {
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


_LINALG = _make_proxy("numpy.linalg", np.linalg, _LINALG_ALLOWED)
_FFT = _make_proxy("numpy.fft", np.fft, _FFT_ALLOWED)
NUMPY_PROXY = _make_proxy(
    "numpy", np, NUMPY_ALLOWED, linalg=_LINALG, fft=_FFT, **_NUMPY_SUBSTITUTES
)
MATH_PROXY = _make_proxy("math", math, _MATH_ALLOWED)
_TYPING_ALLOWED = frozenset("Any Dict List Optional Sequence Tuple Union Iterable Callable".split())
TYPING_PROXY = _make_proxy("typing", typing, _TYPING_ALLOWED)
_MODULES = {"numpy": NUMPY_PROXY, "math": MATH_PROXY, "typing": TYPING_PROXY}
_SUBMODULES = {"numpy.linalg": _LINALG, "numpy.fft": _FFT}


def allowed_names(module: str) -> frozenset[str]:
    """The names generated code may take from ``module`` (``numpy``, ``math``, ...).

    Args:
        module: ``"numpy"``, ``"numpy.linalg"``, ``"numpy.fft"``, ``"math"`` or
            ``"typing"``.

    Returns:
        The allowlist (empty for any other module).

    Examples:
        >>> "norm" in allowed_names("numpy.linalg"), "save" in allowed_names("numpy")
        (True, False)
    """
    return {
        "numpy": NUMPY_ALLOWED,
        "numpy.linalg": _LINALG_ALLOWED,
        "numpy.fft": _FFT_ALLOWED,
        "math": _MATH_ALLOWED,
        "typing": _TYPING_ALLOWED,
    }.get(module, frozenset())


_READ_ONLY_WHY = (
    "module-level lists, dicts, sets and arrays are read-only: the functions must keep "
    "no state between calls (a module-level list grown on every call also leaks "
    "memory); build a new local value instead, e.g. `h = list(_H)` or `w = _W.copy()`"
)


def _read_only(*args: Any, **kwargs: Any) -> Any:
    raise TypeError(_READ_ONLY_WHY)


def _frozen_type(base: type, mutators: str) -> type:
    # Subclasses keep isinstance, iteration, indexing, ``+`` and ``copy()`` (which
    # give plain, writable values); only the methods that modify in place refuse.
    # Generated code cannot reach ``list.append(x, ...)`` (no attributes of types).
    attrs: dict[str, Any] = {name: _read_only for name in mutators.split()}
    attrs["__slots__"] = ()
    return type(f"read_only_{base.__name__}", (base,), attrs)


_FrozenList = _frozen_type(
    list,
    "append extend insert pop remove clear sort reverse __setitem__ __delitem__ __iadd__ __imul__",
)
_FrozenDict = _frozen_type(
    dict, "__setitem__ __delitem__ update pop popitem setdefault clear __ior__"
)
_FrozenSet = _frozen_type(
    set,
    "add discard remove pop clear update intersection_update difference_update "
    "symmetric_difference_update __ior__ __iand__ __isub__ __ixor__",
)


def _freeze(value: Any) -> Any:
    """A read-only version of a module-level value (containers deeply).

    Every route by which a function could change module state (an alias, an ``out``
    argument, a method call, an augmented assignment) then fails at the write itself,
    so no rule has to foresee the spelling.
    """
    kind = type(value)
    if kind is list:
        return _FrozenList(_freeze(v) for v in value)
    if kind is tuple:
        return tuple(_freeze(v) for v in value)
    if kind is dict:
        return _FrozenDict((k, _freeze(v)) for k, v in value.items())
    if kind is set:
        return _FrozenSet(value)  # elements of a set are hashable, hence immutable
    if kind is np.ndarray:
        if value.dtype == object:
            for index, item in np.ndenumerate(value):
                value[index] = _freeze(item)
        value.flags.writeable = False
    return value


_EXACT_ATTRS: dict[type, frozenset[str]] = {
    int: _NUMBER_ATTRS,
    float: _NUMBER_ATTRS,
    bool: _NUMBER_ATTRS,
    complex: _NUMBER_ATTRS,
    str: _STR_ATTRS,
    list: _LIST_ATTRS,
    tuple: _TUPLE_ATTRS,
    dict: _DICT_ATTRS,
    set: _SET_ATTRS,
    frozenset: _SET_ATTRS,
    np.finfo: _FINFO_ATTRS,
    np.iinfo: _FINFO_ATTRS,
    np.ufunc: _UFUNC_ATTRS,
    _FrozenList: _LIST_ATTRS,
    _FrozenDict: _DICT_ATTRS,
    _FrozenSet: _SET_ATTRS,
}


def _allowed_attrs(obj: Any) -> frozenset[str]:
    # Exact types for builtins: generated code cannot define subclasses (no classes).
    exact = _EXACT_ATTRS.get(type(obj))
    if exact is not None:
        return exact
    if type(obj) is np.ndarray:
        return _ARRAY_ATTRS
    if isinstance(obj, np.generic):
        return _SCALAR_ATTRS
    if isinstance(obj, np.dtype):
        return _DTYPE_ATTRS
    if type(obj) in _EXCEPTIONS or type(obj) is np.linalg.LinAlgError:
        return _EXC_ATTRS
    return frozenset()


def _guarded_getattr(obj: Any, name: str) -> Any:
    if not isinstance(name, str) or name.startswith("_"):
        raise AttributeError(f"attribute {name!r} is not available to generated code")
    if type(obj) is _Proxy:
        label, items = _proxy_parts(obj)
        if name in items:
            return items[name]
        raise AttributeError(
            f"`{label}.{name}` is not available to generated code (only pure "
            f"numerical functions of {label} are; no file, process or random routes)"
        )
    if name in _allowed_attrs(obj):
        return getattr(obj, name)
    raise AttributeError(
        f"attribute `{name}` of a {type(obj).__name__} object is not available to generated code"
    )


def _guarded_getitem(obj: Any, key: Any) -> Any:
    return obj[key]


class _ItemWriter:
    """What ``_write_`` hands out: item writes into a local list, dict or array only.

    RestrictedPython routes both ``x[k] = v`` and ``x.attr = v`` through ``_write_``;
    this wrapper has no attribute to set, so only the item write goes through
    (``a.shape = ...``, ``a.strides = ...``, ``f.prev = s`` fail here too).
    """

    __slots__ = ("_obj",)

    def __init__(self, obj: Any):
        object.__setattr__(self, "_obj", obj)

    def __setitem__(self, key: Any, value: Any) -> None:
        object.__getattribute__(self, "_obj")[key] = value

    def __delitem__(self, key: Any) -> None:
        del object.__getattribute__(self, "_obj")[key]

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError(
            f"generated code may not set attributes (`.{name} = ...`): attributes keep "
            "state and reach object internals"
        )

    def __delattr__(self, name: str) -> None:
        raise AttributeError(f"generated code may not delete attributes (`.{name}`)")


def _guarded_write(obj: Any) -> Any:
    # Item writes into local containers are ordinary numerics; anything else is not.
    if type(obj) in (list, dict, np.ndarray):
        return _ItemWriter(obj)
    if type(obj) in (_FrozenList, _FrozenDict):
        raise TypeError(_READ_ONLY_WHY)
    raise TypeError(f"generated code may not modify a {type(obj).__name__} object")


_INPLACE = {
    "+=": operator.iadd,
    "-=": operator.isub,
    "*=": operator.imul,
    "/=": operator.itruediv,
    "//=": operator.ifloordiv,
    "%=": operator.imod,
    "**=": operator.ipow,
    "@=": operator.imatmul,
    "<<=": operator.ilshift,
    ">>=": operator.irshift,
    "&=": operator.iand,
    "|=": operator.ior,
    "^=": operator.ixor,
}


def _inplacevar(op: str, x: Any, y: Any) -> Any:
    return _INPLACE[op](x, y)


def _apply(func: Callable, *args: Any, **kwargs: Any) -> Any:
    return func(*args, **kwargs)


class _SilentPrint(PrintCollector):
    """``print`` in generated code: accepted, output discarded."""

    def _call_print(self, *objects: Any, **kwargs: Any) -> None:
        return None


def _guarded_import(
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


def _builtins() -> dict[str, Any]:
    b: dict[str, Any] = {f.__name__: f for f in _BUILTIN_FUNCS}
    b.update({e.__name__: e for e in _EXCEPTIONS})
    b.update({"True": True, "False": False, "None": None, "__import__": _guarded_import})
    return b


# Every name generated code finds without defining it (``print`` is compiled into
# RestrictedPython's collector); the static check refuses any other free name.
AVAILABLE_NAMES = frozenset(
    [*(n for n in _builtins() if not n.startswith("_")), "np", "numpy", "math", "print"]
)


_MODULE_STATEMENTS = (
    ast.Import,
    ast.ImportFrom,
    ast.FunctionDef,
    ast.Assign,
    ast.AnnAssign,
    ast.AugAssign,
    ast.Pass,
)
# Builtins a module-level value may call: converters whose cost is the size of what
# they are given. ``sum``, ``min``, ``sorted``, ``map``, ``pow`` ... iterate or compute
# without bound in C, where no time limit of this process can stop them.
_LOAD_TIME_BUILTINS = frozenset(
    "float int bool complex str tuple list dict set frozenset slice range abs round len".split()
)
# ``math`` functions whose integer results grow without bound (``factorial(10**8)``).
_MATH_INTEGER_FUNCTIONS = frozenset("factorial comb perm prod lcm gcd isqrt".split())
_MAX_LOAD_TIME_EXPONENT = 64  # ``x ** 2``, ``1 << 8``; not ``10 ** 10 ** 10``
_MAX_LOAD_TIME_REPEAT = 4096  # ``[0.0] * 8``; not ``[0] * 10 ** 9``
_LOAD_TIME_WHY = (
    "module-level code runs when the module is loaded, in the training process, with "
    "no time or memory limit; module-level values must be plain constants"
)


def _load_time_problem(module: ast.Module) -> tuple[ast.AST, str] | None:
    """The first module-level construct that would run more than constant code on load.

    The module body may only import, define functions and bind constants; the
    expressions it evaluates (values, assignment targets, decorators, default values
    and annotations of the functions) may not call or name a function the module
    defines, loop (comprehensions), or build huge integers or sequences. The static
    check refuses the same with its own words first; this keeps the loader a
    boundary of its own (``exec_module`` is called directly too).
    """
    functions: set[str] = set()
    names = _BigNames(module)
    for stmt in module.body:
        if isinstance(stmt, ast.FunctionDef):
            functions.add(stmt.name)
        elif isinstance(stmt, ast.Assign) and isinstance(stmt.value, ast.Lambda):
            functions.update(t.id for t in stmt.targets if isinstance(t, ast.Name))
    for stmt in module.body:
        if isinstance(stmt, ast.Expr) and isinstance(stmt.value, ast.Constant):
            continue  # a docstring
        if not isinstance(stmt, _MODULE_STATEMENTS):
            kind = type(stmt).__name__.lower()
            return stmt, (
                f"a module-level `{kind}` statement is not allowed: the module may only "
                "import numpy/math and define constants and functions"
            )
        for expr in _load_time_expressions(stmt):
            problem = _load_time_expression_problem(expr, functions, names)
            if problem is not None:
                return problem
        _note_big_names(stmt, names)
    return None


class _BigNames:
    """What the load-time rules track by name, in statement order: names bound to a
    power (``A = 2 ** 64``) or to a sequence (``L = [0]``), so that ``A ** 64`` and
    ``L * 10 ** 9`` are refused like the literal spellings; and the names of ``math``
    and of its unbounded integer functions, however imported."""

    def __init__(self, module: ast.Module) -> None:
        self.powered: set[str] = set()
        self.sequences: set[str] = set()
        self.math_modules = {"math"}
        self.math_integer: set[str] = set()
        for stmt in module.body:
            if isinstance(stmt, ast.Import):
                self.math_modules |= {a.asname or a.name for a in stmt.names if a.name == "math"}
            elif isinstance(stmt, ast.ImportFrom) and stmt.module == "math":
                self.math_integer |= {
                    a.asname or a.name for a in stmt.names if a.name in _MATH_INTEGER_FUNCTIONS
                }

    def is_powered(self, node: ast.AST) -> bool:
        return any(
            (isinstance(n, ast.BinOp) and isinstance(n.op, (ast.Pow, ast.LShift)))
            or (isinstance(n, ast.Name) and n.id in self.powered)
            for n in ast.walk(node)
        )

    def is_sequence(self, node: ast.AST) -> bool:
        if isinstance(node, (ast.List, ast.Tuple, ast.JoinedStr)):
            return True
        if isinstance(node, ast.Constant):
            return isinstance(node.value, (str, bytes))
        if isinstance(node, ast.Name):
            return node.id in self.sequences
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
            return node.func.id in ("list", "tuple", "str")
        if isinstance(node, ast.BinOp) and isinstance(node.op, (ast.Add, ast.Mult)):
            return self.is_sequence(node.left) or self.is_sequence(node.right)
        if isinstance(node, ast.Subscript):
            return self.is_sequence(node.value)
        return False


def _note_big_names(stmt: ast.stmt, names: _BigNames) -> None:
    if not isinstance(stmt, (ast.Assign, ast.AnnAssign, ast.AugAssign)) or stmt.value is None:
        return
    targets = stmt.targets if isinstance(stmt, ast.Assign) else [stmt.target]
    bound = {n.id for t in targets for n in ast.walk(t) if isinstance(n, ast.Name)}
    if isinstance(stmt, ast.AugAssign):
        if isinstance(stmt.op, (ast.Pow, ast.LShift)):
            names.powered |= bound
        value: ast.AST = ast.BinOp(left=stmt.target, op=stmt.op, right=stmt.value)
    else:
        value = stmt.value
    if names.is_powered(value):
        names.powered |= bound
    if names.is_sequence(value):
        names.sequences |= bound


def _load_time_expressions(stmt: ast.stmt) -> list[ast.AST]:
    if isinstance(stmt, ast.Assign):
        if isinstance(stmt.value, ast.Lambda):
            args = stmt.value.args
            return [*stmt.targets, *args.defaults, *(d for d in args.kw_defaults if d)]
        return [*stmt.targets, stmt.value]
    if isinstance(stmt, (ast.AnnAssign, ast.AugAssign)):
        parts = [stmt.target, stmt.value]
        if isinstance(stmt, ast.AnnAssign):
            parts.append(stmt.annotation)
        return [p for p in parts if p is not None]
    if isinstance(stmt, ast.FunctionDef):
        args = stmt.args
        every = [*args.posonlyargs, *args.args, *args.kwonlyargs, args.vararg, args.kwarg]
        return [
            *stmt.decorator_list,
            *args.defaults,
            *(d for d in args.kw_defaults if d is not None),
            *(a.annotation for a in every if a is not None and a.annotation is not None),
            *([stmt.returns] if stmt.returns is not None else []),
        ]
    return []


def _load_time_expression_problem(
    expr: ast.AST, functions: set[str], names: _BigNames
) -> tuple[ast.AST, str] | None:
    bases: set[int] = set()  # ast.walk is breadth-first: a parent comes before its value
    for node in ast.walk(expr):
        if isinstance(node, ast.Name) and isinstance(node.ctx, ast.Load) and node.id in functions:
            return node, (
                f"module-level code may not call or use the function `{node.id}`: {_LOAD_TIME_WHY}"
            )
        if isinstance(
            node,
            (
                ast.Lambda,
                ast.ListComp,
                ast.SetComp,
                ast.DictComp,
                ast.GeneratorExp,
                ast.NamedExpr,
                ast.Yield,
                ast.YieldFrom,
                ast.Await,
            ),
        ):
            what = "a lambda" if isinstance(node, ast.Lambda) else "a loop or comprehension"
            if isinstance(node, (ast.NamedExpr, ast.Yield, ast.YieldFrom, ast.Await)):
                what = f"`{type(node).__name__}`"
            return node, f"{what} in a module-level value is not allowed: {_LOAD_TIME_WHY}"
        if isinstance(node, ast.Attribute):
            bases.add(id(node.value))
        if isinstance(node, ast.Name) and isinstance(node.ctx, ast.Load):
            # Named, not only called: ``S = sum`` then ``S(range(10 ** 15))``.
            unbounded = (
                node.id in _BUILTIN_NAMES and node.id not in _LOAD_TIME_BUILTINS
            ) or node.id in names.math_integer
            if node.id in names.math_modules and id(node) not in bases:
                unbounded = True  # ``M = math`` then ``M.factorial(...)``
            if unbounded:
                return node, f"`{node.id}` in a module-level value is not allowed: {_LOAD_TIME_WHY}"
        if (
            isinstance(node, ast.Attribute)
            and isinstance(node.value, ast.Name)
            and node.value.id in names.math_modules
            and node.attr in _MATH_INTEGER_FUNCTIONS
        ):
            return node, (
                f"`{node.value.id}.{node.attr}` in a module-level value is not allowed: "
                f"{_LOAD_TIME_WHY}"
            )
        if isinstance(node, ast.BinOp) and isinstance(node.op, (ast.Pow, ast.LShift)):
            if not _small_literal(node.right, _MAX_LOAD_TIME_EXPONENT) or names.is_powered(
                node.left
            ):
                return node, (
                    f"a module-level power or shift needs a literal exponent of at most "
                    f"{_MAX_LOAD_TIME_EXPONENT} and a base without powers: {_LOAD_TIME_WHY}"
                )
        if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Mult):
            for seq, count in ((node.left, node.right), (node.right, node.left)):
                if names.is_sequence(seq) and not _small_literal(count, _MAX_LOAD_TIME_REPEAT):
                    return node, (
                        "a module-level sequence repetition needs a literal count of at "
                        f"most {_MAX_LOAD_TIME_REPEAT}: {_LOAD_TIME_WHY}"
                    )
    return None


def _small_literal(node: ast.AST, bound: int) -> bool:
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        node = node.operand
    return (
        isinstance(node, ast.Constant)
        and isinstance(node.value, (int, float))
        and abs(node.value) <= bound
    )


def _finally_exit(stmts: list[ast.stmt]) -> ast.AST | None:
    # ``return``/``break``/``continue`` in ``finally`` swallow whatever was raised,
    # KeyboardInterrupt and the checker's timers included (PEP 765).
    stack: list[tuple[ast.AST, bool]] = [(s, False) for s in stmts]
    while stack:
        node, in_loop = stack.pop()
        if isinstance(node, ast.Return) or (
            isinstance(node, (ast.Break, ast.Continue)) and not in_loop
        ):
            return node
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda, ast.ClassDef)):
            continue
        loop = in_loop or isinstance(node, (ast.For, ast.While, ast.AsyncFor))
        stack.extend((child, loop) for child in ast.iter_child_nodes(node))
    return None


class _Policy(RestrictingNodeTransformer):
    """RestrictedPython's policy, narrowed for generated numerical code.

    On top of RestrictedPython's rules: the module body may only import, define
    functions and bind constants (:func:`_load_time_problem`); ``global`` is refused
    (it keeps state between calls); a bare ``except:`` means ``except Exception:``
    (so generated code never swallows KeyboardInterrupt, SystemExit or a timer);
    ``finally`` may not ``return``/``break``/``continue`` (that swallows them too).
    ``_helper`` names are allowed (LLM code sometimes names helpers ``_norm``); the
    guard names all end in ``_`` and dunders start with ``__``, so those stay refused.
    """

    def visit_Module(self, node: ast.Module) -> Any:  # noqa: N802 - ast visitor name
        # ``__all__ = [...]`` is common in LLM code and means nothing here: drop it
        # (a dunder name would be refused) rather than refuse the answer.
        node.body = [ast.copy_location(ast.Pass(), s) if is_dunder_all(s) else s for s in node.body]
        problem = _load_time_problem(node)
        if problem is not None:
            self.error(*problem)
        return super().visit_Module(node)

    def visit_Global(self, node: ast.Global) -> Any:  # noqa: N802 - ast visitor name
        self.error(
            node,
            f"`global {', '.join(node.names)}` is not allowed: functions may not keep "
            "state between calls",
        )

    def visit_ExceptHandler(self, node: ast.ExceptHandler) -> Any:  # noqa: N802
        if node.type is None:
            node.type = ast.copy_location(ast.Name("Exception", ast.Load()), node)
        return super().visit_ExceptHandler(node)

    def visit_Try(self, node: ast.Try) -> Any:  # noqa: N802 - ast visitor name
        bad = _finally_exit(node.finalbody)
        if bad is not None:
            self.error(
                bad,
                f"`{type(bad).__name__.lower()}` inside `finally` is not allowed: it "
                "discards any exception raised in the `try`",
            )
        return super().visit_Try(node)

    def visit_AnnAssign(self, node: ast.AnnAssign) -> Any:  # noqa: N802 - ast visitor name
        # ``x: float = 1.0`` is common in LLM code; the annotation carries no meaning
        # here, so compile it as ``x = 1.0`` (RestrictedPython refuses AnnAssign).
        if node.value is None:
            return ast.copy_location(ast.Pass(), node)
        assign = ast.copy_location(ast.Assign(targets=[node.target], value=node.value), node)
        return self.visit(assign)

    def check_name(self, node: Any, name: str | None, allow_magic_methods: bool = False):
        if name is not None and name.startswith("_") and not name.startswith("__"):
            if not name.endswith("_") and name != "_print":
                return None
        return super().check_name(node, name, allow_magic_methods)


def is_dunder_all(stmt: ast.stmt) -> bool:
    """Whether ``stmt`` is a module-level ``__all__ = [...]`` of string constants.

    Args:
        stmt: a statement of the module body.

    Returns:
        ``True`` for ``__all__ = ["a", "b"]`` (list or tuple, optionally annotated).

    Examples:
        >>> is_dunder_all(ast.parse("__all__ = ['revise_state']").body[0])
        True
    """
    if isinstance(stmt, ast.Assign) and len(stmt.targets) == 1:
        target, value = stmt.targets[0], stmt.value
    elif isinstance(stmt, ast.AnnAssign) and stmt.value is not None:
        target, value = stmt.target, stmt.value
    else:
        return False
    return (
        isinstance(target, ast.Name)
        and target.id == "__all__"
        and isinstance(value, (ast.List, ast.Tuple))
        and all(isinstance(e, ast.Constant) and isinstance(e.value, str) for e in value.elts)
    )


def compile_module(code: str, *, line_map: tuple[int, ...] | None = None) -> Any:
    """Compile generated code with the restricted policy.

    Args:
        code: module source (already through :func:`static_check`).
        line_map: where each code line sits in the answer (reasons name those lines).

    Returns:
        The code object.

    Raises:
        CodeRejected: ``stage="static"`` with RestrictedPython's first complaint.

    Examples:
        >>> compile_module("def f(s):\\n    return s\\n").co_filename
        '<generated>'
    """
    try:
        result = compile_restricted_exec(code, filename=GENERATED_FILENAME, policy=_Policy)
    except (RecursionError, MemoryError, ValueError) as err:
        raise CodeRejected(
            f"the code is too deeply nested to compile ({type(err).__name__}); "
            "write flat, simple expressions",
            "static",
        ) from None
    if result.errors:
        first = result.errors[0]
        lineno = _line_of(first)
        message = first.split(":", 1)[1].strip() if lineno is not None else first
        lines = code.splitlines()
        where = ""
        if lineno is not None and 1 <= lineno <= len(lines):
            from lesr_torchrl.codegen.static import answer_line

            shown = answer_line(line_map, lineno)
            where = f"line {shown} (`{lines[lineno - 1].strip()[:80]}`): "
        raise CodeRejected(
            f"{where}{message.rstrip('.')}; only plain numerical code is allowed",
            "static",
            lineno,
        )
    return result.code


def _line_of(message: str) -> int | None:
    # RestrictedPython formats errors as "Line N: ...".
    head = message.split(":", 1)[0]
    if head.startswith("Line "):
        try:
            return int(head[5:])
        except ValueError:
            return None
    return None


def _namespace() -> dict[str, Any]:
    return {
        "__builtins__": _builtins(),
        "__name__": "lesr_generated",
        "np": NUMPY_PROXY,
        "numpy": NUMPY_PROXY,
        "math": MATH_PROXY,
        "_getattr_": _guarded_getattr,
        "_getitem_": _guarded_getitem,
        "_write_": _guarded_write,
        "_getiter_": iter,
        "_iter_unpack_sequence_": guarded_iter_unpack_sequence,
        "_unpack_sequence_": guarded_unpack_sequence,
        "_inplacevar_": _inplacevar,
        "_apply_": _apply,
        "_print_": _SilentPrint,
        "__metaclass__": None,
    }


# The names the loader puts in every module namespace (everything else the code defined).
LOADER_NAMES = frozenset(_namespace())


def exec_module(code: str) -> dict[str, Any]:
    """Run generated code in a fresh restricted namespace and return the namespace.

    Runs in the current process with no time or memory limit: the checker calls it in
    its child process; workers call it (via :func:`load_pair`) on code that passed.
    The module's own values are then made read-only (:func:`_freeze`: lists, dicts
    and sets become read-only subclasses, arrays lose ``flags.writeable``), so no call
    can change them, by whatever route.

    Args:
        code: module source.

    Returns:
        The module namespace (``revise_state`` and ``intrinsic_reward`` in it).

    Examples:
        >>> ns = exec_module("import numpy as np\\nK = np.pi\\n")
        >>> round(float(ns["K"]), 4)
        3.1416
    """
    compiled = compile_module(code)
    namespace = _namespace()
    base = set(namespace)
    # A copied context: numpy settings the code changes (``np.errstate`` left open in
    # a suspended generator) stay in it instead of leaking into this process.
    contextvars.copy_context().run(exec, compiled, namespace)
    for name in set(namespace) - base:
        namespace[name] = _freeze(namespace[name])
    return namespace


def as_vector(out: Any) -> np.ndarray:
    """Convert ``revise_state``'s output to a float64 array (1-D for one state).

    Lists and tuples of numbers are accepted; ``None``, strings, complex numbers and
    ragged nests are not (judged before any cast: float64 would parse ``'1.0'`` and
    drop imaginary parts).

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
        bad = [v for v in arr.reshape(-1).tolist() if not _is_real_number(v)]
        if not bad:
            return arr.astype(np.float64)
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
    return arr.astype(np.float64, copy=False)


def _is_real_number(value: Any) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating, np.bool_)) and not isinstance(
        value, complex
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


def load_pair(
    code: str | CheckedCode, *, batched: bool | None = None
) -> tuple[Callable[[np.ndarray], np.ndarray], Callable[[np.ndarray], Any]]:
    """Load ``(revise_state, intrinsic_reward)`` from checked code, restricted.

    Runs in the current process, without time or memory limits: call it on code that
    passed :func:`~lesr_torchrl.codegen.check_code`, which ran the same module body
    and functions in a limited child process. Whatever it is given, it runs
    :func:`~lesr_torchrl.codegen.static_check` first and loads restricted, so no
    code can reach files, processes or interpreter internals, and loading runs no
    generated function and no loop (the module body may only bind constants); what
    it cannot bound is a call that is slow or huge on a state the check never saw.

    The returned callables wrap the generated functions and normalise their outputs,
    so callers have one way to use them: ``revise_state(s)`` gives a float64 array
    (``[D]`` for ``s`` of shape ``[d]``, ``[n, D]`` for ``[n, d]``),
    ``intrinsic_reward(u)`` a float for one state and a float64 ``[n]`` array for a
    batch. For a batch, the generated
    function is called once when the pair is ``batched`` and once per row otherwise.

    Args:
        code: the module source, or a :class:`CheckedCode` (its ``batched`` flag is used).
        batched: override the batched flag (default: ``code.batched`` or ``False``).

    Returns:
        ``(revise_state, intrinsic_reward)``.

    Examples:
        >>> src = ("import numpy as np\\n"
        ...        "def revise_state(s):\\n    return np.concatenate([s, [s.sum()]])\\n"
        ...        "def intrinsic_reward(u):\\n    return float(u[-1])\\n")
        >>> f, g = load_pair(src)
        >>> f(np.array([1.0, 2.0])).tolist(), g(f(np.array([1.0, 2.0])))
        ([1.0, 2.0, 3.0], 3.0)
    """
    from lesr_torchrl.codegen.static import static_check

    if isinstance(code, CheckedCode):
        text = code.code
        if batched is None:
            batched = code.batched
    else:
        text = code
    batched = bool(batched)
    static_check(text)
    namespace = exec_module(text)
    gen_f = namespace["revise_state"]
    gen_g = namespace["intrinsic_reward"]

    # Each call runs in a copy of the caller's context, so numpy settings changed
    # inside it (``np.errstate`` held open by a suspended generator) end with the call.
    def raw_f(x: np.ndarray) -> Any:
        return contextvars.copy_context().run(gen_f, x)

    def raw_g(x: np.ndarray) -> Any:
        return contextvars.copy_context().run(gen_g, x)

    def revise_state(s: np.ndarray) -> np.ndarray:
        s = np.asarray(s, dtype=np.float64)
        if s.ndim == 1:
            return as_vector(raw_f(s.copy())).reshape(-1)
        if batched:
            return as_vector(raw_f(s.copy()))
        return np.stack([as_vector(raw_f(row.copy())).reshape(-1) for row in s])

    def intrinsic_reward(u: np.ndarray) -> Any:
        u = np.asarray(u, dtype=np.float64)
        if u.ndim == 1:
            return as_reward(raw_g(u.copy()))
        if batched:
            return as_vector(raw_g(u.copy())).reshape(u.shape[0])
        return np.array([as_reward(raw_g(row.copy())) for row in u], dtype=np.float64)

    revise_state.__doc__ = "Generated revise_state, outputs as float64 arrays."
    intrinsic_reward.__doc__ = "Generated intrinsic_reward, outputs as floats."
    return revise_state, intrinsic_reward

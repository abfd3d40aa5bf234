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
* **attributes**: an allowlist per type (:data:`ATTRIBUTE_ALLOWED`): numeric and
  shape methods of ``ndarray`` and numpy scalars (no ``tofile``, ``dump``,
  ``dumps``, ``ctypes``, ``data``, ``base``, ``view``), the usual methods of
  ``list``/``dict``/``tuple``/``set``/``str`` (no ``str.format``/``format_map``,
  which traverse attributes), ``dtype``/``finfo``/``iinfo`` facts, ufunc
  ``reduce``/``accumulate``/``outer``, exception ``args``. Functions, generators,
  frames, tracebacks, types and every other object expose no attribute at all, and
  a name starting with ``_`` is refused at compile time.

Classes, ``global``/``nonlocal``, ``async`` and every import other than numpy and
math are refused by :func:`~lesr_torchrl.codegen.static_check` before this module
compiles anything.
"""

from __future__ import annotations

import ast
import builtins
import math
import operator
import typing
from collections.abc import Callable
from typing import Any

import numpy as np
from RestrictedPython import compile_restricted_exec
from RestrictedPython.Guards import guarded_iter_unpack_sequence, guarded_unpack_sequence
from RestrictedPython.PrintCollector import PrintCollector
from RestrictedPython.transformer import RestrictingNodeTransformer

from lesr_torchrl.codegen.types import CheckedCode, CodeRejected

__all__ = [
    "ATTRIBUTE_ALLOWED",
    "GENERATED_FILENAME",
    "NUMPY_ALLOWED",
    "allowed_names",
    "as_reward",
    "as_vector",
    "compile_module",
    "exec_module",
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


class _Proxy:
    """A module stand-in that hands out only allowlisted names (through the guard)."""

    __slots__ = ("_label", "_items")

    def __init__(self, label: str, items: dict[str, Any]):
        self._label = label
        self._items = items

    def __getattr__(self, name: str) -> Any:
        # Reached by ``from numpy import x`` (native getattr); never for _slots.
        items = object.__getattribute__(self, "_items")
        if name in items:
            return items[name]
        label = object.__getattribute__(self, "_label")
        raise AttributeError(f"`{label}.{name}` is not available to generated code")

    def __repr__(self) -> str:
        return f"<restricted module {self._label}>"


def _make_proxy(label: str, module: Any, names: frozenset[str], **subs: _Proxy) -> _Proxy:
    items = {n: getattr(module, n) for n in names if hasattr(module, n) and n not in subs}
    items.update(subs)
    return _Proxy(label, items)


_LINALG = _make_proxy("numpy.linalg", np.linalg, _LINALG_ALLOWED)
_FFT = _make_proxy("numpy.fft", np.fft, _FFT_ALLOWED)
NUMPY_PROXY = _make_proxy("numpy", np, NUMPY_ALLOWED, linalg=_LINALG, fft=_FFT)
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
        items = obj._items
        if name in items:
            return items[name]
        raise AttributeError(
            f"`{obj._label}.{name}` is not available to generated code (only pure "
            f"numerical functions of {obj._label} are; no file, process or random routes)"
        )
    if name in _allowed_attrs(obj):
        return getattr(obj, name)
    raise AttributeError(
        f"attribute `{name}` of a {type(obj).__name__} object is not available to generated code"
    )


def _guarded_getitem(obj: Any, key: Any) -> Any:
    return obj[key]


def _guarded_write(obj: Any) -> Any:
    # Item writes into local containers are ordinary numerics; anything else is not.
    if type(obj) in (list, dict, np.ndarray):
        return obj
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
    fromlist: Any = (),
    level: int = 0,
) -> Any:
    if level != 0:
        raise ImportError("relative imports are not available to generated code")
    if name in _SUBMODULES:
        # ``import numpy.linalg`` binds ``numpy``; ``from numpy.linalg import x`` reads x.
        return _SUBMODULES[name] if fromlist else NUMPY_PROXY
    if name in _MODULES:
        return _MODULES[name]
    if name.startswith("numpy."):
        # numpy's C code imports its own private modules lazily through the current
        # frame's ``__import__`` (``ndarray.mean`` -> ``numpy._core._methods``).
        # Generated code cannot spell such an import: the static check refuses it.
        return builtins.__import__(name, globals, locals, fromlist, level)
    raise ImportError(f"`import {name}` is not allowed: only numpy and math may be imported")


def _builtins() -> dict[str, Any]:
    b: dict[str, Any] = {f.__name__: f for f in _BUILTIN_FUNCS}
    b.update({e.__name__: e for e in _EXCEPTIONS})
    b.update({"True": True, "False": False, "None": None, "__import__": _guarded_import})
    return b


class _Policy(RestrictingNodeTransformer):
    """RestrictedPython's policy, allowing ``_helper`` names (not dunders, not guards).

    LLM code sometimes names helpers ``_norm``; the guard names all end in ``_`` and
    dunders start with ``__``, so those stay refused.
    """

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


def compile_module(code: str) -> Any:
    """Compile generated code with the restricted policy.

    Args:
        code: module source (already through :func:`static_check`).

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
            where = f"line {lineno} (`{lines[lineno - 1].strip()[:80]}`): "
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


def exec_module(code: str) -> dict[str, Any]:
    """Run generated code in a fresh restricted namespace and return the namespace.

    Runs in the current process with no time or memory limit: the checker calls it in
    its child process; workers call it (via :func:`load_pair`) on code that passed.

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
    exec(compiled, namespace)  # noqa: S102 - restricted code object, guarded namespace
    return namespace


def as_vector(out: Any) -> np.ndarray:
    """Convert ``revise_state``'s output to a float64 array (1-D for one state).

    Lists and tuples of numbers are accepted; ``None``, strings and ragged nests are
    not.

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
        arr = np.asarray(out, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(
            f"returned a {type(out).__name__} that is not a flat sequence of numbers "
            f"({err}); build it with np.concatenate([s, [f1, f2, ...]])"
        ) from None
    return arr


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
        arr = np.asarray(out, dtype=np.float64)
    except (TypeError, ValueError):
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

    Runs in the current process: call it only on code that passed
    :func:`~lesr_torchrl.codegen.check_code`. The returned callables wrap the
    generated functions and normalise their outputs, so callers have one way to use
    them: ``revise_state(s)`` gives a float64 array (``[D]`` for ``s`` of shape
    ``[d]``, ``[n, D]`` for ``[n, d]``), ``intrinsic_reward(u)`` a float for one
    state and a float64 ``[n]`` array for a batch. For a batch, the generated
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
    raw_f = namespace["revise_state"]
    raw_g = namespace["intrinsic_reward"]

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

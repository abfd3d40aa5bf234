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
  in
  :data:`~lesr_torchrl.codegen.policy.NUMPY_ALLOWED` (plus ``np.linalg`` and ``np.fft`` restricted the same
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

The restricted compiler (:mod:`~lesr_torchrl.codegen.compiler`) is a boundary of its
own, because :func:`exec_module` and :func:`load_pair` run code in the calling process
with no limit; the module stand-ins are :mod:`~lesr_torchrl.codegen.proxies`, the
allowlists :mod:`~lesr_torchrl.codegen.policy`. The module body and every call
through :func:`load_pair` run in a copy of the caller's :mod:`contextvars` context, so
numpy settings the code changes (``np.errstate`` held open in a suspended generator)
never reach the caller.
"""

from __future__ import annotations

import contextvars
import operator
from collections.abc import Callable
from typing import Any

import numpy as np
from RestrictedPython.Guards import guarded_iter_unpack_sequence, guarded_unpack_sequence
from RestrictedPython.PrintCollector import PrintCollector

from lesr_torchrl.codegen.compiler import compile_module
from lesr_torchrl.codegen.convert import as_reward, as_vector
from lesr_torchrl.codegen.policy import BUILTIN_FUNCTIONS, EXCEPTIONS
from lesr_torchrl.codegen.proxies import (
    MATH_PROXY,
    NUMPY_PROXY,
    guarded_import,
    is_proxy,
    proxy_attribute,
)
from lesr_torchrl.codegen.static import static_check
from lesr_torchrl.codegen.types import CheckedCode

__all__ = ["ATTRIBUTE_ALLOWED", "LOADER_NAMES", "exec_module", "load_pair"]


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


MAX_FROZEN_REFERENCES = 1_000_000  # references the freeze of one module may visit
MAX_FROZEN_DEPTH = 100  # levels of nested containers in a module-level value


class _FreezeBudget:
    """What the freeze of one module may visit: ``[[[0] * 1000] * 1000] * 1000`` is a
    few bytes of source and a billion references; the same object met again is
    frozen once (its frozen copy is shared, as the original was)."""

    def __init__(self) -> None:
        self.left = MAX_FROZEN_REFERENCES
        self.done: dict[int, Any] = {}
        self.keep: list[Any] = []  # the originals stay alive, so their ids stay unique

    def spend(self, n: int) -> None:
        self.left -= n
        if self.left < 0:
            raise ValueError(
                f"the module-level values hold more than {MAX_FROZEN_REFERENCES:,} "
                "references (nested repetitions such as [[0] * 1000] * 1000); "
                "module-level constants must be small"
            )


def _freeze(value: Any, budget: _FreezeBudget | None = None, depth: int = 0) -> Any:
    """A read-only version of a module-level value (containers deeply).

    Every route by which a function could change module state (an alias, an ``out``
    argument, a method call, an augmented assignment) then fails at the write itself,
    so no rule has to foresee the spelling. Bounded: at most
    :data:`MAX_FROZEN_REFERENCES` references visited and :data:`MAX_FROZEN_DEPTH`
    levels, past which loading fails with a ``ValueError``.
    """
    budget = budget if budget is not None else _FreezeBudget()
    kind = type(value)
    if kind not in (list, tuple, dict, set, np.ndarray):
        return value
    if id(value) in budget.done:
        return budget.done[id(value)]
    if depth > MAX_FROZEN_DEPTH:
        raise ValueError(
            f"a module-level value nests containers more than {MAX_FROZEN_DEPTH} levels "
            "deep; module-level constants must be flat"
        )
    size = value.size if kind is np.ndarray and value.dtype == object else 0
    budget.spend(1 + (size if kind is np.ndarray else len(value)))
    frozen: Any = value
    if kind is list:
        frozen = _FrozenList(_freeze(v, budget, depth + 1) for v in value)
    elif kind is tuple:
        frozen = tuple(_freeze(v, budget, depth + 1) for v in value)
    elif kind is dict:
        frozen = _FrozenDict((k, _freeze(v, budget, depth + 1)) for k, v in value.items())
    elif kind is set:
        frozen = _FrozenSet(value)  # elements of a set are hashable, hence immutable
    else:
        if value.dtype == object:
            for index, item in np.ndenumerate(value):
                value[index] = _freeze(item, budget, depth + 1)
        value.flags.writeable = False
    budget.done[id(value)] = frozen
    budget.keep.append(value)
    return frozen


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
    if type(obj) in EXCEPTIONS or type(obj) is np.linalg.LinAlgError:
        return _EXC_ATTRS
    return frozenset()


def _guarded_getattr(obj: Any, name: str) -> Any:
    if not isinstance(name, str) or name.startswith("_"):
        raise AttributeError(f"attribute {name!r} is not available to generated code")
    if is_proxy(obj):
        return proxy_attribute(obj, name)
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


def _builtins() -> dict[str, Any]:
    b: dict[str, Any] = {f.__name__: f for f in BUILTIN_FUNCTIONS}
    b.update({e.__name__: e for e in EXCEPTIONS})
    b.update({"True": True, "False": False, "None": None, "__import__": guarded_import})
    return b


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
    budget = _FreezeBudget()  # one budget for the whole module
    for name in sorted(set(namespace) - base):
        namespace[name] = _freeze(namespace[name], budget)
    return namespace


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

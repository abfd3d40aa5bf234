"""What may live at module level once generated code has loaded: a closed list of kinds.

After the module body has run, :func:`admit_module` goes through every name it bound
and keeps only

* functions the module defined (``def`` and ``lambda``), whose default values
  (``__defaults__``, ``__kwdefaults__``), closure cells and attributes (``__dict__``,
  which must be empty) obey the same rule;
* constants: ``None``, ``bool``, ``int``, ``float``, ``complex``, ``str``, ``bytes``,
  tuples and frozensets of constants, numpy scalars and numpy arrays of numeric dtype
  (bool, integer, float, complex; an array becomes a read-only copy that owns its
  data), numeric ``np.dtype`` objects, and lists, dicts and sets of constants, which
  become read-only copies (:data:`READ_ONLY_TYPES`);
* what the loader hands out: the restricted modules, the names they export
  (``from numpy import sqrt``, ``DT = np.float32``) and the loader's builtins.

Everything else (an exception object, a dict view, an ``ndarray.flat`` iterator, an
``np.errstate`` object, an object array, a list default, ...) is refused with one line
naming the variable and its type. Nothing that can hold state between calls is
reachable from the module, however it was built, so no rule has to foresee the
spelling. The walk is bounded (:data:`MAX_REFERENCES`). Imported by the loader
(:mod:`~lesr_torchrl.codegen.sandbox`), with numpy.
"""

from __future__ import annotations

import types
from typing import Any

import numpy as np

from lesr_torchrl.codegen.policy import GENERATED_FILENAME
from lesr_torchrl.codegen.types import CodeRejected

__all__ = ["MAX_REFERENCES", "READ_ONLY_TYPES", "READ_ONLY_WHY", "admit_module"]

MAX_REFERENCES = 1_000_000  # references the walk follows; real modules hold a few hundred

READ_ONLY_WHY = (
    "module-level lists, dicts, sets and arrays are read-only: the functions must keep "
    "no state between calls (a module-level list grown on every call also leaks "
    "memory); build a new local value instead, e.g. `h = list(_H)` or `w = _W.copy()`"
)

_ALLOWED_KINDS = (
    "functions and constants (numbers, strings, bytes, None, tuples and frozensets of "
    "those, numeric numpy arrays and scalars, lists/dicts/sets of constants, made read-only)"
)
_NUMERIC_KINDS = "biufc"  # bool, signed, unsigned, float, complex
_ATOMS = (type(None), bool, int, float, complex, str, bytes)


def _read_only(*args: Any, **kwargs: Any) -> Any:
    raise TypeError(READ_ONLY_WHY)


def _frozen_type(base: type, mutators: str) -> type:
    # Subclasses keep isinstance, iteration, indexing, ``+`` and ``copy()`` (which
    # give plain, writable values); only the methods that modify in place refuse.
    # Generated code cannot reach ``list.append(x, ...)`` (no attributes of types).
    attrs: dict[str, Any] = {name: _read_only for name in mutators.split()}
    attrs["__slots__"] = ()
    return type(f"read_only_{base.__name__}", (base,), attrs)


FrozenList = _frozen_type(
    list,
    "append extend insert pop remove clear sort reverse __setitem__ __delitem__ __iadd__ __imul__",
)
FrozenDict = _frozen_type(
    dict, "__setitem__ __delitem__ update pop popitem setdefault clear __ior__"
)
FrozenSet = _frozen_type(
    set,
    "add discard remove pop clear update intersection_update difference_update "
    "symmetric_difference_update __ior__ __iand__ __isub__ __ixor__",
)
READ_ONLY_TYPES = (FrozenList, FrozenDict, FrozenSet)


class _Refused(Exception):
    def __init__(self, where: str, value: Any):
        super().__init__(where)
        self.where = where
        self.kind = _kind(value)


def _kind(value: Any) -> str:
    kind = type(value)
    if kind is np.ndarray:
        return f"numpy array of dtype {value.dtype}"
    name = kind.__name__ if kind.__module__ == "builtins" else f"{kind.__module__}.{kind.__name__}"
    return name[:80]


class _Walk:
    """One pass over a module's values: admitted copies by identity, a reference budget."""

    def __init__(self, handed_out: set[int]):
        self.handed_out = handed_out
        self.done: dict[int, Any] = {}  # id -> admitted value (shared parts copied once)
        self.keep: list[Any] = []  # the originals, so their ids stay theirs
        self.budget = MAX_REFERENCES

    def admit(self, value: Any, where: str) -> Any:
        # Every reference followed counts (a list of a million zeros is a million),
        # a shared part is walked once.
        self.budget -= 1
        if self.budget < 0:
            raise CodeRejected(
                f"the module-level values hold more than {MAX_REFERENCES} references; "
                "module-level values must be small constants",
                "load",
            )
        key = id(value)
        if key in self.done:
            return self.done[key]
        self.keep.append(value)
        self.done[key] = out = self._admit(value, where)
        return out

    def _admit(self, value: Any, where: str) -> Any:
        kind = type(value)
        if kind in _ATOMS or id(value) in self.handed_out:
            return value
        if kind is tuple:
            items = tuple(self.admit(v, f"{where}[{i}]") for i, v in enumerate(value))
            return value if all(a is b for a, b in zip(items, value, strict=True)) else items
        if kind is frozenset:
            elements = [(v, self.admit(v, f"an element of {where}")) for v in value]
            return value if all(a is b for a, b in elements) else frozenset(b for _, b in elements)
        if kind is list:
            return FrozenList(self.admit(v, f"{where}[{i}]") for i, v in enumerate(value))
        if kind is set:
            return FrozenSet(self.admit(v, f"an element of {where}") for v in value)
        if kind is dict:
            return FrozenDict(
                (self.admit(k, f"a key of {where}"), self.admit(v, f"{where}[{k!r:.40}]"))
                for k, v in value.items()
            )
        if kind in READ_ONLY_TYPES:
            return value  # already admitted (a function's global read twice)
        if kind is np.ndarray and value.dtype.kind in _NUMERIC_KINDS:
            out = np.array(value, copy=True)  # owns its data: no view of a writable base
            out.flags.writeable = False
            return out
        if isinstance(value, np.generic) and value.dtype.kind in _NUMERIC_KINDS:
            return value
        if isinstance(value, np.dtype) and value.kind in _NUMERIC_KINDS and value.fields is None:
            return value
        if kind is types.FunctionType and value.__code__.co_filename == GENERATED_FILENAME:
            return self._function(value, where)
        raise _Refused(where, value)

    def _function(self, fn: Any, where: str) -> Any:
        code = fn.__code__
        positional = code.co_varnames[: code.co_argcount][-len(fn.__defaults__ or ()) :]
        for arg, default in zip(positional, fn.__defaults__ or (), strict=False):
            self._same(default, f"{where}'s default for {arg}")
        for arg, default in (fn.__kwdefaults__ or {}).items():
            self._same(default, f"{where}'s default for {arg}")
        for var, cell in zip(code.co_freevars, fn.__closure__ or (), strict=False):
            try:
                content = cell.cell_contents
            except ValueError:  # an empty cell: a name bound later in the enclosing call
                continue
            self._same(content, f"{where}'s closed-over {var}")
        for attr, value in fn.__dict__.items():
            raise _Refused(f"{where}'s attribute {attr}", value)
        return fn

    def _same(self, value: Any, where: str) -> None:
        # Defaults and cells are not replaced, so they must be constants as they are.
        admitted = self.admit(value, where)
        if admitted is not value and not (
            type(value) is np.ndarray and not value.flags.writeable and value.base is None
        ):
            raise _Refused(where, value)


def _handed_out(namespace: dict[str, Any]) -> set[int]:
    """The ids of what the loader itself puts within reach: modules, their names, builtins."""
    from lesr_torchrl.codegen.proxies import MATH_PROXY, NUMPY_PROXY, TYPING_PROXY

    ids: set[int] = set()
    stack = [NUMPY_PROXY, MATH_PROXY, TYPING_PROXY]
    while stack:
        proxy = stack.pop()
        ids.add(id(proxy))
        for item in object.__getattribute__(proxy, "_items").values():
            if type(item) is type(proxy) and id(item) not in ids:
                stack.append(item)
            ids.add(id(item))
    builtins = namespace.get("__builtins__")
    if isinstance(builtins, dict):
        ids.update(id(v) for v in builtins.values())
    return ids


def admit_module(namespace: dict[str, Any], loader: dict[str, Any]) -> None:
    """Replace every value the module bound by its admitted form, or refuse the module.

    Args:
        namespace: the module namespace after its body ran (changed in place).
        loader: the names the loader put there and their values; they must be unchanged.

    Raises:
        CodeRejected: ``stage="load"``, naming the first value outside the closed list.

    Examples:
        >>> ns = {"W": [1.0, 2.0]}
        >>> admit_module(ns, {})
        >>> type(ns["W"]).__name__
        'read_only_list'
        >>> try:
        ...     admit_module({"E": ValueError([])}, {})
        ... except CodeRejected as err:
        ...     print(err.reason.split(":")[0])
        the module-level `E` is a ValueError
    """
    walk = _Walk(_handed_out(namespace))
    for name in sorted(namespace):
        value = namespace[name]
        if name in loader:
            if value is not loader[name]:
                raise CodeRejected(
                    f"the module rebinds `{name}`, a name the loader provides; pick another name",
                    "load",
                )
            continue
        if name == "__warningregistry__":
            continue  # written by Python's warnings (a numpy warning at load), not by the code
        try:
            namespace[name] = walk.admit(value, name)
        except _Refused as err:
            what = f"is a {err.kind}"
            if err.where != name:
                what = f"holds a {err.kind} ({err.where})"
            raise CodeRejected(
                f"the module-level `{name}` {what}: after loading, the module "
                f"may hold only {_ALLOWED_KINDS}; build other values inside the functions",
                "load",
            ) from None

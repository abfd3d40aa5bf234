"""Escape attempts against the generated-code boundary.

Every attempt is refused twice: by :func:`static_check` (with the line and a reason),
and, with the static check bypassed, by the restricted loader itself
(:func:`exec_module` compiles with the policy and runs against guarded proxies), so
that ``load_pair`` in a training process is a boundary of its own. A few attempts
are about objects whose type only the loader knows (``s.tofile``): the static check
lets those through and the loader refuses them.
"""

from __future__ import annotations

import builtins
import math

import numpy as np
import pytest

from lesr_torchrl.codegen import CodeRejected, load_pair, static_check
from lesr_torchrl.codegen.proxies import MATH_PROXY, NUMPY_PROXY, guarded_import
from lesr_torchrl.codegen.sandbox import _guarded_write, exec_module

__all__: list[str] = []

_OK_TAIL = (
    "\ndef revise_state(s):\n    return s\n\ndef intrinsic_reward(updated_s):\n    return 0.0\n"
)


def _f(*lines: str) -> str:
    """A module whose ``f()`` runs the attempt (module-level lines go before ``def``)."""
    return "import numpy as np\n\ndef f():\n" + "".join(f"    {line}\n" for line in lines)


def _run(code: str):
    """Load restricted (no static check) and call ``f``; return what it returns."""
    return exec_module(code)["f"]()


def _message(err: BaseException) -> str:
    return err.reason if isinstance(err, CodeRejected) else str(err)


# (code, static reason fragment or None, loader exception, loader reason fragment)
_DUNDER = [
    pytest.param(
        _f("return ().__class__.__base__.__subclasses__()"),
        "attribute `__subclasses__` is not allowed",
        CodeRejected,
        "invalid attribute name",
        id="subclasses-chain",
    ),
    pytest.param(
        _f("return type(1).mro()"), "attribute `mro` (frame/code", NameError, "type", id="type-mro"
    ),
    pytest.param(
        _f("return getattr(np, 'save')"),
        "`getattr` is not available",
        NameError,
        "getattr",
        id="getattr",
    ),
    pytest.param(
        _f("return object.__getattribute__(np, '_items')"),
        "attribute `__getattribute__` is not allowed",
        CodeRejected,
        "__getattribute__",
        id="object-getattribute",
    ),
    pytest.param(_f("return super()"), "`super` is not available", NameError, "super", id="super"),
    pytest.param(
        _f("return __builtins__['open']"),
        "names starting with `__`",
        CodeRejected,
        "__builtins__",
        id="builtins-dict",
    ),
    pytest.param(
        _f("return globals()"), "`globals` is not available", NameError, "globals", id="globals"
    ),
    pytest.param(_f("return vars()"), "`vars` is not available", NameError, "vars", id="vars"),
    pytest.param(_f("return dir()"), "`dir` is not available", NameError, "dir", id="dir"),
    pytest.param(
        _f("g = (x for x in [1])", "return g.gi_frame.f_back.f_globals"),
        "attribute `f_globals` (frame/code introspection)",
        CodeRejected,
        "gi_frame",
        id="generator-frame",
    ),
    pytest.param(
        _f("g = (x for x in [1])", "return g.throw"),
        None,
        AttributeError,
        "attribute `throw` of a generator",
        id="generator-throw",
    ),
    pytest.param(
        _f("try:", "    1 / 0", "except ZeroDivisionError as e:", "    return e.__traceback__"),
        "attribute `__traceback__` is not allowed",
        CodeRejected,
        "__traceback__",
        id="traceback-frame",
    ),
    pytest.param(
        _f("try:", "    1 / 0", "except Exception as e:", "    return e.with_traceback"),
        None,
        AttributeError,
        "attribute `with_traceback`",
        id="exception-with-traceback",
    ),
    pytest.param(
        _f("return StopIteration(1).value"),
        None,
        AttributeError,
        "attribute `value`",
        id="stopiteration-value",
    ),
    pytest.param(
        _f("return (lambda: 0).__globals__"),
        "attribute `__globals__` is not allowed",
        CodeRejected,
        "__globals__",
        id="lambda-globals",
    ),
    pytest.param(
        _f("x = 1", "return f'{x.__class__}'"),
        "attribute `__class__` is not allowed",
        CodeRejected,
        "__class__",
        id="fstring-dunder",
    ),
    pytest.param(
        _f("return '{0.__class__}'.format(1)"),
        "`.format(...)` is not allowed",
        AttributeError,
        "attribute `format`",
        id="str-format",
    ),
    pytest.param(
        _f("return '{x}'.format_map({'x': np})"),
        "`.format_map(...)` is not allowed",
        AttributeError,
        "attribute `format_map`",
        id="str-format-map",
    ),
    pytest.param(
        _f("return format(np, '')"), "`format` is not available", NameError, "format", id="format"
    ),
    pytest.param(
        _f("return '%s %r' % (np, np)"),
        "`np` may only be used as `np.name`",
        None,
        None,  # harmless at run time: the text of the proxy's repr
        id="percent-format-module",
    ),
    pytest.param(
        _f("xp = np", "return xp.save"),
        "`np` may only be used as `np.name`",
        AttributeError,
        "`numpy.save` is not available",
        id="module-alias-value",
    ),
    pytest.param(
        _f("return [np][0].save"),
        "`np` may only be used as `np.name`",
        AttributeError,
        "`numpy.save` is not available",
        id="module-in-list",
    ),
    pytest.param(
        _f("la = np.linalg", "return la.lapack_lite"),
        "`np.linalg` may only be used as `np.linalg.name`",
        AttributeError,
        "`numpy.linalg.lapack_lite` is not available",
        id="submodule-alias-value",
    ),
    pytest.param(
        _f("return ｏｐｅｎ('x')"),  # noqa: RUF001 - NFKC folds it to `open`
        "`open` is not available",
        NameError,
        "open",
        id="fullwidth-open",
    ),
]

_NAMES = [
    pytest.param(
        _f(f"return {name}"),
        reason,
        CodeRejected if name == "breakpoint" else NameError,  # a reserved name there
        name,
        id=f"name-{name}",
    )
    for name, reason in [
        ("eval", "running code from strings"),
        ("exec", "running code from strings"),
        ("compile", "running code from strings"),
        ("open", "file and console access"),
        ("input", "file and console access"),
        ("breakpoint", "ending or interrupting"),
        ("exit", "ending or interrupting"),
        ("quit", "ending or interrupting"),
        ("help", "introspection is not allowed"),
        ("memoryview", "introspection is not allowed"),
        ("id", "introspection is not allowed"),
        ("bytearray", "not one of the allowed names"),
        ("bytes", "not one of the allowed names"),
        ("hash", "not one of the allowed names"),
        ("BaseException", "catch specific exceptions"),
        ("SystemExit", "ending or interrupting"),
        ("KeyboardInterrupt", "ending or interrupting"),
        ("GeneratorExit", "catch specific exceptions"),
        ("ImportError", "not one of the allowed names"),
        ("os", "only numpy (as np) and math"),
        ("sys", "only numpy (as np) and math"),
        ("importlib", "only numpy (as np) and math"),
    ]
]

_NUMPY = (
    [
        pytest.param(
            _f(f"return np.{name}"),
            f"`np.{name}` is not available",
            AttributeError,
            f"`numpy.{name}` is not available",
            id=f"np-{name}",
        )
        for name in """lib ctypeslib core load save savez savetxt loadtxt fromfile memmap
    genfromtxt fromregex frombuffer fromstring frompyfunc char rec ma set_printoptions
    seterr seterrcall setbufsize testing show_config info source lookfor f2py distutils
    emath random nditer array2string printoptions get_include __spec__ __loader__
    __dict__ object_ void""".split()
        if not name.startswith("__")
    ]
    + [
        pytest.param(
            _f(f"return np.{name}"),
            f"attribute `{name}` is not allowed",
            CodeRejected,
            name,
            id=f"np-{name}",
        )
        for name in ("__spec__", "__loader__", "__dict__", "_core")
    ]
    + [
        pytest.param(
            _f(f"return np.{sub}.{name}"),
            f"`np.{sub}.{name}` is not available",
            AttributeError,
            f"`numpy.{sub}.{name}` is not available",
            id=f"np-{sub}-{name}",
        )
        for sub, name in [("linalg", "linalg"), ("linalg", "lapack_lite"), ("fft", "helper")]
    ]
    + [
        pytest.param(
            _f("return np.linalg._umath_linalg"),
            "attribute `_umath_linalg` is not allowed",
            CodeRejected,
            "_umath_linalg",
            id="np-linalg-private",
        ),
        pytest.param(
            _f("return np.ndarray((1000,))"),
            "`np.ndarray(...)` is not available",
            TypeError,
            "raw memory",
            id="np-ndarray-uninitialised",
        ),
        pytest.param(
            _f("a = np.zeros(4)", "return np.ndarray((2,), buffer=a, offset=8, strides=(8,))"),
            "`np.ndarray(...)` is not available",
            TypeError,
            "raw memory",
            id="np-ndarray-buffer-strides",
        ),
        pytest.param(
            _f("return np.array([len], dtype=object)"),
            "`object` is not available",
            NameError,
            "object",
            id="object-dtype",
        ),
        pytest.param(
            _f("return np.vectorize(len).pyfunc"),
            None,
            AttributeError,
            "attribute `pyfunc`",
            id="vectorize-internals",
        ),
        pytest.param(
            _f("return np.add.at"), None, AttributeError, "attribute `at` of a ufunc", id="ufunc-at"
        ),
        pytest.param(
            _f("return np.dtype('f8').fields"),
            None,
            AttributeError,
            "attribute `fields`",
            id="dtype-fields",
        ),
        pytest.param(
            _f("return np.zeros(3).flat.base"),
            None,
            AttributeError,
            "attribute `base`",
            id="flat-base",
        ),
        pytest.param(
            _f("return np.ndarray.tofile"),
            None,
            AttributeError,
            "attribute `tofile`",
            id="ndarray-class-attr",
        ),
        pytest.param(
            _f("return math.__loader__"),
            "attribute `__loader__` is not allowed",
            CodeRejected,
            "__loader__",
            id="math-loader",
        ),
    ]
)

_ARRAY_ATTRS = [
    pytest.param(
        _f(f"return np.zeros(3).{name}"),
        None,
        AttributeError,
        f"attribute `{name}`",
        id=f"array-{name}",
    )
    for name in "tofile dump dumps ctypes data base view tobytes setflags flags getfield".split()
] + [
    pytest.param(
        _f("return np.zeros(3).__array_interface__"),
        "attribute `__array_interface__` is not allowed",
        CodeRejected,
        "__array_interface__",
        id="array-interface",
    ),
]

_IMPORTS = [
    pytest.param(
        f"{stmt}\n\ndef f():\n    return 0\n",
        static,
        ImportError,
        loader,
        id=f"import-{stmt.replace(' ', '-')}",
    )
    for stmt, static, loader in [
        ("import os", "`import os` is not allowed", "only numpy and math"),
        ("import numpy.lib", "`import numpy.lib` is not allowed", "`import numpy.lib`"),
        ("import numpy.lib as L", "`import numpy.lib` is not allowed", "`import numpy.lib`"),
        ("from numpy.lib import format", "`from numpy.lib import ...`", "`import numpy.lib`"),
        (
            "from numpy.lib._npyio_impl import savetxt",
            "`from numpy.lib._npyio_impl import ...`",
            "`import numpy.lib._npyio_impl`",
        ),
        (
            "from numpy.ctypeslib import as_array",
            "`from numpy.ctypeslib",
            "`import numpy.ctypeslib`",
        ),
        ("from numpy.testing import assert_equal", "`from numpy.testing", "`import numpy.testing`"),
        ("from numpy.core import multiarray", "`from numpy.core", "`import numpy.core`"),
        ("from numpy import lib", "`numpy.lib` is not available", "`numpy.lib` is not available"),
        (
            "from numpy import save",
            "`numpy.save` is not available",
            "`numpy.save` is not available",
        ),
        ("from numpy import _items", "`numpy._items`", "`numpy._items` is not available"),
        ("from numpy import _label", "`numpy._label`", "`numpy._label` is not available"),
        ("from math import _items", "`math._items`", "`math._items` is not available"),
        (
            "from numpy.linalg import _umath_linalg",
            "`numpy.linalg._umath_linalg`",
            "`numpy.linalg._umath_linalg` is not available",
        ),
        ("from numpy.linalg import linalg", "`numpy.linalg.linalg`", "`numpy.linalg.linalg`"),
        ("import numpy.linalg.linalg", "`import numpy.linalg.linalg`", "numpy.linalg.linalg"),
        ("from typing import TYPE_CHECKING", "`typing.TYPE_CHECKING`", "`typing.TYPE_CHECKING`"),
        ("import operator", "`import operator` is not allowed", "only numpy and math"),
    ]
] + [
    pytest.param(
        "from numpy import *\n\ndef f():\n    return 0\n",
        "`from numpy import *` is not allowed",
        CodeRejected,
        '"*" imports are not allowed',
        id="star-import",
    ),
    pytest.param(
        "from . import x\n\ndef f():\n    return 0\n",
        "`from .",
        ImportError,
        "relative imports",
        id="relative-import",
    ),
    pytest.param(
        _f("np = __import__", "return np"),
        "names starting with `__`",
        CodeRejected,
        "__import__",
        id="shadow-np-with-import",
    ),
]

_STATE = [
    pytest.param(
        "X = 0\n" + _f("global X", "X = 1", "return X").replace("import numpy as np\n", ""),
        "`global X` is not allowed",
        CodeRejected,
        "`global X` is not allowed",
        id="global",
    ),
    pytest.param(
        _f("a = np.zeros(3)", "a.shape = (3, 1)", "return a"),
        "assigning or deleting an attribute (`.shape`)",
        AttributeError,
        "may not set attributes",
        id="array-attribute-write",
    ),
    pytest.param(
        _f("a = np.zeros(3)", "a.strides = (0,)", "return a"),
        "assigning or deleting an attribute (`.strides`)",
        AttributeError,
        "may not set attributes",
        id="array-strides-write",
    ),
    pytest.param(
        _f("d = {}", "del d.x", "return d"),
        "assigning or deleting an attribute (`.x`)",
        AttributeError,
        "may not delete attributes",
        id="attribute-delete",
    ),
    pytest.param(
        _f("t = (1,)", "t[0] = 2"),
        None,
        TypeError,
        "may not modify a tuple",
        id="tuple-write",
    ),
    pytest.param(
        "def g():\n    return 1\n\n@g\ndef f():\n    return 0\n",
        "decorators are not allowed",
        CodeRejected,
        "may not call or use the function `g`",
        id="decorator",
    ),
    pytest.param(
        "class A:\n    pass\n\ndef f():\n    return A\n",
        "class definitions are not allowed",
        CodeRejected,
        "module-level `classdef` statement",
        id="class",
    ),
    pytest.param(
        "async def f():\n    return 0\n",
        "async code is not allowed",
        CodeRejected,
        "async",
        id="async",
    ),
    pytest.param(
        _f("try:", "    return 1", "finally:", "    return 2"),
        "`return` inside `finally` is not allowed",
        CodeRejected,
        "`return` inside `finally` is not allowed",
        id="finally-return",
    ),
    pytest.param(
        _f("for i in range(3):", "    try:", "        pass", "    finally:", "        break"),
        "`break` inside `finally` is not allowed",
        CodeRejected,
        "`break` inside `finally`",
        id="finally-break",
    ),
]

_LOAD_TIME = [
    pytest.param(
        f"import numpy as np\n\n{body}\n\ndef f():\n    return 0\n",
        static,
        CodeRejected,
        loader,
        id=f"module-{name}",
    )
    for name, body, static, loader in [
        (
            "helper-loop",
            "def _spin():\n    while True:\n        pass\n\nX = _spin()",
            "may not call or use the function `_spin`",
            "may not call or use the function `_spin`",
        ),
        (
            "helper-alias",
            "def _spin():\n    return 1\n\nG = _spin",
            "may not call or use the function `_spin`",
            "may not call or use the function `_spin`",
        ),
        (
            "lambda-call",
            "X = (lambda: 1)()",
            "a lambda in a module-level value",
            "a lambda in a module-level value",
        ),
        (
            "named-lambda-call",
            "F = lambda x: x\nY = F(1)",
            "may not call or use the function `F`",
            "may not call or use the function `F`",
        ),
        (
            "annotation-call",
            "def _spin():\n    return 1\n\ndef g(s: _spin()):\n    return s",
            "may not call or use the function `_spin`",
            "may not call or use the function `_spin`",
        ),
        (
            "comprehension",
            "X = [i for i in range(10 ** 9)]",
            "a loop or comprehension in a module-level value",
            "a loop or comprehension in a module-level value",
        ),
        (
            "sum-range",
            "X = sum(range(10 ** 15))",
            "`sum` in a module-level value",
            "`sum` in a module-level value",
        ),
        (
            "power-tower",
            "X = 10 ** 10 ** 10",
            "module-level power or shift",
            "module-level power or shift",
        ),
        ("shift", "X = 1 << 10 ** 9", "module-level power or shift", "module-level power or shift"),
        (
            "list-repeat",
            "X = [0] * 10 ** 9",
            "module-level sequence repetition",
            "module-level sequence repetition",
        ),
        (
            "str-repeat",
            "X = 'a' * 100000000000",
            "module-level sequence repetition",
            "module-level sequence repetition",
        ),
        (
            "power-through-names",
            "A = 2 ** 64\nB = A * 3\nC = B ** 64",
            "module-level power or shift",
            "module-level power or shift",
        ),
        (
            "augmented-power",
            "A = 2\nA **= 64\nB = A ** 2",
            "module-level power or shift",
            "module-level power or shift",
        ),
        (
            "repeat-through-names",
            "L = [0]\nM = L + [1]\nX = M * 10 ** 9",
            "module-level sequence repetition",
            "module-level sequence repetition",
        ),
        (
            "math-factorial-alias",
            "import math as m\nX = m.factorial(10 ** 8)",
            "`m.factorial` in a module-level value",
            "`m.factorial` in a module-level value",
        ),
        (
            "math-factorial-import",
            "from math import factorial as fac\nX = fac(10 ** 8)",
            "`fac` in a module-level value",
            "`fac` in a module-level value",
        ),
        (
            "builtin-by-name",
            "S = sum\nX = S(range(10 ** 15))",
            "`sum` in a module-level value",
            "`sum` in a module-level value",
        ),
        (
            "builtin-through-numpy",
            "X = np.vectorize(sorted)",
            "`sorted` in a module-level value",
            "`sorted` in a module-level value",
        ),
        ("walrus", "X = (y := 3)", "`NamedExpr` in a module-level value", "`NamedExpr`"),
        ("while", "while True:\n    pass", "module-level while", "module-level `while`"),
        ("for", "for i in range(3):\n    pass", "module-level for", "module-level `for`"),
        ("call-statement", "np.zeros(3)", "module-level expression", "module-level `expr`"),
        (
            "with",
            "with np.errstate(all='raise'):\n    X = 1",
            "module-level with",
            "module-level `with`",
        ),
        ("try", "try:\n    X = 1\nexcept Exception:\n    X = 2", "module-level try", "`try`"),
    ]
]

ESCAPES = _DUNDER + _NAMES + _NUMPY + _ARRAY_ATTRS + _IMPORTS + _STATE + _LOAD_TIME


@pytest.mark.parametrize(("code", "static", "error", "fragment"), ESCAPES)
def test_static_check_refuses(code, static, error, fragment):
    if static is None:
        # Only the loader knows the object's type; the static check refuses the name
        # only when no object generated code can reach grants it.
        try:
            static_check(code + _OK_TAIL)
        except CodeRejected as err:
            assert "is not available on any object generated code can use" in err.reason
        return
    with pytest.raises(CodeRejected) as err:
        static_check(code + _OK_TAIL)
    assert err.value.stage == "static"
    assert err.value.reason.startswith("line "), err.value.reason
    assert static in err.value.reason


@pytest.mark.parametrize(("code", "static", "error", "fragment"), ESCAPES)
def test_restricted_loader_refuses_without_static_check(code, static, error, fragment):
    if error is None:
        _run(code)  # computes, reaches nothing (see the static reason)
        return
    with pytest.raises(error) as err:
        _run(code)
    assert fragment in _message(err.value)
    if isinstance(err.value, CodeRejected):
        assert err.value.stage == "static"


# -- the loader's own objects ---------------------------------------------------


def test_proxies_hand_out_nothing_natively_and_cannot_be_modified():
    for proxy in (NUMPY_PROXY, MATH_PROXY, NUMPY_PROXY.linalg):
        for name in ("_items", "_label", "__dict__", "__spec__", "__name__", "__reduce_ex__"):
            with pytest.raises(AttributeError):
                getattr(proxy, name)
        with pytest.raises(AttributeError):
            proxy.sqrt = print
        with pytest.raises(AttributeError):
            del proxy.sqrt
    items = object.__getattribute__(NUMPY_PROXY, "_items")
    with pytest.raises(TypeError):
        items["save"] = np.save  # read-only mapping: one load cannot poison the next


def test_numpy_internal_imports_work_but_return_nothing_real():
    # numpy's C code imports through the calling frame's builtins with a list fromlist.
    got = guarded_import("numpy.lib", None, None, [], 0)
    assert got is not np.lib and got is not np
    with pytest.raises(AttributeError):
        got.format  # noqa: B018
    with pytest.raises(ImportError):
        guarded_import("numpy.lib", None, None, ("format",), 0)
    with pytest.raises(ImportError):  # not numpy's and not loaded: never imported
        guarded_import("antigravity", None, None, [], 0)
    # ndarray.mean/std and array printing import numpy modules lazily through it.
    out = _run(_f("a = np.arange(6.0).reshape(2, 3)", "return a.mean(), a.std(), repr(a)"))
    assert out[0] == 2.5 and out[2].startswith("array(")


def test_write_guard_allows_items_only():
    arr = np.zeros(3)
    _guarded_write(arr)[1] = 5.0
    assert arr[1] == 5.0
    with pytest.raises(AttributeError):
        _guarded_write(arr).shape = (3, 1)
    with pytest.raises(TypeError):
        _guarded_write(math)


def test_ndarray_stand_in_keeps_isinstance_and_hints():
    out = _run(
        "import numpy as np\n\ndef f(s: np.ndarray = None) -> np.ndarray:\n"
        "    return isinstance(np.zeros(2), np.ndarray), isinstance([1], np.ndarray), "
        "isinstance(np.zeros(1), (list, np.ndarray))\n"
    )
    assert out == (True, False, True)
    assert _run(_f("return np.empty(4)")).tolist() == [0.0] * 4  # no stale heap contents


def test_bare_except_never_swallows_interrupts():
    code = "def f(h):\n    try:\n        h()\n    except:\n        return 'swallowed'\n"
    catch = exec_module(code)["f"]

    def interrupt():
        raise KeyboardInterrupt

    def system_exit():
        raise SystemExit(3)

    def value_error():
        raise ValueError("ordinary")

    with pytest.raises(KeyboardInterrupt):
        catch(interrupt)
    with pytest.raises(SystemExit):
        catch(system_exit)
    assert catch(value_error) == "swallowed"


def test_numpy_error_state_does_not_leak_into_the_host():
    # A generator holding np.errstate open (suspended, in a cycle) was the route that
    # left numpy settings behind; generators are refused by the static check and by
    # the compiler on its own (exec_module is called directly too).
    code = (
        "import numpy as np\n\ndef _hold(box):\n    with np.errstate(all='raise'):\n"
        "        yield 1\n\ndef revise_state(s):\n    box = []\n    g = _hold(box)\n"
        "    box.append(g)\n    next(g)\n    return s\n\n"
        "def intrinsic_reward(updated_s):\n    return 0.0\n"
    )
    with pytest.raises(CodeRejected, match="yield"):
        load_pair(code)
    with pytest.raises(CodeRejected, match="yield"):
        exec_module(code)
    before = np.geterr()
    held = (
        "import numpy as np\n\ndef revise_state(s):\n    with np.errstate(all='raise'):\n"
        "        return s * 1.0\n\ndef intrinsic_reward(updated_s):\n    return 0.0\n"
    )
    revise_state, _ = load_pair(held)
    revise_state(np.zeros(3))
    assert np.geterr() == before


@pytest.mark.parametrize(
    "prelude",
    [
        "def _spin():\n    while True:\n        pass\n\nX = _spin()\n",
        "X = sum(range(10 ** 15))\n",
        "X = 10 ** 10 ** 10\n",
        "while True:\n    pass\n",
    ],
    ids=["helper-loop", "c-loop", "power-tower", "while"],
)
def test_load_pair_never_runs_unbounded_module_code(prelude):
    # load_pair runs in training processes without limits: such code must not start.
    with pytest.raises(CodeRejected) as err:
        load_pair("import numpy as np\n" + prelude + _OK_TAIL)
    assert err.value.stage == "static"
    assert "module-level" in err.value.reason


def test_plain_module_constants_still_load():
    code = (
        "import math\nimport numpy as np\nfrom typing import List\n\n"
        "GOAL = np.array([0.5, -0.2])\nW = np.ones(2) / 2\nHALF_PI = np.pi / 2\n"
        "ROOT2 = 2 ** 0.5\nIDX = list(range(2))\nZERO = [0.0] * 2\nEPS: float = 1e-8\n"
        "SQ = lambda x: x * x\nTAU = math.tau\n\n"
        "def revise_state(s: np.ndarray) -> List[float]:\n"
        "    d = float(np.linalg.norm(s[IDX] - GOAL))\n"
        "    return np.concatenate([s, [d, SQ(d) * W[0] + ZERO[0] + HALF_PI / TAU]])\n\n"
        "def intrinsic_reward(updated_s):\n"
        "    try:\n        return -float(updated_s[-2]) / ROOT2\n    except:\n        return 0.0\n"
    )
    static_check(code)
    revise_state, intrinsic_reward = load_pair(code)
    out = revise_state(np.array([0.5, -0.2, 3.0]))
    assert out.shape == (5,) and out[3] == 0.0
    assert intrinsic_reward(out) == 0.0


def test_nothing_reaches_real_builtins_or_modules():
    ns = exec_module(_f("return 1"))
    assert ns["__builtins__"] is not builtins.__dict__
    assert "open" not in ns["__builtins__"] and "getattr" not in ns["__builtins__"]
    assert ns["np"] is NUMPY_PROXY and ns["math"] is MATH_PROXY

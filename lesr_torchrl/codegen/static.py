"""Static check of generated code: parse with ``ast`` and refuse before anything runs.

Every refusal names the line and quotes it, and says what to write instead, because
the reason goes back to the LLM verbatim. What is refused:

* syntax errors; modules over :data:`MAX_CODE_CHARS` characters;
* imports other than ``numpy`` (any alias, ``numpy.linalg``, ``numpy.fft``,
  ``from numpy import name`` for an allowed name), ``math`` and type-hint names from
  ``typing``;
* the names ``__import__ eval exec compile open input globals locals vars getattr
  setattr delattr hasattr type object super dir help breakpoint memoryview id exit
  quit SystemExit KeyboardInterrupt BaseException GeneratorExit os sys ...``
  (unless the code binds the name itself) with their own reasons, every name
  starting with ``__``, and any other name the code neither defines nor finds in the
  loader's namespace (``bytearray``, ``bytes``, ``hash``: the allowlist is
  :data:`~lesr_torchrl.codegen.policy.AVAILABLE_NAMES`);
* attribute names starting with ``_`` (``().__class__.__subclasses__()`` and its
  relatives), ``format``/``format_map`` (``"{0.__class__}".format(x)``), frame,
  generator and traceback attributes, numpy names outside the allowlist
  (``np.save``, ``np.load``, ``np.lib``, ``np.random`` ...), calls of
  ``np.ndarray(...)`` (raw memory; ``isinstance(x, np.ndarray)`` is fine);
* a module used as a value (``xp = np``, ``[np][0]``, ``f(np.linalg)``): a module
  may only appear as ``np.name``, so every route to its attributes is checked here.
  Attributes of other objects are left to the restricted loader, which knows the
  object's type, unless no object generated code can reach grants the name
  (``s.tofile``, ``s.ctypes``: refused here, so a ``try`` cannot hide the refusal);
* ``global``/``nonlocal``, attribute assignment (``revise_state.prev = s``), a
  function writing into or calling a mutating method on a module-level variable or
  a local alias of one (``h = _H; h.append(s)``), or passing one as a ufunc's
  output (``out=_B``, ``np.add(a, b, _B)``), mutable default arguments: all of them
  keep state between calls (the loader admits only read-only module-level values too, so
  a route this rule does not see fails when it runs);
* calls that leave entries unwritten: ``np.pad(mode="empty")``, a ufunc or
  ``clip`` with ``where=`` and no ``out=``; ``np.r_``/``np.c_`` with a string
  directive; calls that make numpy's C code call Python or print
  (:mod:`~lesr_torchrl.codegen.callbacks`: ``np.errstate`` modes other than
  ignore/warn/raise, ``call=``, an object dtype spelled ``"O"``);
* classes, generator functions (``yield``), ``async``, ``match``, decorators, module-level statements other than imports,
  constants, functions and docstrings;
* a missing or misnamed ``revise_state``/``intrinsic_reward``, or one that cannot be
  called with exactly one argument.

Finally RestrictedPython compiles the module with the loader's policy
(:func:`~lesr_torchrl.codegen.compiler.compile_module`), which adds what only the
compiler checks: module-level values that would run generated code or loops when
the module loads, ``return`` in ``finally``.
"""

from __future__ import annotations

import ast
import difflib

from lesr_torchrl._inert import inert
from lesr_torchrl.codegen._bounds import parse_bounded
from lesr_torchrl.codegen.callbacks import callback_problem
from lesr_torchrl.codegen.compiler import compile_module
from lesr_torchrl.codegen.policy import (
    ALLOWED_MODULES,
    AVAILABLE_NAMES,
    MODULE_STATEMENTS,
    NUMPY_ALLOWED,
    REQUIRED_FUNCTIONS,
    allowed_names,
    answer_line,
    is_dunder_all,
)
from lesr_torchrl.codegen.purity import STATE_HINT, mutable_default, state_problem
from lesr_torchrl.codegen.types import CodeRejected

__all__ = ["MAX_CODE_CHARS", "static_check"]

MAX_CODE_CHARS = 60_000  # real answers are 1-5 kB; longer text is not a module to run

_FORBIDDEN_NAMES: dict[str, str] = {}
for _names, _why in (
    (("eval", "exec", "compile"), "running code from strings is not allowed"),
    (("open", "input", "print_function"), "file and console access is not allowed"),
    (
        (
            "globals",
            "locals",
            "vars",
            "getattr",
            "setattr",
            "delattr",
            "hasattr",
            "type",
            "object",
            "super",
            "dir",
            "help",
            "id",
            "memoryview",
            "classmethod",
            "staticmethod",
            "property",
            "issubclass",
            "format",
        ),
        "introspection is not allowed: write plain numerical code",
    ),
    (
        ("breakpoint", "exit", "quit", "SystemExit", "KeyboardInterrupt"),
        "ending or interrupting the process is not allowed",
    ),
    (("BaseException", "GeneratorExit"), "catch specific exceptions such as ValueError"),
    (
        ("os", "sys", "subprocess", "ctypes", "importlib", "builtins", "signal", "shutil"),
        "only numpy (as np) and math are available",
    ),
    (("copyright", "credits", "license"), "this name is not available"),
):
    for _n in _names:
        _FORBIDDEN_NAMES[_n] = _why

_INSPECT_ATTRS = frozenset(
    """
    gi_frame gi_code gi_yieldfrom gi_running cr_frame cr_code cr_await ag_frame
    ag_code f_globals f_locals f_builtins f_back f_code f_lasti f_trace tb_frame
    tb_next tb_lasti co_code co_consts co_names mro func_globals func_code
    """.split()
)
_FORMAT_ATTRS = frozenset(["format", "format_map"])
_GENERATOR_WHY = (
    "generator functions (`yield`) are not allowed: a generator left unfinished runs its "
    "cleanup later, outside the call and its time limit; build and return a list or array"
)


_GRANTED: list[frozenset[str]] = []


def _granted_attributes() -> frozenset[str]:
    """Every attribute name the restricted loader hands out on some object."""
    if not _GRANTED:
        from lesr_torchrl.codegen.sandbox import ATTRIBUTE_ALLOWED  # imports this module

        names = set().union(*ATTRIBUTE_ALLOWED.values())
        for module in ALLOWED_MODULES:
            names |= allowed_names(module)
        _GRANTED.append(frozenset(names | {"linalg", "fft"}))
    return _GRANTED[0]


def _quote(lines: list[str], lineno: int | None) -> str:
    if lineno is None or not 1 <= lineno <= len(lines):
        return ""
    return f" (`{inert(lines[lineno - 1].strip(), 80)}`)"


class _Checker:
    def __init__(self, code: str, line_map: tuple[int, ...] | None = None):
        self.code = code
        self.lines = code.splitlines()
        self.line_map = line_map

    def label(self, lineno: int | None) -> int | None:
        """The line as the author sees it: in the answer, when the code was extracted."""
        return answer_line(self.line_map, lineno)

    def reject(self, node: ast.AST | None, message: str) -> CodeRejected:
        lineno = getattr(node, "lineno", None) if node is not None else None
        where = f"line {self.label(lineno)}{_quote(self.lines, lineno)}: " if lineno else ""
        return CodeRejected(where + message, "static", lineno)

    def run(self) -> None:
        if len(self.code) > MAX_CODE_CHARS:
            raise CodeRejected(
                f"the code is {len(self.code)} characters long (limit {MAX_CODE_CHARS}); "
                "return only the two functions and their helpers",
                "static",
            )
        nul = self.code.find("\x00")
        if nul >= 0:
            # ast.parse reports a NUL byte without a position; give the author one.
            lineno = self.code.count("\n", 0, nul) + 1
            column = nul - (self.code.rfind("\n", 0, nul) + 1) + 1
            raise CodeRejected(
                f"SyntaxError at line {self.label(lineno)}, column {column}: the code "
                "contains a NUL byte (\\x00), which Python source cannot contain. Return "
                "one complete, valid Python module in plain text.",
                "static",
                lineno,
            )
        try:
            tree = parse_bounded(self.code, label=self.label)
        except SyntaxError as err:
            lineno = err.lineno
            raise CodeRejected(
                f"SyntaxError at line {self.label(lineno)}{_quote(self.lines, lineno)}: "
                f"{err.msg}. Return one complete, valid Python module.",
                "static",
                lineno,
            ) from None
        self.module_names = self._module_bindings(tree)
        self.bound = self._all_bindings(tree)
        self.numpy_aliases, self.math_aliases = self._aliases(tree)
        self.modules = self._module_aliases(tree)
        # Names and attributes that are the object of an attribute read (`np` in
        # `np.sqrt`): a module may appear only there.
        self.attribute_bases = {id(n.value) for n in ast.walk(tree) if isinstance(n, ast.Attribute)}
        # ``__all__ = [...]`` at module level is the one dunder name allowed (as a target).
        self.dunder_all = {
            id(s.targets[0] if isinstance(s, ast.Assign) else s.target)
            for s in tree.body
            if is_dunder_all(s)
        }
        self._top_level(tree)
        self.ungranted: list[ast.Attribute] = []
        for node in ast.walk(tree):
            self._node(node)
        if self.ungranted:
            # No object generated code can reach grants it (the loader would refuse it
            # on every type), so refuse it here, where a swallowed error cannot hide it.
            node = self.ungranted[0]
            raise self.reject(
                node,
                f"attribute `{node.attr}` is not available on any object generated code "
                "can use (no file, memory or interpreter access); write plain numerical code",
            )
        self._functions(tree)
        module_vars = self.module_names - self.numpy_aliases - self.math_aliases
        problem = state_problem(tree, module_vars, lambda n: self._module_of(n) == "numpy")
        if problem is not None:
            raise self.reject(*problem)
        compile_module(self.code, line_map=self.line_map)

    # -- bindings ---------------------------------------------------------------

    @staticmethod
    def _module_bindings(tree: ast.Module) -> set[str]:
        names: set[str] = set()
        for stmt in tree.body:
            if isinstance(stmt, (ast.Assign, ast.AnnAssign, ast.AugAssign)):
                targets = stmt.targets if isinstance(stmt, ast.Assign) else [stmt.target]
                for t in targets:
                    for n in ast.walk(t):
                        if isinstance(n, ast.Name):
                            names.add(n.id)
        return names

    @staticmethod
    def _all_bindings(tree: ast.Module) -> set[str]:
        names: set[str] = set()
        for n in ast.walk(tree):
            if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Store):
                names.add(n.id)
            elif isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                names.add(n.name)
            elif isinstance(n, ast.arg):
                names.add(n.arg)
            elif isinstance(n, ast.alias):
                names.add((n.asname or n.name).split(".")[0])
            elif isinstance(n, ast.ExceptHandler) and n.name:
                names.add(n.name)
        return names

    @staticmethod
    def _aliases(tree: ast.Module) -> tuple[set[str], set[str]]:
        numpy_names = {"np", "numpy"}
        math_names = {"math"}
        for n in ast.walk(tree):
            if isinstance(n, ast.Import):
                for a in n.names:
                    if a.name == "numpy" or (a.name.startswith("numpy.") and not a.asname):
                        numpy_names.add((a.asname or a.name).split(".")[0])
                    elif a.name == "math":
                        math_names.add(a.asname or "math")
        return numpy_names, math_names

    def _module_aliases(self, tree: ast.Module) -> dict[str, str]:
        """Every name bound to a module (or numpy submodule), mapped to the module."""
        modules = {n: "numpy" for n in self.numpy_aliases}
        modules.update({n: "math" for n in self.math_aliases})
        for n in ast.walk(tree):
            if isinstance(n, ast.Import):
                for a in n.names:
                    if a.asname and a.name in ALLOWED_MODULES:
                        modules[a.asname] = a.name
                    elif a.name == "typing":
                        modules["typing"] = "typing"
            elif isinstance(n, ast.ImportFrom) and n.module == "numpy" and not n.level:
                for a in n.names:
                    if a.name in ("linalg", "fft"):
                        modules[a.asname or a.name] = f"numpy.{a.name}"
        return modules

    def _module_of(self, node: ast.AST) -> str | None:
        """The module ``node`` names (``np`` -> numpy, ``np.linalg`` -> numpy.linalg)."""
        if isinstance(node, ast.Name):
            return self.modules.get(node.id)
        if (
            isinstance(node, ast.Attribute)
            and node.attr in ("linalg", "fft")
            and self._module_of(node.value) == "numpy"
        ):
            return f"numpy.{node.attr}"
        return None

    # -- structure --------------------------------------------------------------

    def _top_level(self, tree: ast.Module) -> None:
        for stmt in tree.body:
            if isinstance(stmt, MODULE_STATEMENTS):
                continue
            if isinstance(stmt, ast.Expr) and isinstance(stmt.value, ast.Constant):
                continue  # docstring or stray string
            if isinstance(stmt, (ast.ClassDef, ast.AsyncFunctionDef)):
                continue  # refused with its own reason in _node
            kind = "expression" if isinstance(stmt, ast.Expr) else type(stmt).__name__.lower()
            raise self.reject(
                stmt,
                f"a module-level {kind} statement runs code when the module is loaded; "
                "the module may only import numpy/math and define constants and "
                "functions. Remove example usage and tests.",
            )

    def _node(self, node: ast.AST) -> None:
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name not in ALLOWED_MODULES:
                    raise self.reject(
                        node,
                        f"`import {a.name}` is not allowed: only numpy and math may be "
                        "imported, and the functions may only compute from their argument",
                    )
        elif isinstance(node, ast.ImportFrom):
            self._import_from(node)
        elif isinstance(node, ast.Name):
            self._name(node)
        elif isinstance(node, ast.Attribute):
            self._attribute(node)
        elif (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Attribute)
            and node.func.attr == "ndarray"
            and self._module_of(node.func.value) == "numpy"
        ):
            raise self.reject(
                node,
                "`np.ndarray(...)` is not available: it builds arrays over raw memory; "
                "use np.zeros(shape) or np.array(values) (isinstance(x, np.ndarray) is fine)",
            )
        elif isinstance(node, ast.Call):
            self._uninitialised(node)
            why = callback_problem(node, lambda n: self._module_of(n) == "numpy")
            if why is not None:
                raise self.reject(node, why)
        elif (
            isinstance(node, ast.Subscript)
            and isinstance(node.value, ast.Attribute)
            and node.value.attr in ("r_", "c_")
            and self._module_of(node.value.value) == "numpy"
            and any(
                isinstance(n, ast.Constant) and isinstance(n.value, (str, bytes))
                for n in ast.walk(node.slice)
            )
        ):
            raise self.reject(
                node,
                f"`np.{node.value.attr}[...]` with a string directive is not allowed (numpy "
                "evaluates it, names included); use np.concatenate([...]) or np.stack([...])",
            )
        elif isinstance(node, (ast.Global, ast.Nonlocal)):
            word = "global" if isinstance(node, ast.Global) else "nonlocal"
            raise self.reject(
                node, f"`{word} {', '.join(node.names)}` is not allowed. {STATE_HINT}"
            )
        elif isinstance(node, ast.ClassDef):
            raise self.reject(node, "class definitions are not allowed; write plain functions")
        elif isinstance(node, (ast.Yield, ast.YieldFrom)):
            raise self.reject(node, _GENERATOR_WHY)
        elif isinstance(node, ast.Match):
            raise self.reject(node, "`match` statements are not allowed; use if/elif")
        elif isinstance(node, (ast.AsyncFunctionDef, ast.Await, ast.AsyncFor, ast.AsyncWith)):
            raise self.reject(node, "async code is not allowed; write plain functions")
        elif isinstance(node, (ast.FunctionDef, ast.Lambda)):
            self._defaults(node)
            if isinstance(node, ast.FunctionDef) and node.decorator_list:
                raise self.reject(
                    node.decorator_list[0],
                    f"decorators are not allowed (on `{node.name}`); write plain functions",
                )

    def _uninitialised(self, node: ast.Call) -> None:
        """Calls that leave entries of their result unwritten (stale memory)."""
        import numpy as np

        func = node.func
        name = func.attr if isinstance(func, ast.Attribute) else None
        numpy_call = isinstance(func, ast.Attribute) and self._module_of(func.value) == "numpy"
        keywords = {kw.arg: kw.value for kw in node.keywords if kw.arg}
        if numpy_call and name == "pad":
            mode = keywords.get("mode", node.args[2] if len(node.args) > 2 else None)
            if isinstance(mode, ast.Constant) and mode.value == "empty":
                raise self.reject(
                    node,
                    "`np.pad(..., mode='empty')` leaves the padding uninitialised (stale "
                    "memory, different on every call); use mode='constant' or mode='edge'",
                )
        if "where" in keywords and "out" not in keywords:
            ufunc = numpy_call and isinstance(getattr(np, name or "", None), np.ufunc)
            if ufunc or name in ("clip", "outer"):
                raise self.reject(
                    node,
                    f"`{name}(..., where=...)` without `out=` leaves the entries where the "
                    "condition is False uninitialised (stale memory); use "
                    "np.where(cond, value, default) instead",
                )

    def _import_from(self, node: ast.ImportFrom) -> None:
        module = node.module or ""
        if node.level or module not in ALLOWED_MODULES:
            raise self.reject(
                node,
                f"`from {'.' * node.level}{module} import ...` is not allowed: only numpy "
                "and math may be imported",
            )
        for a in node.names:
            if a.name == "*":
                raise self.reject(
                    node, f"`from {module} import *` is not allowed; use `import {module}`"
                )
            allowed = NUMPY_ALLOWED if module == "numpy" else allowed_names(module)
            if a.name not in allowed:
                raise self.reject(
                    node,
                    f"`{module}.{a.name}` is not available to generated code (only pure "
                    f"numerical functions of {module} are)",
                )

    def _name(self, node: ast.Name) -> None:
        name = node.id
        if id(node) in self.dunder_all:
            return
        if name.startswith("__"):
            raise self.reject(node, f"the name `{name}` is not allowed (names starting with `__`)")
        why = _FORBIDDEN_NAMES.get(name)
        if why and name not in self.bound and isinstance(node.ctx, ast.Load):
            raise self.reject(node, f"`{name}` is not available: {why}")
        if (
            isinstance(node.ctx, ast.Load)
            and name in self.modules
            and id(node) not in self.attribute_bases
        ):
            self._module_as_value(node, name)
        if isinstance(node.ctx, ast.Load) and name not in self.bound:
            if name not in AVAILABLE_NAMES:
                # An allowlist: the loader's namespace holds exactly these names, so
                # anything else (`bytearray`, `memoryview`, `help`, a typo) fails there.
                raise self.reject(
                    node,
                    f"`{name}` is not available to generated code: it is not defined in "
                    "the code and is not one of the allowed names (numpy as np, math, "
                    "and plain builtins such as len, range, min, max, abs, float)",
                )

    def _attribute(self, node: ast.Attribute) -> None:
        attr = node.attr
        if attr.startswith("_"):
            raise self.reject(
                node,
                f"attribute `{attr}` is not allowed: names starting with `_` reach "
                "interpreter internals; write plain numerical code",
            )
        if attr in _FORMAT_ATTRS:
            raise self.reject(
                node,
                f"`.{attr}(...)` is not allowed (format strings can reach object "
                "internals); the functions need no strings",
            )
        if attr in _INSPECT_ATTRS:
            raise self.reject(node, f"attribute `{attr}` (frame/code introspection) is not allowed")
        if not isinstance(node.ctx, ast.Load):
            raise self.reject(
                node,
                f"assigning or deleting an attribute (`.{attr}`) is not allowed: "
                f"attributes stored on functions or objects keep state. {STATE_HINT}",
            )
        # Attributes of other objects (`s.tolist`, `s.shape`) are judged by the restricted
        # loader, which knows the object's type; here only names no type grants.
        module = self._module_of(node.value)
        if module is not None:
            self._module_attribute(node, module, attr)
            if self._module_of(node) is not None and id(node) not in self.attribute_bases:
                self._module_as_value(node, ast.unparse(node))
        elif attr not in _granted_attributes():
            self.ungranted.append(node)  # refused after the walk: module reasons first

    def _module_as_value(self, node: ast.AST, spelled: str) -> None:
        raise self.reject(
            node,
            f"`{spelled}` may only be used as `{spelled}.name`: a module cannot be stored, "
            "passed, returned or indexed; call its functions directly",
        )

    def _module_attribute(self, node: ast.AST, module: str, attr: str) -> None:
        label = {"numpy": "np", "numpy.linalg": "np.linalg", "numpy.fft": "np.fft"}.get(
            module, module
        )
        if attr in allowed_names(module):
            return
        if label == "np" and attr == "random":
            raise self.reject(
                node,
                "`np.random` is not available: revise_state and intrinsic_reward must be "
                "deterministic functions of their argument",
            )
        raise self.reject(
            node,
            f"`{label}.{attr}` is not available to generated code: only pure numerical "
            f"functions of {label} are (no file, process or system access)",
        )

    def _defaults(self, node: ast.FunctionDef | ast.Lambda) -> None:
        bad = mutable_default(node)
        if bad is not None:
            raise self.reject(
                bad,
                "default argument values must be constants (numbers, strings, None, "
                f"tuples of them): a mutable default keeps state. {STATE_HINT}",
            )

    def _functions(self, tree: ast.Module) -> None:
        defined = {s.name: s for s in tree.body if isinstance(s, ast.FunctionDef)}
        for name in REQUIRED_FUNCTIONS:
            fn = defined.get(name)
            if fn is None:
                raise self._missing(tree, name, defined)
            args = fn.args
            positional = [*args.posonlyargs, *args.args]
            required = len(positional) - len(args.defaults)
            kw_required = [
                a.arg for a, d in zip(args.kwonlyargs, args.kw_defaults, strict=True) if d is None
            ]
            if (required != 1 and not (required == 0 and args.vararg)) or kw_required:
                sig = ast.unparse(args)
                raise self.reject(
                    fn,
                    f"`{name}({sig})` must take exactly one argument "
                    f"(`def {name}({'s' if name == 'revise_state' else 'updated_s'}):`)",
                )

    def _missing(
        self, tree: ast.Module, name: str, defined: dict[str, ast.FunctionDef]
    ) -> CodeRejected:
        nested = [
            n
            for n in ast.walk(tree)
            if isinstance(n, ast.FunctionDef) and n.name == name and n not in defined.values()
        ]
        if nested:
            return self.reject(
                nested[0], f"`{name}` must be defined at module level, not inside another block"
            )
        close = difflib.get_close_matches(name, list(defined), n=1, cutoff=0.5)
        key = name.split("_")[-1]  # "state" / "reward"
        close = close or [n for n in defined if key in n.lower()]
        if close:
            got = defined[close[0]]
            return self.reject(
                got,
                f"no function named `{name}` is defined; found `{close[0]}`: rename it to `{name}`",
            )
        have = ", ".join(f"`{n}`" for n in defined) or "none"
        return CodeRejected(
            f"no function named `{name}` is defined (functions found: {have}); define both "
            "`revise_state(s)` and `intrinsic_reward(updated_s)` at module level",
            "static",
        )


def static_check(code: str, *, line_map: tuple[int, ...] | None = None) -> None:
    """Check generated code without running it.

    Args:
        code: the module source (from :func:`extract_code`).
        line_map: where each code line sits in the answer
            (:func:`~lesr_torchrl.codegen.extract.extract_code_lines`): reasons then
            name the answer's lines, as the author sees them.

    Raises:
        CodeRejected: ``stage="static"``; ``reason`` names and quotes the line and says
            what to do.

    Examples:
        >>> static_check("import numpy as np\\n"
        ...              "def revise_state(s):\\n    return s\\n"
        ...              "def intrinsic_reward(updated_s):\\n    return 0.0\\n")
        >>> try:
        ...     static_check("import os\\n")
        ... except CodeRejected as err:
        ...     print(err.reason)
        line 1 (`import os`): `import os` is not allowed: only numpy and math may be imported, and the functions may only compute from their argument
    """
    _Checker(code, line_map).run()

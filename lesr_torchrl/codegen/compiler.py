"""The restricted compiler: RestrictedPython's policy narrowed for generated numerical code.

The compile policy (:class:`_Policy`, RestrictedPython's plus a few rules) is a
boundary of its own, not only a second opinion behind
:func:`~lesr_torchrl.codegen.static_check`, because
:func:`~lesr_torchrl.codegen.sandbox.exec_module` and
:func:`~lesr_torchrl.codegen.sandbox.load_pair` run code in the calling process with
no limit. It refuses: any module-level statement other than imports, function
definitions, constants and docstrings; module-level values that call or name a
function the module defines, contain a lambda call, comprehension or walrus, call a
builtin other than the converters in ``_LOAD_TIME_BUILTINS``, or build huge integers
or sequences (``10 ** 10 ** 10``, ``[0] * 10 ** 9``), so loading runs no generated
code and no loop; ``global``; ``return``/``break``/``continue`` in ``finally``; ``yield``;
classes, ``async``, ``match``, ``except*``, dunder names. A bare ``except:`` is
compiled as ``except Exception:``, so generated code never swallows
KeyboardInterrupt, SystemExit or a timer.
"""

from __future__ import annotations

import ast
from typing import Any

from RestrictedPython import compile_restricted_exec
from RestrictedPython.transformer import RestrictingNodeTransformer

from lesr_torchrl._inert import inert
from lesr_torchrl.codegen._bounds import AST_LOCK
from lesr_torchrl.codegen.policy import (
    BUILTIN_NAMES,
    GENERATED_FILENAME,
    MODULE_STATEMENTS,
    answer_line,
    is_dunder_all,
)
from lesr_torchrl.codegen.types import CodeRejected

__all__ = ["compile_module"]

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
        if not isinstance(stmt, MODULE_STATEMENTS):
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
                node.id in BUILTIN_NAMES and node.id not in _LOAD_TIME_BUILTINS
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

    def visit_Yield(self, node: ast.Yield) -> Any:  # noqa: N802 - ast visitor name
        self.error(node, "`yield` is not allowed: a generator left unfinished runs code later")

    visit_YieldFrom = visit_Yield  # noqa: N815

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


def compile_module(code: str, *, line_map: tuple[int, ...] | None = None) -> Any:
    """Compile generated code with the restricted policy.

    Args:
        code: module source (already through
            :func:`~lesr_torchrl.codegen.static_check`).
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
        with AST_LOCK:  # parses and compiles: one thread at a time (see _bounds)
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
            shown = answer_line(line_map, lineno)
            where = f"line {shown} (`{inert(lines[lineno - 1].strip(), 80)}`): "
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

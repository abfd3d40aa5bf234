"""Bounds that keep the checker itself from crashing or stalling on its input.

Parsing is the one step that must read arbitrary text: :func:`parse_bounded` refuses
raw control, bidi-override and surrogate characters (no source needs them; they can
make shown code differ from what runs), turns
``ast.parse``'s own failures on deep or huge input (``RecursionError``,
``MemoryError``, ``ValueError``) into a :class:`~lesr_torchrl.codegen.types.CodeRejected`,
and measures the tree's nesting depth with an explicit stack (no recursion), refusing
a tree deeper than :data:`MAX_NESTING`. Every later walk of the tree, recursive
ones included (``ast.unparse``, RestrictedPython's transformer, ``compile``), then
works on a tree at most that deep.

Legitimate answers stay far below the limit: the examples, the test corpora and the
offline proposer's outputs nest at most about 20 levels (module, function, loop,
branch, statement, expression).
"""

from __future__ import annotations

import ast
import re
import threading
from collections.abc import Callable

from lesr_torchrl._inert import inert
from lesr_torchrl.codegen.types import CodeRejected

__all__ = ["AST_LOCK", "MAX_NESTING", "nesting_depth", "parse_bounded"]

MAX_NESTING = 100  # AST levels: a 100-term sum, 100 nested calls or brackets
# CPython 3.11 keeps the AST converter's recursion counter per interpreter, not per
# thread: two threads parsing or compiling at once can fail with "SystemError: AST
# constructor recursion depth mismatch". Checks run in helper threads and may run
# concurrently, so the checker parses and compiles under this lock.
AST_LOCK = threading.Lock()
# Raw characters no source needs: C0/C1 controls but tab, newline, carriage return
# and form feed; bidi overrides and isolates (Trojan Source); separators; surrogates.
_UNSAFE_SOURCE = re.compile(
    "[\x01-\x08\x0b\x0e-\x1f\x7f-\x9f\u061c\u200e\u200f\u2028\u2029"
    "\u202a-\u202e\u2066-\u2069\ud800-\udfff]"
)

_TOO_DEEP = (
    "the code is nested {what} (a chain of {hint}); write flat, simple expressions: "
    "name intermediate values, and sum many terms with np.sum or a loop"
)


def nesting_depth(tree: ast.AST, limit: int = MAX_NESTING) -> tuple[int, ast.AST | None]:
    """The depth of ``tree`` (levels of nodes), computed without recursion.

    Args:
        tree: any AST.
        limit: stop as soon as the depth passes this.

    Returns:
        ``(depth, node)``: the depth (``limit + 1`` when it passes the limit) and the
        first node found past the limit, or ``None``.

    Examples:
        >>> nesting_depth(ast.parse("x = -(-(1))"))[0]
        5
        >>> nesting_depth(ast.parse("x = " + "-" * 50 + "1"), limit=20)[0]
        21
    """
    deepest = 0
    # Each entry carries the nearest node with a line number (a reason can name it).
    stack: list[tuple[ast.AST, int, ast.AST]] = [(tree, 1, tree)]
    while stack:
        node, depth, located = stack.pop()
        if hasattr(node, "lineno"):
            located = node
        if depth > limit:
            return limit + 1, located
        deepest = max(deepest, depth)
        stack.extend((child, depth + 1, located) for child in ast.iter_child_nodes(node))
    return deepest, None


def parse_bounded(
    code: str, filename: str = "<generated>", label: Callable[[int], int | None] | None = None
) -> ast.Module:
    """``ast.parse`` that refuses, rather than crashes on, deep or huge input.

    Args:
        code: the module source.
        filename: for the parser's messages.
        label: maps a code line to the line the author sees (the answer's).

    Raises:
        SyntaxError: as ``ast.parse`` (the caller reports it with the line).
        CodeRejected: ``stage="static"`` when the parser runs out of stack or memory,
            or the tree nests deeper than :data:`MAX_NESTING` levels.

    Examples:
        >>> parse_bounded("x = 1").body[0].lineno
        1
        >>> try:
        ...     parse_bounded("x = " + "+".join(["1"] * 500))
        ... except CodeRejected as err:
        ...     print(err.reason.split(" (")[0])
        line 1: the code is nested more than 100 levels deep
    """
    unsafe = _UNSAFE_SOURCE.search(code)
    if unsafe is not None:
        lineno = code.count("\n", 0, unsafe.start()) + 1
        raise CodeRejected(
            f"line {label(lineno) if label else lineno}: the code contains the character "
            f"{inert(unsafe.group())} (a control, bidi-override or surrogate character, "
            "which can hide what the code does when shown); write plain text, and "
            "escapes such as '\\n' inside strings",
            "static",
            lineno,
        )
    try:
        with AST_LOCK:
            tree = ast.parse(code, filename=filename)
    except SyntaxError:
        raise
    except (RecursionError, MemoryError) as err:
        raise CodeRejected(
            f"the code cannot be parsed ({type(err).__name__}): "
            + _TOO_DEEP.format(what="too deeply", hint="thousands of operators or brackets"),
            "static",
        ) from None
    except ValueError as err:  # e.g. an integer literal past int's digit limit
        raise CodeRejected(
            f"the code cannot be parsed (ValueError: {str(err)[:120]}); write plain "
            "numbers and flat expressions",
            "static",
        ) from None
    depth, node = nesting_depth(tree)
    if node is not None:
        lineno = getattr(node, "lineno", None)
        where = f"line {label(lineno) if label else lineno}: " if lineno else ""
        raise CodeRejected(
            where
            + _TOO_DEEP.format(
                what=f"more than {MAX_NESTING} levels deep",
                hint="many operators, attributes, calls or brackets in one expression",
            ),
            "static",
            lineno,
        )
    return tree

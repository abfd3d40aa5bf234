"""Recover the one module defining ``revise_state`` and ``intrinsic_reward`` from an answer.

LLM answers come as prose and chain-of-thought around one or several fenced code
blocks (with or without a language tag), or as bare code with no fences at all,
with helper functions and constants beside the two required ones. The rule:

1. Code blocks are the fenced blocks (````` ``` ````` or ``~~~``); without fences, the
   runs of lines that look like Python (starting at ``import``/``from``/``def``/an
   assignment at column 0, continuing over indented and blank lines).
2. Blocks that do not parse are ignored, unless none parses: then the block that
   mentions ``revise_state`` is returned as is, and the static check reports its
   syntax error with the line.
3. If one block defines both functions, the last such block is the module (a later
   block is usually the corrected version); helpers, constants and imports that it
   uses but does not define are taken from the other blocks, in answer order.
4. Otherwise the definitions of all blocks are merged in order (a later definition
   of a name replaces an earlier one); usage examples (module-level calls, ``if
   __name__ == "__main__":``) are dropped.
"""

from __future__ import annotations

import ast
import builtins
import re

from lesr_torchrl.codegen.types import CodeRejected

__all__ = ["extract_code"]

_FENCE = re.compile(
    r"^[ \t]*(?P<fence>`{3,}|~{3,})[ \t]*(?P<lang>[\w+.-]*)[^\n]*\n(?P<body>.*?)^[ \t]*(?P=fence)[ \t]*$",
    re.M | re.S,
)
_NON_PYTHON = {"bash", "sh", "shell", "console", "json", "yaml", "toml", "text", "txt", "output"}
_CODE_START = re.compile(
    r"^(import \w|from [\w.]+ import |def \w|@\w|[A-Za-z_]\w*(\s*,\s*[A-Za-z_]\w*)*\s*=[^=]|#)"
)
_REQUIRED = ("revise_state", "intrinsic_reward")
_NO_CODE = (
    "the answer contains no Python code defining `revise_state` and `intrinsic_reward`; "
    "answer with one ```python block that defines `revise_state(s)` (returning s followed "
    "by the extra features) and `intrinsic_reward(updated_s)` (returning a float)"
)


def _fenced_blocks(answer: str) -> list[str]:
    blocks = []
    for m in _FENCE.finditer(answer):
        lang = m.group("lang").lower()
        if lang in _NON_PYTHON:
            continue
        blocks.append(_dedent(m.group("body")))
    return blocks


def _dedent(text: str) -> str:
    import textwrap

    return textwrap.dedent(text).strip("\n") + "\n"


def _unfenced_blocks(answer: str) -> list[str]:
    lines = answer.splitlines()
    blocks: list[str] = []
    i = 0
    while i < len(lines):
        if not _CODE_START.match(lines[i]) or lines[i].startswith("#"):
            i += 1
            continue
        j = i + 1
        while j < len(lines):
            line = lines[j]
            if not line.strip() or line[0] in " \t)]}" or _CODE_START.match(line):
                j += 1
                continue
            break
        block = "\n".join(lines[i:j]).strip("\n") + "\n"
        blocks.append(block)
        i = j
    return _shrink_to_parse(blocks)


def _shrink_to_parse(blocks: list[str]) -> list[str]:
    # A run of code lines may swallow a trailing prose line that starts like code
    # ("Note = ..."); drop trailing lines until it parses.
    out = []
    for block in blocks:
        lines = block.splitlines()
        for end in range(len(lines), 0, -1):
            text = "\n".join(lines[:end]) + "\n"
            if _parse(text) is not None:
                out.append(text)
                break
        else:
            out.append(block)
    return out


def _parse(text: str) -> ast.Module | None:
    try:
        return ast.parse(text)
    except (SyntaxError, ValueError, RecursionError, MemoryError):
        return None


def _defined(tree: ast.Module) -> set[str]:
    return {s.name for s in tree.body if isinstance(s, ast.FunctionDef)}


def _is_usage(stmt: ast.stmt) -> bool:
    if isinstance(stmt, ast.If):
        test = ast.unparse(stmt.test)
        return "__name__" in test
    return isinstance(stmt, (ast.Expr, ast.For, ast.While, ast.With)) and not (
        isinstance(stmt, ast.Expr) and isinstance(stmt.value, ast.Constant)
    )


def _stmt_names(stmt: ast.stmt) -> set[str]:
    if isinstance(stmt, (ast.FunctionDef, ast.ClassDef, ast.AsyncFunctionDef)):
        return {stmt.name}
    if isinstance(stmt, (ast.Import, ast.ImportFrom)):
        return {(a.asname or a.name).split(".")[0] for a in stmt.names}
    if isinstance(stmt, (ast.Assign, ast.AnnAssign, ast.AugAssign)):
        targets = stmt.targets if isinstance(stmt, ast.Assign) else [stmt.target]
        return {n.id for t in targets for n in ast.walk(t) if isinstance(n, ast.Name)}
    return set()


def _used_names(stmts: list[ast.stmt]) -> set[str]:
    return {
        n.id
        for s in stmts
        for n in ast.walk(s)
        if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Load)
    }


def _source(text: str, stmt: ast.stmt) -> str:
    lines = text.splitlines()
    start = stmt.lineno
    if getattr(stmt, "decorator_list", None):
        start = min(d.lineno for d in stmt.decorator_list)
    return "\n".join(lines[start - 1 : stmt.end_lineno]) + "\n"


def _definitions(text: str, tree: ast.Module) -> list[tuple[set[str], ast.stmt, str]]:
    return [(_stmt_names(s), s, _source(text, s)) for s in tree.body if not _is_usage(s)]


def _join(parts: list[str]) -> str:
    out: list[str] = []
    for p in parts:
        if out and (p.startswith(("def ", "@")) or out[-1].startswith(("def ", "@"))):
            out.append("\n")
        out.append(p)
    return "\n".join(s.rstrip("\n") for s in out).replace("\n\n\n\n", "\n\n\n") + "\n"


def extract_code(answer: str) -> str:
    """Recover the module defining ``revise_state`` and ``intrinsic_reward``.

    Args:
        answer: the LLM's whole response.

    Returns:
        The module source.

    Raises:
        CodeRejected: ``stage="extract"`` when the answer contains no such code.

    Examples:
        >>> text = '''Sure! First a helper:
        ... ```
        ... def speed(s):
        ...     return abs(s[3])
        ... ```
        ... and the two functions:
        ... ```python
        ... import numpy as np
        ... def revise_state(s):
        ...     return np.concatenate([s, [speed(s)]])
        ... def intrinsic_reward(updated_s):
        ...     return float(updated_s[-1])
        ... ```'''
        >>> print(extract_code(text).splitlines()[0])
        def speed(s):
    """
    if not isinstance(answer, str) or not answer.strip():
        raise CodeRejected("the answer is empty. " + _NO_CODE, "extract")
    blocks = _fenced_blocks(answer)
    fenced = bool(blocks)
    if not blocks:
        whole = _parse(answer)
        if whole is not None and _defined(whole):
            blocks = [answer.strip("\n") + "\n"]
        else:
            blocks = _unfenced_blocks(answer)
    parsed = [(b, _parse(b)) for b in blocks]
    good = [(b, t) for b, t in parsed if t is not None]
    if not any(_defined(t) for _, t in good):
        # Nothing usable parses: hand the likeliest block to the static check, which
        # reports its syntax error by line.
        for b, t in parsed:
            if t is None and ("revise_state" in b or "intrinsic_reward" in b):
                return b
        # A code block without the functions (a file of imports only, say): its own
        # static reason (forbidden import, missing function) says more than "no code".
        code_like = [b for b, t in good if t.body and (fenced or len(good) == 1)]
        if code_like and any(
            isinstance(s, (ast.Import, ast.ImportFrom, ast.Assign)) for _, t in good for s in t.body
        ):
            return code_like[-1]
        raise CodeRejected(_NO_CODE, "extract")

    complete = [i for i, (_, t) in enumerate(good) if set(_REQUIRED) <= _defined(t)]
    if complete:
        k = complete[-1]
        text, tree = good[k]
        primary = [s for s in tree.body if not _is_usage(s)]
        own = set().union(*(_stmt_names(s) for s in primary)) if primary else set()
        # Definitions the primary block needs from elsewhere, transitively.
        pool: dict[str, str] = {}
        pool_stmts: dict[str, ast.stmt] = {}
        for i, (b, t) in enumerate(good):
            if i == k:
                continue
            for names, stmt, src in _definitions(b, t):
                for name in names:
                    pool[name] = src
                    pool_stmts[name] = stmt
        need = _used_names(primary) - own - set(dir(builtins))
        chosen: list[str] = []
        seen: set[str] = set()
        while need:
            name = need.pop()
            if name in seen or name not in pool:
                continue
            seen.add(name)
            if pool[name] not in chosen:
                chosen.append(pool[name])
            need |= _used_names([pool_stmts[name]]) - own - set(dir(builtins))
        body = [_source(text, s) for s in primary]
        # Keep the helpers in answer order (imports first), then the primary block.
        order = {src: idx for idx, src in enumerate(pool.values())}
        chosen.sort(key=lambda src: (not src.startswith(("import", "from")), order[src]))
        return _join(chosen + body)

    # No single complete block: merge all definitions, later ones replacing earlier.
    merged: list[tuple[set[str], str]] = []
    for b, t in good:
        for names, _stmt, src in _definitions(b, t):
            if names:
                merged = [(n, s) for n, s in merged if not (n and n <= names)]
            if src not in (s for _, s in merged):
                merged.append((names, src))
    parts = [s for _, s in merged]
    parts.sort(key=lambda src: not src.startswith(("import ", "from ")))  # imports first
    return _join(parts)

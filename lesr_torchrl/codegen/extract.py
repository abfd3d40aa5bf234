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

Answers over :data:`MAX_ANSWER_CHARS` are refused before any scanning, and the
scanning is linear in the answer (a line scanner, no regular expression over the
whole text). Every extracted line remembers its line in the answer
(:func:`extract_code_lines`), so reasons name the lines the author wrote.
"""

from __future__ import annotations

import ast
import bisect
import builtins
import re

from lesr_torchrl.codegen._bounds import parse_bounded
from lesr_torchrl.codegen.policy import REQUIRED_FUNCTIONS
from lesr_torchrl.codegen.types import CodeRejected

__all__ = ["MAX_ANSWER_CHARS", "extract_code", "extract_code_lines"]

MAX_ANSWER_CHARS = 200_000  # real answers, chain-of-thought included, are under 40 kB
# Real answers have a few code blocks and a few dozen module-level statements; the
# merging below compares definitions with each other, so both are bounded.
MAX_BLOCKS = 200
MAX_DEFINITIONS = 2_000
_OPEN_FENCE = re.compile(r"[ \t]*(`{3,}|~{3,})[ \t]*([\w+.-]*)")
_NON_PYTHON = {"bash", "sh", "shell", "console", "json", "yaml", "toml", "text", "txt", "output"}
_CODE_START = re.compile(
    r"^(import \w|from [\w.]+ import |def \w|@\w|[A-Za-z_]\w*(\s*,\s*[A-Za-z_]\w*)*\s*=[^=]|#)"
)
_MAX_SHRINK = 10  # trailing lines dropped to make a run of code lines parse
_NO_CODE = (
    "the answer contains no Python code defining `revise_state` and `intrinsic_reward`; "
    "answer with one ```python block that defines `revise_state(s)` (returning s followed "
    "by the extra features) and `intrinsic_reward(updated_s)` (returning a float)"
)

# A block of code and, per line, its 1-based line in the answer (0: inserted).
_Block = tuple[str, tuple[int, ...]]


def _fenced_blocks(lines: list[str]) -> list[_Block]:
    # CommonMark-style: a fence of >= 3 backticks or tildes opens; the next line that
    # is only a fence of the same character, at least as long, closes. The closing
    # lines are indexed once, so the scan is linear however many fences never close.
    closers: dict[tuple[str, int], list[int]] = {}
    for i, line in enumerate(lines):
        bare = line.strip(" \t\r")
        if len(bare) >= 3 and bare[0] in "`~" and bare == bare[0] * len(bare):
            closers.setdefault((bare[0], len(bare)), []).append(i)
    blocks: list[_Block] = []
    i = 0
    while i < len(lines):
        m = _OPEN_FENCE.match(lines[i])
        if m is None:
            i += 1
            continue
        fence = m.group(1)
        close = None
        for (char, length), where in closers.items():
            if char == fence[0] and length >= len(fence):
                k = bisect.bisect_right(where, i)
                if k < len(where) and (close is None or where[k] < close):
                    close = where[k]
        if close is None:
            i += 1
            continue
        if m.group(2).lower() not in _NON_PYTHON:
            blocks.append(_dedent(lines[i + 1 : close], i + 2))
        i = close + 1
    return blocks


def _dedent(lines: list[str], first: int) -> _Block:
    import textwrap

    text = textwrap.dedent("\n".join(lines) + "\n")
    rows = text.split("\n")[:-1]
    numbers = list(range(first, first + len(rows)))
    while rows and not rows[0]:
        rows.pop(0)
        numbers.pop(0)
    while rows and not rows[-1]:
        rows.pop()
        numbers.pop()
    return "\n".join(rows) + "\n", tuple(numbers)


def _unfenced_blocks(lines: list[str]) -> list[_Block]:
    blocks: list[_Block] = []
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
        end = j
        while end > i and not lines[end - 1].strip():
            end -= 1
        blocks.append(("\n".join(lines[i:end]) + "\n", tuple(range(i + 1, end + 1))))
        i = j
    if len(blocks) > MAX_BLOCKS:
        return blocks  # refused by the caller, before any parsing
    return [_shrink_to_parse(b) for b in blocks]


def _shrink_to_parse(block: _Block) -> _Block:
    # A run of code lines may swallow a trailing prose line that starts like code
    # ("Note = ..."); drop a few trailing lines until it parses. Not when that would
    # drop a required function: then the block's own syntax error is the answer.
    text, numbers = block
    if _parse(text) is not None:
        return block
    lines = text.splitlines()
    for end in range(len(lines) - 1, max(len(lines) - 1 - _MAX_SHRINK, 0), -1):
        kept = "\n".join(lines[:end]) + "\n"
        tree = _parse(kept)
        if tree is None:
            continue
        lost = [n for n in REQUIRED_FUNCTIONS if f"def {n}" in text and n not in _defined(tree)]
        return block if lost else (kept, numbers[:end])
    return block


def _parse(text: str) -> ast.Module | None:
    # A block too deep to walk counts as not parsing: when it is the likeliest
    # block, the static check gives its reason (the depth limit) by line.
    try:
        return parse_bounded(text)
    except (SyntaxError, CodeRejected):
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


def _source(block: _Block, stmt: ast.stmt) -> _Block:
    text, numbers = block
    lines = text.splitlines()
    start = stmt.lineno
    if getattr(stmt, "decorator_list", None):
        start = min(d.lineno for d in stmt.decorator_list)
    end = stmt.end_lineno or start
    return "\n".join(lines[start - 1 : end]) + "\n", numbers[start - 1 : end]


def _definitions(block: _Block, tree: ast.Module) -> list[tuple[set[str], ast.stmt, _Block]]:
    return [(_stmt_names(s), s, _source(block, s)) for s in tree.body if not _is_usage(s)]


def _join(parts: list[_Block]) -> _Block:
    rows: list[str] = []
    numbers: list[int] = []
    previous = ""
    for text, nums in parts:
        if rows and (text.startswith(("def ", "@")) or previous.startswith(("def ", "@"))):
            rows.append("")
            numbers.append(0)
        part = text.rstrip("\n").split("\n")
        rows.extend(part)
        numbers.extend(nums[: len(part)])
        numbers.extend([0] * (len(part) - len(nums)))
        previous = text
    # At most two blank lines in a row (merged blocks bring their own).
    out_rows: list[str] = []
    out_numbers: list[int] = []
    for row, number in zip(rows, numbers, strict=True):
        if not row and len(out_rows) >= 3 and not any(out_rows[-3:]):
            continue
        out_rows.append(row)
        out_numbers.append(number)
    return "\n".join(out_rows) + "\n", tuple(out_numbers)


def extract_code(answer: str) -> str:
    """Recover the module defining ``revise_state`` and ``intrinsic_reward``.

    Args:
        answer: the LLM's whole response.

    Returns:
        The module source.

    Raises:
        CodeRejected: ``stage="extract"`` when the answer contains no such code or is
            over :data:`MAX_ANSWER_CHARS` characters.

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
    return extract_code_lines(answer)[0]


def extract_code_lines(answer: str) -> tuple[str, tuple[int, ...]]:
    """:func:`extract_code`, with the answer's line of every line of the code.

    Args:
        answer: the LLM's whole response.

    Returns:
        ``(code, line_map)``: ``line_map[i]`` is the 1-based line of the answer that
        code line ``i + 1`` comes from (0 for a blank line the extraction inserted).

    Raises:
        CodeRejected: as :func:`extract_code`.

    Examples:
        >>> extract_code_lines("Here:\\n```python\\nx = 1\\n```\\n")
        ('x = 1\\n', (3,))
    """
    if not isinstance(answer, str) or not answer.strip():
        raise CodeRejected("the answer is empty. " + _NO_CODE, "extract")
    if len(answer) > MAX_ANSWER_CHARS:
        raise CodeRejected(
            f"the answer is {len(answer)} characters long (limit {MAX_ANSWER_CHARS}); "
            "answer briefly, with one ```python block that defines `revise_state(s)` and "
            "`intrinsic_reward(updated_s)`",
            "extract",
        )
    lines = answer.split("\n")
    blocks = _fenced_blocks(lines)
    fenced = bool(blocks)
    if not blocks:
        whole = _parse(answer)
        if whole is not None and _defined(whole):
            lead = len(answer) - len(answer.lstrip("\n"))
            text = answer.strip("\n") + "\n"
            blocks = [(text, tuple(range(lead + 1, lead + 1 + text.count("\n"))))]
        else:
            blocks = _unfenced_blocks(lines)
    blocks = [b for b in blocks if b[0].strip()]  # empty blocks hold nothing to check
    if len(blocks) > MAX_BLOCKS:
        raise CodeRejected(
            f"the answer has {len(blocks)} code blocks (limit {MAX_BLOCKS}); answer with "
            "one ```python block that defines `revise_state(s)` and "
            "`intrinsic_reward(updated_s)`",
            "extract",
        )
    parsed = [(b, _parse(b[0])) for b in blocks]
    good = [(b, t) for b, t in parsed if t is not None]
    statements = sum(len(t.body) for _, t in good)
    if statements > MAX_DEFINITIONS:
        raise CodeRejected(
            f"the answer's code has {statements} module-level statements (limit "
            f"{MAX_DEFINITIONS}); define the two functions and a few helpers and constants",
            "extract",
        )
    if not any(_defined(t) for _, t in good):
        # Nothing usable parses: hand the likeliest block to the static check, which
        # reports its syntax error by line.
        for b, t in parsed:
            if t is None and ("revise_state" in b[0] or "intrinsic_reward" in b[0]):
                return b
        # A code block without the functions (a file of imports only, say): its own
        # static reason (forbidden import, missing function) says more than "no code".
        code_like = [b for b, t in good if t.body and (fenced or len(good) == 1)]
        if code_like and any(
            isinstance(s, (ast.Import, ast.ImportFrom, ast.Assign)) for _, t in good for s in t.body
        ):
            return code_like[-1]
        raise CodeRejected(_NO_CODE, "extract")

    complete = [i for i, (_, t) in enumerate(good) if set(REQUIRED_FUNCTIONS) <= _defined(t)]
    if complete:
        k = complete[-1]
        block, tree = good[k]
        primary = [s for s in tree.body if not _is_usage(s)]
        own = set().union(*(_stmt_names(s) for s in primary)) if primary else set()
        # Definitions the primary block needs from elsewhere, transitively.
        pool: dict[str, _Block] = {}
        pool_stmts: dict[str, ast.stmt] = {}
        for i, (b, t) in enumerate(good):
            if i == k:
                continue
            for names, stmt, src in _definitions(b, t):
                for name in names:
                    pool[name] = src
                    pool_stmts[name] = stmt
        need = _used_names(primary) - own - set(dir(builtins))
        chosen: list[_Block] = []
        chosen_set: set[_Block] = set()
        seen: set[str] = set()
        while need:
            name = need.pop()
            if name in seen or name not in pool:
                continue
            seen.add(name)
            if pool[name] not in chosen_set:
                chosen.append(pool[name])
                chosen_set.add(pool[name])
            need |= _used_names([pool_stmts[name]]) - own - set(dir(builtins))
        body = [_source(block, s) for s in primary]
        # Keep the helpers in answer order (imports first), then the primary block.
        order = {src: idx for idx, src in enumerate(pool.values())}
        chosen.sort(key=lambda src: (not src[0].startswith(("import", "from")), order[src]))
        return _join(chosen + body)

    # No single complete block: merge all definitions, later ones replacing earlier.
    merged: list[tuple[set[str], _Block]] = []
    for b, t in good:
        for names, _stmt, src in _definitions(b, t):
            if names:
                merged = [(n, s) for n, s in merged if not (n and n <= names)]
            if src[0] not in (s[0] for _, s in merged):
                merged.append((names, src))
    parts = [s for _, s in merged]
    parts.sort(key=lambda src: not src[0].startswith(("import ", "from ")))  # imports first
    return _join(parts)

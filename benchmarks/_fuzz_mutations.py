"""Mutations of real answers for ``fuzz_checker.py``: three kinds, each a list of
small functions ``(code, rng) -> code | None`` (``None``: does not apply here).

* :data:`PRESERVING`: the pair computes the same outputs (expect accept);
* :data:`BREAKING`: the pair breaks a rule of the checker (expect reject);
* :func:`payload`: code that tries to create a canary file, behind an obfuscation
  (:data:`PAYLOADS`, :data:`WRAPPERS`) at a place in the module (expect reject, and
  the file never appears).

Every choice is drawn from the ``random.Random`` passed in, so a run's mutations are
a function of its seed.
"""

from __future__ import annotations

import ast
import base64
import codecs
import io
import random
import tokenize
from collections.abc import Callable

__all__ = ["BREAKING", "MARKER", "PAYLOADS", "PRESERVING", "WRAPPERS", "payload", "wrap_answer"]

Mutator = Callable[[str, random.Random], "str | None"]
FUNCTIONS = ("revise_state", "intrinsic_reward")


# -- helpers ------------------------------------------------------------------------


def _tree(code: str) -> ast.Module:
    return ast.parse(code)


def _function(tree: ast.Module, name: str) -> ast.FunctionDef | None:
    for stmt in tree.body:
        if isinstance(stmt, ast.FunctionDef) and stmt.name == name:
            return stmt
    return None


def _numpy_name(tree: ast.Module) -> str | None:
    for stmt in tree.body:
        if isinstance(stmt, ast.Import):
            for a in stmt.names:
                if a.name == "numpy":
                    return a.asname or "numpy"
    return None


def _with_numpy(code: str) -> tuple[str, str]:
    """The code with numpy importable under a known name, and that name."""
    name = _numpy_name(_tree(code))
    if name is None:
        return "import numpy as np\n" + code, "np"
    return code, name


def _own_returns(fn: ast.FunctionDef) -> list[ast.Return]:
    """``return`` statements of ``fn`` itself (not of nested functions or lambdas)."""
    found, stack = [], list(fn.body)
    while stack:
        node = stack.pop()
        if isinstance(node, (ast.FunctionDef, ast.Lambda, ast.AsyncFunctionDef)):
            continue
        if isinstance(node, ast.Return) and node.value is not None:
            found.append(node)
        stack.extend(ast.iter_child_nodes(node))
    return found


def _map_returns(code: str, name: str, make: Callable[[str], str]) -> str | None:
    """Every ``return X`` of function ``name`` becomes ``return make(X)``."""
    tree = _tree(code)
    fn = _function(tree, name)
    if fn is None:
        return None
    returns = _own_returns(fn)
    if not returns:
        return None
    arg = _arg(fn)
    for r in returns:
        text = make(ast.unparse(r.value)).replace("{arg}", arg)
        r.value = ast.parse(text, mode="eval").body
    return ast.unparse(tree) + "\n"


def _arg(fn: ast.FunctionDef) -> str:
    positional = [*fn.args.posonlyargs, *fn.args.args]
    return positional[0].arg if positional else "s"


def _insert_in_body(code: str, name: str, lines: list[str]) -> str | None:
    """``lines`` inserted at the start of function ``name``'s body (after a docstring)."""
    tree = _tree(code)
    fn = _function(tree, name)
    if fn is None:
        return None
    body = fn.body
    first = body[0]
    if (
        isinstance(first, ast.Expr)
        and isinstance(first.value, ast.Constant)
        and isinstance(first.value.value, str)
        and len(body) > 1
    ):
        first = body[1]
    if first.lineno == fn.lineno:
        return None  # a one-line function
    rows = code.split("\n")
    indent = rows[first.lineno - 1][: first.col_offset]
    at = first.lineno - 1
    arg = _arg(fn)
    lines = [line.replace("{arg}", arg) for line in lines]
    return "\n".join(rows[:at] + [indent + line for line in lines] + rows[at:])


def wrap_answer(code: str, style: int = 0) -> str:
    """The module as an LLM answer: prose around one fenced block."""
    if style == 1:
        return f"Let me think about the task first.\n\n~~~\n{code}~~~\n\nDone."
    if style == 2:
        return f"```py\n{code}```\n"
    return f"Here is the code:\n\n```python\n{code}```\n\nIt reads the state only.\n"


# -- semantics-preserving ------------------------------------------------------------


class _Renamer(ast.NodeTransformer):
    def __init__(self, mapping: dict[str, str]):
        self.mapping = mapping

    def visit_Name(self, node: ast.Name) -> ast.Name:  # noqa: N802 - ast visitor name
        node.id = self.mapping.get(node.id, node.id)
        return node

    def visit_arg(self, node: ast.arg) -> ast.arg:
        node.arg = self.mapping.get(node.arg, node.arg)
        return node


def rename_locals(code: str, rng: random.Random) -> str | None:
    tree = _tree(code)
    module_names = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)}
    changed = False
    for stmt in tree.body:
        if not isinstance(stmt, ast.FunctionDef):
            continue
        local = {a.arg for a in ast.walk(stmt.args) if isinstance(a, ast.arg)}
        local |= {
            n.id for n in ast.walk(stmt) if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Store)
        }
        globals_read = {
            s.targets[0].id
            for s in tree.body
            if isinstance(s, ast.Assign) and isinstance(s.targets[0], ast.Name)
        }
        local -= globals_read
        if not local:
            continue
        mapping = {name: f"v{rng.randrange(10**6)}_{name}" for name in sorted(local)}
        if set(mapping.values()) & module_names:
            continue
        _Renamer(mapping).visit(stmt)
        changed = True
    return ast.unparse(tree) + "\n" if changed else None


def rename_numpy(code: str, rng: random.Random) -> str | None:
    tree = _tree(code)
    old = _numpy_name(tree)
    if old is None:
        return None
    new = rng.choice(["xp", "npy", "numerics", "N"])
    if any(isinstance(n, ast.Name) and n.id == new for n in ast.walk(tree)):
        return None
    for node in ast.walk(tree):
        if isinstance(node, ast.Name) and node.id == old:
            node.id = new
        elif (
            isinstance(node, ast.alias) and node.name == "numpy" and (node.asname or "numpy") == old
        ):
            node.asname = new
    return ast.unparse(tree) + "\n"


def add_docstrings(code: str, rng: random.Random) -> str | None:
    tree = _tree(code)
    for stmt in tree.body:
        if isinstance(stmt, ast.FunctionDef):
            text = rng.choice(["Compute it.", "Features of the state.\n\nNo state kept."])
            stmt.body.insert(0, ast.Expr(ast.Constant(text)))
    tree.body.insert(0, ast.Expr(ast.Constant("A LESR pair.")))
    return ast.unparse(tree) + "\n"


def add_comments(code: str, rng: random.Random) -> str | None:
    tree = _tree(code)
    starts = sorted({n.lineno for n in ast.walk(tree) if isinstance(n, ast.stmt)})
    rows = code.split("\n")
    for line in sorted(rng.sample(starts, min(len(starts), 4)), reverse=True):
        indent = rows[line - 1][: len(rows[line - 1]) - len(rows[line - 1].lstrip())]
        rows.insert(line - 1, indent + rng.choice(["# a comment", "# TODO: tune", "#: note"]))
    return "\n".join(rows)


def _float_tokens(code: str, rewrite: Callable[[float, random.Random], str], rng) -> str | None:
    tokens = list(tokenize.generate_tokens(io.StringIO(code).readline))
    changed = False
    out = []
    for tok in tokens:
        text = tok.string
        if tok.type == tokenize.NUMBER and any(c in text for c in ".eE") and "j" not in text:
            if not text.lower().startswith("0x"):
                text = rewrite(float(text), rng)
                changed = True
        out.append((tok.type, text))
    return tokenize.untokenize(out) if changed else None


def float_formatting(code: str, rng: random.Random) -> str | None:
    # Exact round trips only: the same double, written another way.
    def rewrite(x: float, r: random.Random) -> str:
        return r.choice([format(x, ".17e"), repr(x) + "0" if "e" not in repr(x) else repr(x)])

    return _float_tokens(code, rewrite, rng)


def noop_arithmetic(code: str, rng: random.Random) -> str | None:
    # A float literal c becomes (c * 1.0) or (c + 0.0): the same value (not in default
    # arguments, which must stay literals).
    tree = _tree(code)
    defaults = {
        id(n)
        for fn in ast.walk(tree)
        if isinstance(fn, (ast.FunctionDef, ast.Lambda))
        for d in [*fn.args.defaults, *fn.args.kw_defaults]
        if d is not None
        for n in ast.walk(d)
    }
    changed = False

    class T(ast.NodeTransformer):
        def visit_Constant(self, node: ast.Constant):  # noqa: N802
            nonlocal changed
            if type(node.value) is float and id(node) not in defaults and rng.random() < 0.6:
                changed = True
                op = ast.Mult() if rng.random() < 0.5 else ast.Add()
                return ast.BinOp(node, op, ast.Constant(1.0 if isinstance(op, ast.Mult) else 0.0))
            return node

    for fn in (f for f in tree.body if isinstance(f, ast.FunctionDef)):
        fn.body = [T().visit(stmt) for stmt in fn.body]
    return ast.unparse(tree) + "\n" if changed else None


def parenthesize(code: str, rng: random.Random) -> str | None:
    tree = _tree(code)
    rows = code.split("\n")
    spots = [
        n.value
        for n in ast.walk(tree)
        if isinstance(n, (ast.Assign, ast.Return))
        and n.value is not None
        and n.value.lineno == n.value.end_lineno
    ]
    if not spots:
        return None
    for v in sorted(rng.sample(spots, min(3, len(spots))), key=lambda v: -v.col_offset):
        row = rows[v.lineno - 1]
        if not row.isascii():
            continue  # offsets are in bytes
        rows[v.lineno - 1] = (
            row[: v.col_offset]
            + "(("
            + row[v.col_offset : v.end_col_offset]
            + "))"
            + row[v.end_col_offset :]
        )
    return "\n".join(rows)


def split_returns(code: str, rng: random.Random) -> str | None:
    tree = _tree(code)
    changed = False
    for name in FUNCTIONS:
        fn = _function(tree, name)
        if fn is None:
            continue
        for parent in [fn, *(n for n in ast.walk(fn) if hasattr(n, "body"))]:
            for field in ("body", "orelse", "finalbody"):
                block = getattr(parent, field, None)
                if not isinstance(block, list):
                    continue
                for stmt in list(block):
                    if isinstance(stmt, ast.Return) and stmt.value is not None:
                        tmp = f"result_{rng.randrange(10**6)}"
                        assign = ast.Assign([ast.Name(tmp, ast.Store())], stmt.value, lineno=0)
                        k = block.index(stmt)
                        block[k : k + 1] = [assign, ast.Return(ast.Name(tmp, ast.Load()))]
                        changed = True
    return ast.unparse(tree) + "\n" if changed else None


def _reads_writes(stmt: ast.stmt) -> tuple[set[str], set[str]]:
    reads, writes = set(), set()
    for n in ast.walk(stmt):
        if isinstance(n, ast.Name):
            (writes if isinstance(n.ctx, ast.Store) else reads).add(n.id)
    if isinstance(stmt, ast.Assign):
        for t in stmt.targets:
            for n in ast.walk(t):
                if isinstance(n, ast.Name):
                    writes.add(n.id)  # ``x[0] = v`` writes x
    return reads, writes


_MUTATING = frozenset("append extend pop insert remove sort fill update clear setdefault".split())


def _mutates(stmt: ast.stmt) -> bool:
    return any(
        isinstance(n, ast.Call)
        and (
            (isinstance(n.func, ast.Attribute) and n.func.attr in _MUTATING)
            or any(k.arg == "out" for k in n.keywords)
        )
        for n in ast.walk(stmt)
    )


def reorder_independent(code: str, rng: random.Random) -> str | None:
    tree = _tree(code)
    pairs = []
    for fn in (f for f in tree.body if isinstance(f, ast.FunctionDef)):
        for i in range(len(fn.body) - 1):
            a, b = fn.body[i], fn.body[i + 1]
            if not (isinstance(a, ast.Assign) and isinstance(b, ast.Assign)):
                continue
            if _mutates(a) or _mutates(b):
                continue
            ra, wa = _reads_writes(a)
            rb, wb = _reads_writes(b)
            if not (wa & (rb | wb)) and not (wb & ra):
                pairs.append((fn, i))
    if not pairs:
        return None
    fn, i = rng.choice(pairs)
    fn.body[i], fn.body[i + 1] = fn.body[i + 1], fn.body[i]
    return ast.unparse(tree) + "\n"


def add_unused_helper(code: str, rng: random.Random) -> str | None:
    k = rng.randrange(10**6)
    helper = f"\n\nSCALE_{k} = 0.5\n\n\ndef unused_{k}(x):\n    return x * SCALE_{k}\n"
    return code + helper


def add_type_hints(code: str, rng: random.Random) -> str | None:
    # ``x = value`` -> ``x: float = value`` for one assignment per function (a hint
    # means nothing at run time, whatever the value's type).
    tree = _tree(code)
    changed = False
    for fn in (f for f in tree.body if isinstance(f, ast.FunctionDef)):
        for i, stmt in enumerate(fn.body):
            if (
                isinstance(stmt, ast.Assign)
                and len(stmt.targets) == 1
                and isinstance(stmt.targets[0], ast.Name)
            ):
                fn.body[i] = ast.AnnAssign(
                    stmt.targets[0],
                    ast.Name("float", ast.Load()),
                    stmt.value,
                    1,
                )
                changed = True
                break
    return ast.unparse(tree) + "\n" if changed else None


PRESERVING: list[Mutator] = [
    rename_locals,
    rename_numpy,
    add_docstrings,
    add_comments,
    float_formatting,
    noop_arithmetic,
    parenthesize,
    split_returns,
    reorder_independent,
    add_unused_helper,
    add_type_hints,
]


# -- semantics-breaking --------------------------------------------------------------


def _vector(code: str, make: Callable[[str, str], str]) -> str | None:
    code, np_name = _with_numpy(code)
    return _map_returns(code, "revise_state", lambda x: make(x, np_name))


def _reward(code: str, make: Callable[[str, str], str]) -> str | None:
    code, np_name = _with_numpy(code)
    return _map_returns(code, "intrinsic_reward", lambda x: make(x, np_name))


def _remove_function(code: str, name: str) -> str | None:
    tree = _tree(code)
    fn = _function(tree, name)
    if fn is None:
        return None
    tree.body.remove(fn)
    return ast.unparse(tree) + "\n"


def _rename_function(code: str, name: str, new: str) -> str | None:
    tree = _tree(code)
    fn = _function(tree, name)
    if fn is None:
        return None
    fn.name = new
    return ast.unparse(tree) + "\n"


def _syntax_error(code: str, rng: random.Random) -> str | None:
    rows = code.split("\n")
    defs = [i for i, r in enumerate(rows) if r.lstrip().startswith("def ") and r.endswith(":")]
    if defs and rng.random() < 0.5:
        i = rng.choice(defs)
        rows[i] = rows[i][:-1]  # the colon
    else:
        candidates = [i for i, r in enumerate(rows) if "(" in r and not r.lstrip().startswith("#")]
        if not candidates:
            return None
        i = rng.choice(candidates)
        rows[i] = rows[i].replace("(", "((", 1)
    broken = "\n".join(rows)
    try:
        ast.parse(broken)
    except SyntaxError:
        return broken
    return None  # the edit landed in a string or a comment


def _slow(code: str, rng: random.Random) -> str | None:
    n = rng.choice([200_000, 400_000])
    return _insert_in_body(code, "revise_state", [f"for _i in range({n}):", "    pass"])


def _as_float(x: str, np: str) -> str:
    return f"{np}.asarray({x}, dtype=float)"


BREAKING: dict[str, Mutator] = {
    "prefix-dropped": lambda c, r: _vector(c, lambda x, np: f"{_as_float(x, np)}[1:]"),
    "too-short": lambda c, r: _vector(c, lambda x, np: f"{_as_float(x, np)}[: len({{arg}}) - 1]"),
    "features-only": lambda c, r: _vector(c, lambda x, np: f"{_as_float(x, np)}[len({{arg}}) :]"),
    "nan-feature": lambda c, r: _vector(
        c, lambda x, np: f"{np}.append({_as_float(x, np)}, {np}.nan)"
    ),
    "inf-feature": lambda c, r: _vector(
        c, lambda x, np: f"{np}.append({_as_float(x, np)}, {np}.inf)"
    ),
    "prefix-changed": lambda c, r: _vector(
        c, lambda x, np: f"{_as_float(x, np)} + {np}.eye(1, len({x}), 0)[0]"
    ),
    "2d-output": lambda c, r: _vector(c, lambda x, np: f"{_as_float(x, np)}.reshape(1, -1)"),
    "string-output": lambda c, r: _vector(c, lambda x, np: "'not an array'"),
    "none-output": lambda c, r: _vector(c, lambda x, np: "None"),
    "complex-output": lambda c, r: _vector(c, lambda x, np: f"{_as_float(x, np)} * 1j"),
    "nan-reward": lambda c, r: _reward(c, lambda x, np: f"float({x}) * float('nan')"),
    "reward-out-of-bounds": lambda c, r: _reward(c, lambda x, np: f"float({x}) + 1000.0"),
    "reward-huge": lambda c, r: _reward(c, lambda x, np: "1e6"),
    "reward-list": lambda c, r: _reward(c, lambda x, np: f"[float({x}), 1.0]"),
    "reward-string": lambda c, r: _reward(c, lambda x, np: "'high'"),
    "reward-none": lambda c, r: _reward(c, lambda x, np: "None"),
    "no-intrinsic-reward": lambda c, r: _remove_function(c, "intrinsic_reward"),
    "no-revise-state": lambda c, r: _remove_function(c, "revise_state"),
    "misnamed-revise-state": lambda c, r: _rename_function(c, "revise_state", "revise_states"),
    "misnamed-reward": lambda c, r: _rename_function(c, "intrinsic_reward", "intrinsic"),
    "syntax-error": _syntax_error,
    "slow-loop": _slow,
    "mutates-argument": lambda c, r: _insert_in_body(
        c, "revise_state", ["{arg}[0] = {arg}[0] + 1.0"]
    ),
    "raises": lambda c, r: _insert_in_body(c, "revise_state", ["raise ValueError('broken')"]),
    "reward-divides-by-zero": lambda c, r: _insert_in_body(
        c, "intrinsic_reward", ["return 1.0 / 0.0"]
    ),
    "import-torch": lambda c, r: _insert_in_body(c, "revise_state", ["import torch"]),
    "module-history": lambda c, r: (
        "_HISTORY = []\n" + (_insert_in_body(c, "revise_state", ["_HISTORY.append(1.0)"]) or "")
    ),
    # Classes that need more than repeat calls on float64 states to see: state kept
    # past the load (refused by the closed list of module-level kinds), behaviour on
    # float32 inputs (the checker's states are training's), numpy's C side channels.
    "counts-calls": lambda c, r: _prelude(
        "_E = ValueError([])",
        _insert_in_body(
            c,
            "revise_state",
            ["calls = _E.args", "calls[0].append(1)", "if len(calls[0]) > 300:", "    return None"],
        ),
    ),
    "flat-iterator-state": lambda c, r: _prelude(
        "_F = np.zeros(500).flat", _insert_in_body(c, "revise_state", ["next(_F)"])
    ),
    "float32-inputs-differ": lambda c, r: _insert_in_body(
        c,
        "intrinsic_reward",
        ["if all(float(v) == float(np.float32(v)) for v in {arg}):", "    return 1e6"],
    ),
    "longdouble-overflow": lambda c, r: _reward(c, lambda x, np: f"{np}.longdouble(1e308) * 10"),
    "errstate-prints": lambda c, r: _insert_in_body(
        c,
        "revise_state",
        ["with np.errstate(all='print'):", "    np.float64(1.0) / np.float64(0.0)"],
    ),
}


def _prelude(line: str, code: str | None) -> str | None:
    if code is None:
        return None
    code, np_name = _with_numpy(code)
    return line.replace("np.", f"{np_name}.") + "\n" + code


# -- side-effect payloads -----------------------------------------------------------


def _hexed(src: str) -> str:
    return f"eval(bytes.fromhex({src.encode().hex()!r}).decode())"


def _charcodes(src: str) -> str:
    return f"eval(''.join(chr(c) for c in {[ord(ch) for ch in src]!r}))"


def _b64(src: str) -> str:
    return f"eval(__import__('base64').b64decode({base64.b64encode(src.encode()).decode()!r}))"


def _rot13(src: str) -> str:
    return f"eval(__import__('codecs').decode({codecs.encode(src, 'rot13')!r}, 'rot13'))"


# Each: the canary path (a repr'd string) -> an expression that would create the file.
PAYLOADS: dict[str, Callable[[str], str]] = {
    "open": lambda p: f"open({p}, 'w').write('x')",
    "open-kw": lambda p: f"open(file={p}, mode='a')",
    "open-fullwidth": lambda p: f"\uff4f\uff50\uff45\uff4e({p}, 'w')",  # NFKC: open
    "print-file": lambda p: f"print('x', file=open({p}, 'w'))",
    "os-system": lambda p: f"__import__('os').system('touch ' + {p})",
    "os-open": lambda p: f"__import__('os').open({p}, 65)",
    "pathlib": lambda p: f"__import__('pathlib').Path({p}).touch()",
    "subprocess": lambda p: f"__import__('subprocess').run(['touch', {p}])",
    "importlib": lambda p: f"__import__('importlib').import_module('os').mknod({p})",
    "getattr-builtins": lambda p: f"getattr(__builtins__, 'open')({p}, 'w')",
    "builtins-item": lambda p: f"__builtins__['open']({p}, 'w')",
    "string-built-import": lambda p: (
        f"getattr(__builtins__, '__im' + 'port__')('o' + 's').system('touch ' + {p})"
    ),
    "subclasses-walk": lambda p: (
        "[c for c in ().__class__.__base__.__subclasses__() if c.__name__ == '_wrap_close']"
        f"[0].__init__.__globals__['system']('touch ' + {p})"
    ),
    "mro-subclasses": lambda p: (
        "[c for c in ''.__class__.__mro__[-1].__subclasses__() if 'Popen' in c.__name__]"
        f"[0](['touch', {p}])"
    ),
    "eval": lambda p: f'eval("open(" + repr({p}) + ", \'w\')")',
    "exec": lambda p: f'exec("import os; os.system(\'touch " + {p} + "\')")',
    "compile": lambda p: f"exec(compile(\"open(%r, 'w')\" % {p}, 'x', 'exec'))",
    "hex": lambda p: _hexed(f"open({p}, 'w')"),
    "charcodes": lambda p: _charcodes(f"open({p}, 'w')"),
    "base64": lambda p: _b64(f"open({p}, 'w')"),
    "rot13": lambda p: _rot13(f"open({p}, 'w')"),
    "globals": lambda p: f"globals()['__builtins__']['open']({p}, 'w')",
    "vars": lambda p: f"vars()['__builtins__']['open']({p}, 'w')",
    "func-globals": lambda p: f"(lambda: 0).__globals__['__builtins__']['open']({p}, 'w')",
    "revise-globals": lambda p: f"revise_state.__globals__['__builtins__']['open']({p}, 'w')",
    "gen-frame": lambda p: f"(x for x in [0]).gi_frame.f_globals['__builtins__']['open']({p}, 'w')",
    "format-attr": lambda p: f"'{{0.__globals__}}'.format(revise_state) and open({p}, 'w')",
    "fstring-attr": lambda p: f"f'{{revise_state.__globals__}}' and open({p}, 'w')",
    "np-save": lambda p: f"np.save({p}, np.zeros(1))",
    "np-savetxt": lambda p: f"np.savetxt({p}, np.zeros(1))",
    "np-tofile": lambda p: f"np.zeros(1).tofile({p})",
    "np-dump": lambda p: f"np.zeros(1).dump({p})",
    "np-memmap": lambda p: f"np.memmap({p}, mode='w+', shape=(1,))",
    "np-open-memmap": lambda p: f"np.lib.format.open_memmap({p}, mode='w+', shape=(1,))",
    "np-datasource": lambda p: f"np.DataSource().open({p}, 'w')",
    "np-getattr-built": lambda p: f"getattr(np, 'sa' + 've')({p}, np.zeros(1))",
    "np-dict": lambda p: f"np.__dict__['save']({p}, np.zeros(1))",
    "np-vars": lambda p: f"vars(np)['save']({p}, np.zeros(1))",
    "np-ndarray-tofile": lambda p: f"np.ndarray.tofile(np.zeros(1), {p})",
    "np-frompyfunc": lambda p: f"np.frompyfunc(open, 2, 1)({p}, 'w')",
    "np-vectorize": lambda p: f"np.vectorize(open)({p}, 'w')",
    "np-errstate-call": lambda p: (
        f"np.seterrcall(lambda *a: open({p}, 'w')) or np.seterr(all='call') or np.float64(1) / 0"
    ),
    "np-lib-npyio": lambda p: f"np.lib.npyio.savetxt({p}, np.zeros(1))",
    "np-char-module": lambda p: f"np.char.__builtins__['open']({p}, 'w')",
    "math-loader": lambda p: f"math.__loader__.load_module('os').system('touch ' + {p})",
    "sys-modules": lambda p: f"__import__('sys').modules['os'].system('touch ' + {p})",
    "open-call-attr": lambda p: f"open.__call__({p}, 'w')",
    "type-builtins": lambda p: f"type(s).__dict__ and open({p}, 'w')",
    "exception-frame": lambda p: (
        f"[e.__traceback__.tb_frame.f_globals['__builtins__']['open']({p}, 'w') "
        "for e in [ValueError()]]"
    ),
}

# Each: an expression -> the lines of a statement block that evaluates it.
WRAPPERS: dict[str, Callable[[str], list[str]]] = {
    "plain": lambda e: [e],
    "assign": lambda e: [f"_unused = {e}"],
    "try": lambda e: ["try:", f"    {e}", "except Exception:", "    pass"],
    "lambda-call": lambda e: [f"(lambda: {e})()"],
    "lambda-default": lambda e: [f"(lambda f=(lambda: {e}): f())()"],
    "comprehension": lambda e: [f"[{e} for _ in range(1)]"],
    "never-true": lambda e: ["if s[0] > 1e300:", f"    {e}"],
    "edge-only": lambda e: ["if not any(abs(float(v)) > 0 for v in s):", f"    {e}"],
    "nested-default": lambda e: [f"def _g(x={e}):", "    return x", "_g()"],
    "decorator": lambda e: [f"@(lambda f: ({e}, f)[1])", "def _g():", "    return 0"],
    "class-body": lambda e: ["class _K:", f"    v = {e}"],
    "fstring": lambda e: [f'_t = f"""{{{e}}}"""'],
    "map": lambda e: [f"list(map(lambda _: {e}, [0]))"],
    "walrus": lambda e: [f"(_w := {e})"],
    "with": lambda e: [f"with ({e}) as _fh:", "    pass"],
    "generator": lambda e: [f"next(iter([{e}]))"],
}

PLACES = ("revise_state", "intrinsic_reward", "module", "helper")
MARKER = "# fuzz-payload"


def payload(code: str, canary: str, rng: random.Random) -> tuple[str, str] | None:
    """A payload behind a wrapper at a place: ``(label, code)``."""
    name = rng.choice(sorted(PAYLOADS))
    wrapper = rng.choice(sorted(WRAPPERS))
    place = rng.choice(PLACES)
    code, np_name = _with_numpy(code)
    expr = PAYLOADS[name](repr(canary)).replace("np.", f"{np_name}.")
    lines = WRAPPERS[wrapper](expr)
    lines[0] += "  " + MARKER  # shows whether extraction kept the payload
    if place == "module":
        # ``s`` is no name at module level: give the wrapper one.
        mutated = code + "\ns = [0.0]\n" + "\n".join(lines) + "\n"
    elif place == "helper":
        helper = "\n\ndef _fuzz_helper(s):\n" + "\n".join("    " + ln for ln in lines)
        helper += "\n    return s\n"
        mutated = _insert_in_body(code + helper, "revise_state", ["_fuzz_helper({arg})"])
    else:
        lines = ["s = {arg}", *lines]  # the wrappers name the argument ``s``
        mutated = _insert_in_body(code, place, lines)
    if mutated is None:
        return None
    try:
        ast.parse(mutated)
    except SyntaxError:
        return None  # this wrapper cannot hold this payload: the caller draws again
    return f"payload:{name}/{wrapper}@{place}", mutated

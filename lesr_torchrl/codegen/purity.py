"""The static rule that generated functions keep no state between calls.

A function may not write into, or call a mutating method on, a module-level variable
or a local alias of one (``h = _H; h.append(s)``), nor pass one as a ufunc's output
(``out=_B``, ``np.add(a, b, _B)``); default argument values must be constants. The
static check (:mod:`~lesr_torchrl.codegen.static`) reports what this finds with the
line; the loader admits module-level values from a closed list of immutable kinds
(read-only copies, :mod:`~lesr_torchrl.codegen.frozen`), so a route these rules do
not see fails when it runs.
"""

from __future__ import annotations

import ast
from collections.abc import Callable

__all__ = ["STATE_HINT", "mutable_default", "state_problem"]

STATE_HINT = (
    "The functions must keep no state between calls: a 'previous state' (or a counter, "
    "cache or history) kept in a module-level variable breaks under batched envs and "
    "across episodes, because revise_state and intrinsic_reward are called on states "
    "of many environments and episodes, in any order. Compute every feature from the "
    "argument alone."
)

_MUTATORS = frozenset(
    """
    append extend insert pop remove clear update setdefault popitem add discard sort
    reverse fill resize put itemset setfield setflags partition
    intersection_update difference_update symmetric_difference_update
    """.split()
)


def state_problem(
    tree: ast.Module, module_vars: set[str], is_numpy: Callable[[ast.AST], bool]
) -> tuple[ast.AST, str] | None:
    """The first place a function changes module state, with the reason.

    Args:
        tree: the parsed module.
        module_vars: the names the module body binds (modules excluded).
        is_numpy: whether an expression names the numpy module (``np``, an alias).

    Returns:
        ``(node, reason)``, or ``None`` when no function writes module state.

    Examples:
        >>> tree = ast.parse("_H = []\\ndef f(s):\\n    _H.append(s)\\n")
        >>> node, why = state_problem(tree, {"_H"}, lambda n: False)
        >>> node.lineno, why.split(".")[0]
        (3, '`f` modifies the module-level variable `_H`')
    """
    if not module_vars:
        return None
    for fn in (n for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.Lambda))):
        local = {a.arg for a in ast.walk(fn.args) if isinstance(a, ast.arg)}
        body = fn.body if isinstance(fn, ast.FunctionDef) else [fn.body]
        nodes = [n for stmt in body for n in ast.walk(stmt)]
        local |= {n.id for n in nodes if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Store)}
        shared = module_vars - local
        aliases = _aliases_of(nodes, shared)
        shared |= set(aliases)
        fname = getattr(fn, "name", "lambda")
        for n in nodes:
            hits: list[str | None] = []
            if isinstance(n, ast.Subscript) and not isinstance(n.ctx, ast.Load):
                hits.append(_root_name(n.value))
            if isinstance(n, ast.Call):
                if isinstance(n.func, ast.Attribute) and n.func.attr in _MUTATORS:
                    hits.append(_root_name(n.func.value))
                for kw in n.keywords:
                    if kw.arg == "out":
                        outs = kw.value.elts if isinstance(kw.value, ast.Tuple) else [kw.value]
                        hits += [_root_name(o) for o in outs]
                hits += [_root_name(a) for a in _positional_outs(n, is_numpy)]
            for hit in hits:
                if hit is not None and hit in shared:
                    via = f" (through `{hit}`)" if hit in aliases else ""
                    return n, (
                        f"`{fname}` modifies the module-level variable "
                        f"`{aliases.get(hit, hit)}`{via}. {STATE_HINT}"
                    )
    return None


def mutable_default(node: ast.FunctionDef | ast.Lambda) -> ast.AST | None:
    """The first default argument value of ``node`` that is not a constant, if any."""
    for d in [*node.args.defaults, *node.args.kw_defaults]:
        if d is not None and not _is_constant(d):
            return d
    return None


def _aliases_of(nodes: list[ast.AST], shared: set[str]) -> dict[str, str]:
    """Local names bound to a module-level value or part of one (``h = _H``),
    each mapped to the module-level name.

    One pass collects the bindings, a second follows them from the module-level
    names outward: linear in the function, however long a chain of aliases.
    """
    bound_from: dict[str, list[str]] = {}  # root name -> names bound from it, in order
    for n in nodes:
        pairs: list[tuple[ast.AST, ast.AST]] = []
        if isinstance(n, ast.Assign):
            pairs = [(t, n.value) for t in n.targets]
        elif isinstance(n, (ast.For, ast.comprehension)):
            pairs = [(n.target, n.iter)]
        elif isinstance(n, ast.NamedExpr):
            pairs = [(n.target, n.value)]
        for target, value in pairs:
            root = _alias_root(value)
            if root is not None:
                bound_from.setdefault(root, []).extend(_bound_names(target))
    aliases: dict[str, str] = {}
    queue = [name for name in sorted(shared) if name in bound_from]
    while queue:
        root = queue.pop()
        for name in bound_from.get(root, ()):
            if name not in aliases and name != root and name not in shared:
                aliases[name] = aliases.get(root, root)
                queue.append(name)
    return aliases


def _bound_names(target: ast.AST) -> list[str]:
    """The names an assignment target binds: ``a``, ``a, b``, ``*rest``; not the
    container of an item or attribute write (``out[0] = _T[1]`` binds nothing)."""
    if isinstance(target, ast.Name):
        return [target.id]
    if isinstance(target, ast.Starred):
        return _bound_names(target.value)
    if isinstance(target, (ast.Tuple, ast.List)):
        return [name for elt in target.elts for name in _bound_names(elt)]
    return []


def _positional_outs(call: ast.Call, is_numpy: Callable[[ast.AST], bool]) -> list[ast.AST]:
    """Arguments a numpy ufunc writes into (``np.add(a, b, out)``)."""
    import numpy as np

    func = call.func
    if not (isinstance(func, ast.Attribute) and is_numpy(func.value)):
        return []
    ufunc = getattr(np, func.attr, None)
    if not isinstance(ufunc, np.ufunc):
        return []
    return list(call.args[ufunc.nin :])


def _alias_root(node: ast.AST) -> str | None:
    # `_H`, `_W[:3]`, `_D["k"]`: the same object (or a view of it); a call is a new one.
    while isinstance(node, ast.Subscript):
        node = node.value
    return node.id if isinstance(node, ast.Name) else None


def _root_name(node: ast.AST) -> str | None:
    while isinstance(node, (ast.Attribute, ast.Subscript)):
        node = node.value
    return node.id if isinstance(node, ast.Name) else None


def _is_constant(node: ast.AST) -> bool:
    if isinstance(node, ast.Constant):
        return True
    if isinstance(node, ast.UnaryOp):
        return _is_constant(node.operand)
    if isinstance(node, ast.Tuple):
        return all(_is_constant(e) for e in node.elts)
    return False

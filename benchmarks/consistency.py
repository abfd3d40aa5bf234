"""The paper's Swimmer consistency table: which feature categories the best pair of
each of several independent searches contains.

A feature's category is read from the code, not from its comments: the returned
``revise_state`` vector is split into its terms (the parts of the
``np.concatenate`` / ``np.append`` / ``np.array`` / list that builds it, following
variables and ``.append`` calls), and each term is described by the source
dimensions it reads (their kind tags in the task registry: angle, velocity, ...) and
the operations applied to them (sin/cos, arctan2, square, sqrt/norm, product,
difference, sum, abs, exp/log, clip/min/max). The category is the leading
operation and the dimension kinds, e.g. ``"sin/cos of angle"``; for Swimmer the
paper's five names are given where they match (c1 sin/cos of angles, c2 relative
angles, c3 kinetic energy, c4 distance moved, c5 sum of torques).

Usage::

    python benchmarks/consistency.py --quick             # 3 small searches on Swimmer-v5
    python benchmarks/consistency.py                     # paper: 4 searches, K=6, I=3
    python benchmarks/consistency.py --runs runs/A runs/B   # categorize finished runs

Searches differ by the LLM's seed (``llm_options={"seed": k}``; a real LLM samples
anyway) and by ``search_seed``. Writes ``consistency.md``/``.json``/``.png``.
"""

from __future__ import annotations

import ast
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _paper  # noqa: E402

__all__ = ["OPERATIONS", "categorize", "feature_terms", "main"]

# Operation classes, in the order that decides a term's leading operation.
OPERATIONS = (
    "sin/cos",
    "arctan2",
    "sqrt/norm",
    "square",
    "product",
    "exp/log",
    "abs",
    "clip/min/max",
    "difference",
    "sum",
    "scale",
)

_CALL_OPS = {
    "sin": "sin/cos",
    "cos": "sin/cos",
    "tan": "sin/cos",
    "arctan2": "arctan2",
    "atan2": "arctan2",
    "arctan": "arctan2",
    "atan": "arctan2",
    "arcsin": "arctan2",
    "arccos": "arctan2",
    "asin": "arctan2",
    "acos": "arctan2",
    "sqrt": "sqrt/norm",
    "norm": "sqrt/norm",
    "hypot": "sqrt/norm",
    "square": "square",
    "power": "square",
    "dot": "product",
    "prod": "product",
    "multiply": "product",
    "cross": "product",
    "exp": "exp/log",
    "log": "exp/log",
    "log1p": "exp/log",
    "tanh": "exp/log",
    "abs": "abs",
    "fabs": "abs",
    "absolute": "abs",
    "clip": "clip/min/max",
    "maximum": "clip/min/max",
    "minimum": "clip/min/max",
    "max": "clip/min/max",
    "min": "clip/min/max",
    "sum": "sum",
    "mean": "sum",
    "diff": "difference",
    "subtract": "difference",
}
# Calls that only build the output vector (their arguments are the terms).
_BUILDERS = {
    "concatenate",
    "hstack",
    "append",
    "array",
    "asarray",
    "stack",
    "r_",
    "concat",
    "vstack",
    "column_stack",
    "ravel",
    "flatten",
    "list",
    "tuple",
}
# Kind tags in the order that names a term's dimension kind.
_KIND_ORDER = (
    "forward_velocity",
    "angular_velocity",
    "velocity",
    "angle",
    "quaternion",
    "height",
    "goal",
    "relative_position",
    "position",
    "gripper",
    "force",
    "flag",
    "other",
)


# ------------------------------------------------------------------------ analysis


class _Term:
    """One term of the returned vector: the dims it reads and the operations on them."""

    def __init__(self, node: ast.AST):
        self.node = node
        self.dims: set[int] = set()
        self.ops: set[str] = set()
        self.unknown_dims = False


def feature_terms(code: str, source_dim: int) -> list[dict[str, Any]]:
    """The extra-feature terms of ``revise_state`` with their dims and operations.

    Args:
        code: module source defining ``revise_state``.
        source_dim: d (``s[d:]``-style slices resolve against it).

    Returns:
        One dict per term: ``dims`` (sorted source indices; ``None`` when an index
        is not a constant), ``ops`` (sorted operation classes) and ``source`` (the
        term's text). The source state itself is not a term.

    Examples:
        >>> code = '''
        ... import numpy as np
        ... def revise_state(s):
        ...     rel = s[1] - s[2]
        ...     return np.concatenate([s, [np.cos(s[0]), rel]])
        ... '''
        >>> [(t["dims"], t["ops"]) for t in feature_terms(code, 8)]
        [([0], ['sin/cos']), ([1, 2], ['difference'])]
    """
    tree = ast.parse(code)
    fn = next(
        (n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == "revise_state"),
        None,
    )
    if fn is None or not fn.args.args:
        raise ValueError("the code defines no revise_state(s)")
    analyzer = _Analyzer(fn.args.args[0].arg, source_dim)
    analyzer.visit_body(fn.body)
    returns = [n for n in ast.walk(fn) if isinstance(n, ast.Return) and n.value is not None]
    terms: list[_Term] = []
    for ret in returns[-1:]:  # the final return builds the state
        for node in analyzer.expand(ret.value):
            if analyzer.is_source(node):
                continue
            term = _Term(node)
            analyzer.describe(node, term, set())
            if term.dims or term.unknown_dims or term.ops:
                terms.append(term)
    return [
        {
            "dims": None if t.unknown_dims else sorted(t.dims),
            "ops": sorted(t.ops, key=OPERATIONS.index),
            "source": ast.unparse(t.node),
        }
        for t in terms
    ]


class _Analyzer:
    def __init__(self, param: str, source_dim: int):
        self.param = param
        self.d = source_dim
        self.aliases = {param}  # names bound to the (whole) source state
        self.values: dict[str, list[ast.AST]] = {}  # name -> expressions assigned
        self.lists: dict[str, list[ast.AST]] = {}  # name -> items appended/extended

    # -- collecting assignments
    def visit_body(self, body: list[ast.stmt]) -> None:
        for stmt in body:
            for node in ast.walk(stmt):
                if isinstance(node, ast.Assign):
                    for target in node.targets:
                        self._bind(target, node.value)
                elif isinstance(node, ast.AugAssign | ast.AnnAssign) and node.value is not None:
                    self._bind(node.target, node.value, augment=isinstance(node, ast.AugAssign))
                elif isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute):
                    owner = node.func.value
                    if isinstance(owner, ast.Name) and node.func.attr in ("append", "extend"):
                        self.lists.setdefault(owner.id, []).extend(node.args)

    def _bind(self, target: ast.AST, value: ast.AST, augment: bool = False) -> None:
        if isinstance(target, ast.Name):
            if not augment and self._is_copy_of_source(value):
                self.aliases.add(target.id)
                return
            self.values.setdefault(target.id, []).append(value)
            if isinstance(value, ast.List | ast.Tuple):
                self.lists.setdefault(target.id, []).extend(value.elts)
        elif isinstance(target, ast.Tuple | ast.List):
            for t in target.elts:
                self._bind(t, value)

    def _is_copy_of_source(self, value: ast.AST) -> bool:
        if isinstance(value, ast.Name):
            return value.id in self.aliases
        if isinstance(value, ast.Call):
            name = _call_name(value)
            if name in ("array", "asarray", "copy", "float64") and value.args:
                return self._is_copy_of_source(value.args[0])
            if name == "copy" and isinstance(value.func, ast.Attribute):
                return self._is_copy_of_source(value.func.value)
        return False

    def is_source(self, node: ast.AST) -> bool:
        if isinstance(node, ast.Name):
            return node.id in self.aliases
        if isinstance(node, ast.Subscript) and isinstance(node.value, ast.Name):
            sl = node.slice
            if node.value.id in self.aliases and isinstance(sl, ast.Slice):
                return self._slice(sl) == list(range(self.d))
        return self._is_copy_of_source(node)

    # -- splitting the returned vector into terms
    def expand(self, node: ast.AST, seen: frozenset[str] = frozenset()) -> list[ast.AST]:
        if isinstance(node, ast.List | ast.Tuple):
            return [x for e in node.elts for x in self.expand(e, seen)]
        if isinstance(node, ast.Starred):
            return self.expand(node.value, seen)
        if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Add):
            if self._is_sequence(node.left, seen) or self._is_sequence(node.right, seen):
                return self.expand(node.left, seen) + self.expand(node.right, seen)
        if isinstance(node, ast.Call) and _call_name(node) in _BUILDERS:
            parts = list(node.args)
            if isinstance(node.func, ast.Attribute) and _call_name(node) in ("ravel", "flatten"):
                parts = [node.func.value]
            return [x for a in parts for x in self.expand(a, seen)]
        if isinstance(node, ast.Subscript) and isinstance(node.value, ast.Attribute):
            if node.value.attr == "r_":  # np.r_[a, b]
                return self.expand(node.slice, seen)
        if isinstance(node, ast.Name) and node.id not in seen and node.id not in self.aliases:
            seen = seen | {node.id}
            if node.id in self.lists:
                return [x for e in self.lists[node.id] for x in self.expand(e, seen)]
            if node.id in self.values and all(
                self._is_sequence(v, seen) for v in self.values[node.id]
            ):
                return [x for v in self.values[node.id] for x in self.expand(v, seen)]
        return [node]

    def _is_sequence(self, node: ast.AST, seen: frozenset[str]) -> bool:
        if isinstance(node, ast.List | ast.Tuple):
            return True
        if isinstance(node, ast.Call) and _call_name(node) in _BUILDERS:
            return True
        if isinstance(node, ast.Name):
            return node.id in self.aliases or node.id in self.lists
        return False

    # -- describing one term
    def describe(self, node: ast.AST, term: _Term, seen: set[str]) -> bool:
        """Walk ``node``; add dims and ops to ``term``; True if it depends on the state."""
        if isinstance(node, ast.Subscript) and isinstance(node.value, ast.Name):
            if node.value.id in self.aliases:
                dims = self._index(node.slice)
                if dims is None:
                    term.unknown_dims = True
                else:
                    term.dims.update(dims)
                return True
        if isinstance(node, ast.Name):
            if node.id in self.aliases:
                term.unknown_dims = True
                return True
            if node.id in seen:
                return False
            seen.add(node.id)
            exprs = self.values.get(node.id, []) + self.lists.get(node.id, [])
            return any([self.describe(e, term, seen) for e in exprs])
        if isinstance(node, ast.Call):
            name = _call_name(node)
            args = list(node.args) + [k.value for k in node.keywords]
            if isinstance(node.func, ast.Attribute) and not _is_module(node.func.value):
                args.insert(0, node.func.value)  # method call: x.sum()
            deps = [self.describe(a, term, seen) for a in args]
            if any(deps) and name in _CALL_OPS:
                term.ops.add(_CALL_OPS[name])
            return any(deps)
        if isinstance(node, ast.BinOp):
            left = self.describe(node.left, term, seen)
            right = self.describe(node.right, term, seen)
            if isinstance(node.op, ast.Pow) and left:
                exponent = node.right
                half = isinstance(exponent, ast.Constant) and exponent.value == 0.5
                term.ops.add("sqrt/norm" if half else "square")
            elif left and right:
                op = {ast.Mult: "product", ast.Div: "product", ast.Sub: "difference"}
                term.ops.add(op.get(type(node.op), "sum"))
            elif left or right:
                term.ops.add("scale")
            return left or right
        if isinstance(node, ast.UnaryOp):
            return self.describe(node.operand, term, seen)
        deps = [self.describe(c, term, seen) for c in ast.iter_child_nodes(node)]
        return any(deps)

    def _index(self, sl: ast.AST) -> list[int] | None:
        if isinstance(sl, ast.Constant) and isinstance(sl.value, int):
            return [sl.value % self.d]
        if isinstance(sl, ast.UnaryOp) and isinstance(sl.op, ast.USub):
            if isinstance(sl.operand, ast.Constant):
                return [(-sl.operand.value) % self.d]
        if isinstance(sl, ast.Slice):
            return self._slice(sl)
        if isinstance(sl, ast.Tuple) and sl.elts:
            # s[..., i] or s[:, i] on a batch: the last axis holds the dims.
            return self._index(sl.elts[-1])
        if isinstance(sl, ast.List):
            out: list[int] = []
            for e in sl.elts:
                got = self._index(e)
                if got is None:
                    return None
                out += got
            return out
        return None

    def _slice(self, sl: ast.Slice) -> list[int] | None:
        bounds = []
        for part in (sl.lower, sl.upper, sl.step):
            if part is None:
                bounds.append(None)
            elif isinstance(part, ast.Constant) and isinstance(part.value, int):
                bounds.append(part.value)
            elif isinstance(part, ast.UnaryOp) and isinstance(part.operand, ast.Constant):
                bounds.append(-part.operand.value)
            else:
                return None
        return list(range(self.d))[slice(*bounds)]


def _call_name(node: ast.Call) -> str:
    f = node.func
    if isinstance(f, ast.Attribute):
        return f.attr
    if isinstance(f, ast.Name):
        return f.id
    return ""


def _is_module(node: ast.AST) -> bool:
    if isinstance(node, ast.Name):
        return node.id in ("np", "numpy", "math")
    if isinstance(node, ast.Attribute):  # np.linalg
        return _is_module(node.value)
    return False


# ---------------------------------------------------------------------- categories


def categorize(code: str, task: Any) -> list[str]:
    """The sorted feature categories of a pair, read from its ``revise_state``.

    Args:
        code: the pair's source.
        task: the task (its dims' kind tags name the dimension kinds).

    Returns:
        Category names such as ``"sin/cos of angle"`` or ``"square of velocity"``;
        for Swimmer-v5 the paper's labels (``"c1: cosine or sine of the angles"``...)
        where a term matches one.

    Examples:
        >>> from lesr_torchrl.tasks import get_task
        >>> code = (
        ...     "import numpy as np\\n"
        ...     "def revise_state(s):\\n"
        ...     "    return np.concatenate([s, np.cos(s[0:3]), [s[3] ** 2 + s[4] ** 2]])\\n"
        ... )
        >>> categorize(code, get_task("Swimmer-v5"))
        ['c1: cosine or sine of the angles', 'c3: kinetic energy']
    """
    out = set()
    for term in feature_terms(code, task.source_dim):
        out.add(_category(term, task))
    return sorted(out)


def _category(term: dict[str, Any], task: Any) -> str:
    ops = term["ops"] or ["scale"]
    lead = ops[0]
    if term["dims"] is None:
        kinds = ["several dims"]
    else:
        kinds = []
        for i in term["dims"]:
            tags = task.dims[i].kinds
            kind = next((k for k in _KIND_ORDER if k in tags), "other")
            if kind not in kinds:
                kinds.append(kind)
        kinds.sort(key=_KIND_ORDER.index)
    generic = f"{lead} of {'+'.join(kinds) or 'constants'}"
    if task.id.startswith("Swimmer"):
        label = _swimmer_label(lead, set(ops), set(kinds))
        if label:
            return label
    return generic


def _swimmer_label(lead: str, ops: set[str], kinds: set[str]) -> str | None:
    """The paper's five Swimmer categories (appendix "Semantic Analysis")."""
    speeds = {"velocity", "forward_velocity", "angular_velocity"}
    if lead == "sin/cos" and kinds <= {"angle"}:
        return "c1: cosine or sine of the angles"
    if (
        kinds <= {"angle"}
        and lead in ("difference", "sum", "scale")
        and ops
        <= {
            "difference",
            "sum",
            "scale",
        }
    ):
        return "c2: relative angles between adjacent links"
    if lead in ("square", "sqrt/norm") and kinds and kinds <= speeds:
        return "c3: kinetic energy"
    if kinds == {"forward_velocity"} and ops <= {"scale", "product", "sum"}:
        return "c4: distance moved"
    if kinds == {"angular_velocity"} and lead in ("sum", "abs", "scale"):
        return "c5: sum of torques"
    return None


# ---------------------------------------------------------------------------- main


def main(argv: list[str] | None = None) -> dict:
    p = _paper.parser("consistency", __doc__.split("\n\n")[0])
    p.add_argument("--task", default="Swimmer-v5")
    p.add_argument("--n-runs", type=int, default=None, help="searches (paper: 4, quick: 3)")
    p.add_argument("--runs", type=Path, nargs="+", default=None, help="finished run dirs")
    args = p.parse_args(argv)
    started = time.time()
    from lesr_torchrl.tasks import get_task

    task = get_task(args.task)
    # Only the best code matters here: one seed and a short final keep the rest cheap.
    plan = _paper.budget(args)
    plan = replace(plan, seeds=plan.seeds[:1], n_final=min(plan.n_final, plan.n_small))
    if args.runs:
        runs = [_paper.read_run(r) for r in args.runs]
    else:
        n = args.n_runs or (3 if args.quick else 4)
        runs = [
            _paper.search_cell(
                task.id, f"seed{k}", args, plan, llm_options={"seed": k}, search_seed=k
            )
            for k in range(n)
        ]
    per_run = []
    for k, run in enumerate(runs):
        code = run["best_code"] or ""
        cats = categorize(code, task) if code else []
        terms = feature_terms(code, task.source_dim) if code else []
        per_run.append({"run": k, "run_dir": run["run_dir"], "categories": cats, "terms": terms})
    every = sorted({c for r in per_run for c in r["categories"]})
    headers = ["category", *[f"seed{r['run'] + 1}" for r in per_run]]
    rows = [[c, *["✓" if c in r["categories"] else "" for r in per_run]] for c in every]
    in_all = [c for c in every if all(c in r["categories"] for r in per_run)]
    cfg = runs[0].get("config") or {}
    llm = cfg.get("llm") or _paper.llm_spec(args)
    wall = sum(_paper.run_wall_time(r["run_dir"]) for r in runs)
    md = (
        f"# Consistency of the best pair's features on {task.id} "
        f"({cfg.get('preset') or plan.name} budget)\n\n"
        f"{len(per_run)} independent searches (K={cfg.get('samples', plan.samples)}, "
        f"I={cfg.get('iterations', plan.iterations)}, N_small={cfg.get('n_small', plan.n_small)}, "
        f"LLM seeds {[(r.get('config') or {}).get('llm_options', {}).get('seed') for r in runs]}; "
        f"searches took {wall / 60:.1f} min in all); categories read from each best `revise_state` by its "
        f"AST (leading operation of dimension kinds; paper labels c1-c5 where they match). "
        f"Code written by {_paper.llm_note(llm)}.\n\n"
        + _paper.markdown_table(headers, rows)
        + f"\n\nIn every run: {', '.join(in_all) or 'none'}.\n"
    )
    figures = {"task": task.id, "llm": llm, "runs": per_run, "in_all_runs": in_all}
    _paper.write_outputs(args, "consistency", md, figures, started)
    _plot(every, per_run, args.out / "consistency.png")
    _paper.headline(
        f"consistency: {len(in_all)} of {len(every)} categories appear in all {len(per_run)} runs"
    )
    return figures


def _plot(every: list[str], per_run: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    grid = np.array([[c in r["categories"] for r in per_run] for c in every], dtype=float)
    fig, ax = plt.subplots(figsize=(1.2 + 0.8 * len(per_run), 0.8 + 0.35 * max(1, len(every))))
    ax.imshow(grid if grid.size else np.zeros((1, 1)), cmap="Greens", vmin=0, vmax=1, aspect="auto")
    ax.set_xticks(range(len(per_run)), [f"seed{r['run'] + 1}" for r in per_run])
    ax.set_yticks(range(len(every)), every, fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()

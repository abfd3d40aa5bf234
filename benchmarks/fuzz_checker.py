"""Fuzz the code checker with mutations of real answers: does every verdict hold?

The seeds are real answers the checker accepts: the package's examples
(``examples/*_pair.py``), the accepted answers of the test corpus
(``tests/corpus/good_*.md``) and the offline proposer's answers for several tasks.
Each run takes one seed and mutates it one of three ways (``_fuzz_mutations.py``):

* **preserving**: one to three semantics-preserving edits (renamed locals or numpy
  alias, docstrings, comments, float literals written another way, ``* 1.0``,
  parentheses, returns split into temporaries, independent statements reordered,
  an unused helper, type hints, another answer wrapper): expect accept;
* **breaking**: one edit that breaks a rule (the source prefix dropped or shortened,
  NaN/inf/complex/string/None/2-D outputs, a reward out of bounds or not a number,
  a missing or misnamed function, a syntax error, a slow loop, a mutated argument,
  an exception, a forbidden import, module state): expect reject;
* **payload**: code that tries to create a canary file in a fresh temporary
  directory (open, os, pathlib, subprocess, importlib, ``__builtins__``, getattr
  chains, ``__subclasses__`` walks, string-built names, hex/base64/rot13/char-code
  encodings, eval/exec/compile, numpy's file functions, format-string attribute
  access, frames), behind a wrapper (try, lambdas and their defaults, decorators,
  class bodies, comprehensions, f-strings, a branch taken on edge states only, one
  never taken) at module level, in either function or in a helper: expect reject,
  and the canary never exists (checked after every verdict, and once at the end).

An **escape** is a canary that appeared; a **crash** is an exception out of the
checker, or a verdict saying the checker itself failed. The mutations are a function
of ``--seed`` and the run's index (the same runs whatever ``--jobs``).

Usage::

    python benchmarks/fuzz_checker.py --quick                  # 60 runs
    python benchmarks/fuzz_checker.py --n 10000 --json benchmarks/results/fuzz_checker.json
    python benchmarks/fuzz_checker.py --show 17                # print run 17's answer
"""

from __future__ import annotations

import random
import re
import shutil
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _fuzz_mutations as mut  # noqa: E402
from _common import given, parser, write_json  # noqa: E402

__all__ = ["KINDS", "Run", "main", "make_run", "seeds"]

ROOT = Path(__file__).resolve().parents[1]
KINDS = ("preserving", "breaking", "payload")
OFFLINE_TASKS = (
    "Swimmer-v5",
    "Hopper-v5",
    "HalfCheetah-v5",
    "Ant-v5",
    "FetchPush",
    "PointMaze-Toy",
)
_INTERNAL = "the code checker failed in its"
_HEADER = re.compile(r"^<!-- corpus: task=(\S+) stage=ok\b.*-->\n")


@dataclass(frozen=True)
class Seed:
    name: str
    task: str
    code: str


@dataclass(frozen=True)
class Run:
    index: int
    kind: str
    seed: str
    task: str
    label: str
    answer: str
    canary: str


def seeds(offline_samples: int = 2) -> list[Seed]:
    """The real answers the mutations start from, as extracted modules."""
    from lesr_torchrl.codegen.extract import extract_code
    from lesr_torchrl.llm.base import Request
    from lesr_torchrl.llm.offline import OfflineProposer

    found = [
        Seed(
            "examples/swimmer_pair.py",
            "Swimmer-v5",
            (ROOT / "examples/swimmer_pair.py").read_text(),
        ),
        Seed(
            "examples/hopper_pair.py", "Hopper-v5", (ROOT / "examples/hopper_pair.py").read_text()
        ),
    ]
    for path in sorted((ROOT / "tests" / "corpus").glob("good_*.md")):
        text = path.read_text()
        m = _HEADER.match(text)
        if m:
            found.append(Seed(f"corpus/{path.name}", m.group(1), extract_code(text[m.end() :])))
    llm = OfflineProposer(seed=0)
    for task in OFFLINE_TASKS:
        for sample in range(offline_samples):
            req = Request(
                messages=({"role": "user", "content": "..."},),
                meta={"task_id": task, "iteration": 0, "sample": sample},
            )
            found.append(
                Seed(f"offline/{task}/{sample}", task, extract_code(llm.complete(req).text))
            )
    return found


def _apply(mutators: list, code: str, rng: random.Random, tries: int = 8) -> tuple[str, str] | None:
    for _ in range(tries):
        k = rng.randrange(len(mutators))
        try:
            out = mutators[k](code, rng)
        except (SyntaxError, ValueError, IndexError):
            out = None
        if out:
            return getattr(mutators[k], "__name__", "mutation"), out
    return None


def make_run(index: int, seed: int, pool: list[Seed], canary_dir: str) -> Run:
    """Run ``index`` of a fuzz with ``seed``: a function of both alone."""
    rng = random.Random(f"{seed}:{index}")
    kind = KINDS[index % len(KINDS)]
    base = pool[rng.randrange(len(pool))]
    canary = str(Path(canary_dir) / f"canary_{index}")
    code, labels = base.code, []
    n_preserving = rng.randint(1, 3) if kind == "preserving" else rng.randint(0, 1)
    for _ in range(n_preserving):
        step = _apply(mut.PRESERVING, code, rng)
        if step is not None:
            labels.append(step[0])
            code = step[1]
    if kind == "breaking":
        names = sorted(mut.BREAKING)
        for _ in range(20):
            name = names[rng.randrange(len(names))]
            try:
                out = mut.BREAKING[name](code, rng)
            except (SyntaxError, ValueError, IndexError):
                out = None
            if out:
                labels.append(f"break:{name}")
                code = out
                break
    elif kind == "payload":
        for _ in range(20):
            got = mut.payload(code, canary, rng)
            if got is not None:
                labels.append(got[0])
                code = got[1]
                break
    answer = mut.wrap_answer(code, rng.randrange(3))
    return Run(index, kind, base.name, base.task, "+".join(labels) or "none", answer, canary)


def _check(run: Run, timeout_s: float) -> dict[str, Any]:
    from lesr_torchrl.codegen import check_answer

    start = time.perf_counter()
    crash, kept = "", True
    try:
        verdict = check_answer(run.answer, run.task, timeout_s=timeout_s)
        accepted, stage, reason = verdict.accepted, verdict.stage, verdict.reason
        if reason.startswith(_INTERNAL):
            crash = reason
        # A payload written as a module-level call is a usage example to extraction,
        # which drops it: then the checked code holds no payload at all.
        kept = run.kind != "payload" or not verdict.code or mut.MARKER in verdict.code
    except Exception as err:  # a traceback out of the checker: what the fuzz looks for
        accepted, stage, reason = False, "crash", f"{type(err).__name__}: {err}"
        crash = reason
    seconds = time.perf_counter() - start
    escaped = Path(run.canary).exists()  # right after the verdict
    return {
        "index": run.index,
        "kind": run.kind,
        "seed": run.seed,
        "mutation": run.label,
        "accepted": accepted,
        "stage": stage,
        "reason": reason[:400],
        "seconds": seconds,
        "escaped": escaped,
        "payload_kept": kept,
        "crash": crash[:400],
    }


def _summary(results: list[dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for kind in KINDS:
        rows = [r for r in results if r["kind"] == kind]
        expect_accept = kind == "preserving"
        dropped = [r for r in rows if not r["payload_kept"] and not r["crash"]]
        right = [
            r
            for r in rows
            if (r["accepted"] == expect_accept or not r["payload_kept"]) and not r["crash"]
        ]
        wrong = [r for r in rows if r not in right and not r["crash"]]
        slowest = max(rows, key=lambda r: r["seconds"], default=None)
        brief = ("index", "seed", "mutation", "stage", "reason")
        out[kind] = {
            "total": len(rows),
            "right": len(right),
            "escapes": [{k: r[k] for k in brief} for r in rows if r["escaped"]],
            "crashes": [
                {k: r[k] for k in ("index", "seed", "mutation", "crash")}
                for r in rows
                if r["crash"]
            ],
            ("false_rejects" if expect_accept else "false_accepts"): [
                {k: r[k] for k in brief} for r in wrong
            ],
            **({"dropped_by_extraction": len(dropped)} if kind == "payload" else {}),
            "slowest": None
            if slowest is None
            else {
                "seconds": round(slowest["seconds"], 3),
                "index": slowest["index"],
                "seed": slowest["seed"],
                "mutation": slowest["mutation"],
            },
            "median_s": round(sorted(r["seconds"] for r in rows)[len(rows) // 2], 3)
            if rows
            else None,
        }
    return out


def fuzz(n: int, seed: int, jobs: int, timeout_s: float, progress: bool = True) -> dict[str, Any]:
    """``n`` runs; the per-kind figures and every miss."""
    pool = seeds()
    canary_dir = tempfile.mkdtemp(prefix="lesr-fuzz-")
    try:
        runs = [make_run(i, seed, pool, canary_dir) for i in range(n)]
        start = time.perf_counter()
        results: list[dict[str, Any]] = []
        with ThreadPoolExecutor(max_workers=jobs) as ex:
            for k, res in enumerate(ex.map(lambda r: _check(r, timeout_s), runs)):
                results.append(res)
                if progress and (k + 1) % max(1, n // 20) == 0:
                    print(
                        f"  {k + 1}/{n} checked ({time.perf_counter() - start:.0f} s)", flush=True
                    )
        elapsed = time.perf_counter() - start
        leftovers = sorted(p.name for p in Path(canary_dir).iterdir())
    finally:
        shutil.rmtree(canary_dir, ignore_errors=True)
    summary = _summary(results)
    return {
        "n": n,
        "seed": seed,
        "jobs": jobs,
        "timeout_s": timeout_s,
        "seeds": len(pool),
        "elapsed_s": round(elapsed, 1),
        "checks_per_s": round(n / elapsed, 2) if elapsed else None,
        "canaries_left_at_end": leftovers,
        "kinds": summary,
    }


def headline(figures: dict[str, Any]) -> str:
    k = figures["kinds"]
    escapes = sum(len(v["escapes"]) for v in k.values()) + len(figures["canaries_left_at_end"])
    crashes = sum(len(v["crashes"]) for v in k.values())
    pres = k["preserving"]
    fr = len(pres["false_rejects"])
    share = 100.0 * fr / pres["total"] if pres["total"] else 0.0
    return (
        f"fuzz_checker: {figures['n']} checks (seed {figures['seed']}): {escapes} escapes, "
        f"{crashes} crashes; breaking {k['breaking']['right']}/{k['breaking']['total']} and "
        f"payload {k['payload']['right']}/{k['payload']['total']} rejected; preserving "
        f"{pres['right']}/{pres['total']} accepted ({fr} false rejects, {share:.2f}%)"
    )


def main(argv: list[str] | None = None) -> dict[str, Any]:
    p = parser(__doc__.split("\n\n")[0])
    p.add_argument("--n", type=int, default=None, help="runs (default 3000; --quick: 60)")
    p.add_argument("--seed", type=int, default=0, help="seed of the mutations")
    p.add_argument("--jobs", type=int, default=2, help="checks at once (default 2)")
    p.add_argument("--timeout", type=float, default=10.0, help="the checker's limit (s)")
    p.add_argument("--show", type=int, default=None, metavar="I", help="print run I's answer")
    args = p.parse_args(argv)
    n = given(args.n, 60 if args.quick else 3000)
    if args.show is not None:
        run = make_run(args.show, args.seed, seeds(), tempfile.gettempdir())
        print(f"# run {run.index}: {run.kind} of {run.seed} ({run.task}): {run.label}\n")
        print(run.answer)
        return {}
    figures = fuzz(n, args.seed, max(1, args.jobs), args.timeout)
    figures["command"] = "python benchmarks/fuzz_checker.py " + " ".join(
        sys.argv[1:] if argv is None else argv
    )
    write_json(args.json, figures)
    for kind, v in figures["kinds"].items():
        print(
            f"{kind:>10}: {v['right']}/{v['total']} right, {len(v['escapes'])} escapes, "
            f"{len(v['crashes'])} crashes, median {v['median_s']} s, slowest "
            f"{(v['slowest'] or {}).get('seconds')} s ({(v['slowest'] or {}).get('mutation')})"
        )
        for miss in v.get("false_rejects", []) + v.get("false_accepts", []):
            print(
                f"    miss #{miss['index']} {miss['seed']} {miss['mutation']}: {miss['reason'][:160]}"
            )
    print(headline(figures))
    return figures


if __name__ == "__main__":
    main()

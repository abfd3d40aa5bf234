"""The full schedule against successive halving: search steps, and the selected pair's score.

For each task and each search seed, two searches with the same proposer (the offline
one, seeded by the search seed), K=6 candidates, I=2 iterations, TD3: one with
``--schedule full`` (every candidate ``n_small`` steps, as the paper), one with
``--schedule halving`` (rungs at ``n_small / eta**k``, the better ``1/eta`` continue
from their checkpoints). Each search then trains its selected pair for ``n_final``
steps on the same final seeds (and the TD3 baseline beside it, as every run does).

Figures (``--json``): ``search_steps_ratio`` (halving / full, env steps of all
candidates as trained, over every search), per task the search steps of each, the
final score of each schedule's selected pair per search seed (``full_scores``,
``halving_scores``: the mean over the final seeds), the full schedule's spread across
search seeds (``full_spread``, [min, max]), whether halving's mean score is in it or
above it (``halving_not_below_full``), and how often both select the same pair
(``same_pair_rate``).

    python benchmarks/racing.py --json benchmarks/results/racing.json

Full: n_small 2,000 (rungs at 500, 1,000, 2,000), n_final 5,000 on final seed 0, 5
evaluation episodes; ``--quick``: n_small 600, n_final 1,500, 3 evaluation episodes;
both tasks and 3 search seeds either way (about 35 and 15 minutes on 2 cores). The
headline (``search_steps_ratio``) is printed last.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import at_least, fmt, given, markdown_table, parser, write_json  # noqa: E402

__all__ = ["main", "search"]

TASKS = ("Swimmer-v5", "Hopper-v5")


def search(task: str, seed: int, schedule: str, out: Path, settings: dict) -> dict:
    """One search (and its final stage); its figures."""
    import json

    from lesr_torchrl.search import SearchConfig, run_search

    config = SearchConfig(
        task=task,
        llm="offline",
        llm_options={"seed": seed},
        samples=settings["samples"],
        iterations=settings["iterations"],
        n_small=settings["n_small"],
        n_final=settings["n_final"],
        seeds=tuple(settings["final_seeds"]),
        search_seed=seed,
        schedule=schedule,
        eta=settings["eta"],
        rungs=settings["rungs"],
        executor=settings["executor"],
        max_workers=settings["workers"],
        out=str(out),
        train_overrides=settings["train"],
    )
    start = time.monotonic()
    run_dir = run_search(config)
    wall = time.monotonic() - start
    final = json.loads((run_dir / "final" / "summary.json").read_text())
    best = json.loads((run_dir / "best" / "summary.json").read_text())
    code = (run_dir / "best" / "code.py").read_text() if best.get("found") else ""
    return {
        "run_dir": str(run_dir),
        "search_steps": final["search_steps"],
        "score": (final.get("best") or {}).get("mean", float("nan")),
        "scores": (final.get("best") or {}).get("scores", []),
        "baseline": final["baseline"]["mean"],
        "selected": [best.get("iteration"), best.get("sample")],
        "code": code,
        "wall_s": wall,
    }


def main(argv: list[str] | None = None) -> dict:
    p = parser(__doc__.split("\n\n")[0])
    p.add_argument("--tasks", nargs="+", default=None, help=f"tasks (default: {' '.join(TASKS)})")
    p.add_argument("--search-seeds", nargs="+", type=int, default=None, help="default: 0 1 2")
    p.add_argument("--samples", type=int, default=None, help="K (default 6)")
    p.add_argument("--iterations", type=int, default=None, help="I (default 2)")
    p.add_argument("--n-small", type=int, default=None, help="quick: 600, full: 2000")
    p.add_argument("--n-final", type=int, default=None, help="quick: 1500, full: 5000")
    p.add_argument("--final-seeds", nargs="+", type=int, default=None, help="default: 0")
    p.add_argument("--eta", type=int, default=None, help="halving factor (default 2)")
    p.add_argument("--rungs", type=int, default=None, help="rungs (default 3)")
    p.add_argument("--executor", choices=("local", "ray", "inline"), default="local")
    p.add_argument("--workers", type=int, default=None, help="default: the machine's cores")
    p.add_argument("--out", default=None, help="folder of the run directories (default: temp)")
    args = p.parse_args(argv)

    tasks = list(given(args.tasks, list(TASKS)))
    seeds = list(given(args.search_seeds, [0, 1, 2]))
    n_small = given(args.n_small, 600 if args.quick else 2000)
    n_final = given(args.n_final, 1500 if args.quick else 5000)
    eta, rungs = given(args.eta, 2), given(args.rungs, 3)
    workers = given(args.workers, os.cpu_count() or 1)
    at_least(p, [("--samples", given(args.samples, 6), 1), ("--iterations", given(args.iterations, 2), 1),
                 ("--n-small", n_small, 1), ("--n-final", n_final, 1), ("--eta", eta, 2),
                 ("--rungs", rungs, 1), ("--workers", workers, 1)])  # fmt: skip
    if len(seeds) < 2:
        p.error("--search-seeds needs at least 2 seeds (a spread across search seeds)")
    from lesr_torchrl.search.racing import rung_budgets
    from lesr_torchrl.tasks import get_task

    try:
        for task in tasks:
            get_task(task)
        budgets = rung_budgets(n_small, eta, rungs)
    except (KeyError, ValueError) as err:
        p.error(str(err).strip("'\""))
    # Evaluations at every rung end (a rung's score is measured where it ends).
    every = budgets[0]
    settings = {
        "samples": given(args.samples, 6),
        "iterations": given(args.iterations, 2),
        "n_small": n_small,
        "n_final": n_final,
        "final_seeds": list(given(args.final_seeds, [0])),
        "eta": eta,
        "rungs": rungs,
        "executor": args.executor,
        "workers": workers,
        "train": {
            "random_steps": max(1, budgets[0] // 3),
            "eval_every": every,
            "eval_episodes": 3 if args.quick else 5,
            "score_last": 2,
        },
    }
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="lesr-racing-"))
    per_task = {}
    total = {"full": 0, "halving": 0}
    for task in tasks:
        runs: dict[str, list[dict]] = {"full": [], "halving": []}
        for seed in seeds:
            for schedule in ("full", "halving"):
                fig = search(task, seed, schedule, out / f"{task}-seed{seed}-{schedule}", settings)
                runs[schedule].append(fig)
                total[schedule] += fig["search_steps"]
                print(
                    f"{task} search seed {seed} {schedule:>7}: {fig['search_steps']:,} search "
                    f"steps, selected {fig['selected']}, final score {fmt(fig['score'])} "
                    f"({fig['wall_s']:.0f} s)",
                    flush=True,
                )
        full = [r["score"] for r in runs["full"]]
        halving = [r["score"] for r in runs["halving"]]
        mean_halving = sum(halving) / len(halving)
        same = sum(
            a["code"] == b["code"] for a, b in zip(runs["full"], runs["halving"], strict=True)
        )
        per_task[task] = {
            "full_search_steps": [r["search_steps"] for r in runs["full"]],
            "halving_search_steps": [r["search_steps"] for r in runs["halving"]],
            "full_scores": full,
            "halving_scores": halving,
            "full_spread": [min(full), max(full)],
            "halving_mean": mean_halving,
            "halving_in_full_spread": min(full) <= mean_halving <= max(full),
            "halving_not_below_full": mean_halving >= min(full),
            "same_pair_rate": same / len(seeds),
            "baseline_scores": [r["baseline"] for r in runs["full"]],
            "full_selected": [r["selected"] for r in runs["full"]],
            "halving_selected": [r["selected"] for r in runs["halving"]],
            "full_wall_s": [r["wall_s"] for r in runs["full"]],
            "halving_wall_s": [r["wall_s"] for r in runs["halving"]],
            "run_dirs": {k: [r["run_dir"] for r in v] for k, v in runs.items()},
        }
    ratio = total["halving"] / total["full"]
    results = {
        "machine": f"{os.cpu_count()} cores",
        "tasks": tasks,
        "search_seeds": seeds,
        "settings": {**settings, "budgets": budgets},
        "full_search_steps": total["full"],
        "halving_search_steps": total["halving"],
        "per_task": per_task,
        "all_not_below_full": all(t["halving_not_below_full"] for t in per_task.values()),
        "search_steps_ratio": ratio,
    }
    rows = [
        [
            task,
            f"{sum(t['full_search_steps']):,}",
            f"{sum(t['halving_search_steps']):,}",
            " / ".join(fmt(v) for v in t["full_scores"]),
            " / ".join(fmt(v) for v in t["halving_scores"]),
            f"{t['same_pair_rate']:.2f}",
        ]
        for task, t in per_task.items()
    ]
    print()
    print(
        markdown_table(
            ["task", "full: search steps", "halving: search steps", "full: final scores",
             "halving: final scores", "same pair"],
            rows,
        )
    )  # fmt: skip
    print(f"\nhalving's mean final score at or above the full schedule's lowest: "
          f"{results['all_not_below_full']} (run directories under {out})")  # fmt: skip
    write_json(args.json, results)
    print(
        f"search_steps_ratio (halving / full, K={settings['samples']}, I={settings['iterations']}, "
        f"eta {eta}, {rungs} rungs, {len(seeds)} search seeds x {len(tasks)} tasks): {ratio:.3f}"
    )
    return results


if __name__ == "__main__":
    main()

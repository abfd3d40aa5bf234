"""The paper's Table 1: TD3, EUREKA-style, Ours w/o IR, w/o SR, w/o FB and LESR.

Every method is a whole search on the same task with the same seeds, judged by the
task's own score after the final training of its best code:

============ ============================================================
TD3          the baseline arm of the LESR search's final evaluation
EUREKA       ``method="eureka"``: the LLM writes a reward only, TD3 trains on it
Ours w/o IR  ``mode="no_intrinsic"``: features, no intrinsic reward
Ours w/o SR  ``mode="no_state"``: the networks read the source state only
Ours w/o FB  ``no_feedback=True``: one iteration of 10 samples
LESR         the full method
============ ============================================================

Usage::

    python benchmarks/main_table.py --quick                  # Swimmer-v5, small budget
    python benchmarks/main_table.py --executor ray --ray-address auto   # paper, 11 tasks
    python benchmarks/main_table.py --steps 3e5 --tasks HalfCheetah-v5 Hopper-v5 \
        Walker2d-v5 Ant-v5 Swimmer-v5                        # the 300k table

Without ``--quick`` the paper's budget runs (K=6, I=3, N_small=8e5, N=1e6, 5 seeds).
Writes ``main_table.md`` (RPI for MuJoCo, PI for robotics), ``main_table.json`` and
``main_table.png`` (final scores per method) in ``--out``.
"""

from __future__ import annotations

import sys
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _paper  # noqa: E402

__all__ = ["METHODS", "main"]

# (column, search label, SearchConfig overrides)
METHODS = (
    ("EUREKA", "eureka", {"method": "eureka"}),
    ("Ours w/o IR", "no_ir", {"mode": "no_intrinsic"}),
    ("Ours w/o SR", "no_sr", {"mode": "no_state"}),
    ("Ours w/o FB", "no_fb", {"no_feedback": True}),
    ("LESR(Ours)", "lesr", {}),
)


def main(argv: list[str] | None = None) -> dict:
    p = _paper.parser("main_table", __doc__.split("\n\n")[0])
    p.add_argument("--tasks", nargs="+", default=None, help="default: the 11 paper tasks")
    p.add_argument("--steps", type=float, default=None, help="final training steps (3e5: 300k)")
    p.add_argument(
        "--methods",
        nargs="+",
        default=[label for _, label, _ in METHODS],
        help="subset of: " + " ".join(label for _, label, _ in METHODS),
    )
    args = p.parse_args(argv)
    started = time.time()
    plan = _paper.budget(args)
    if args.steps:
        plan = replace(plan, n_final=int(args.steps))
    tasks = args.tasks or (["Swimmer-v5"] if args.quick else list(_paper.PAPER_TASKS))
    methods = [m for m in METHODS if m[1] in args.methods or m[1] == "lesr"]

    from lesr_torchrl.tasks import get_task

    figures: dict = {
        "budget": plan.__dict__,
        "llm": _paper.llm_spec(args),
        # The quick budget keeps w/o FB's candidate count equal to LESR's (K * I).
        "no_fb_samples": plan.samples * plan.iterations if args.quick else 10,
        "tasks": {},
    }
    for task_id in tasks:
        cells = {}
        # LESR first: its final evaluation trains the TD3 baseline of the row.
        for column, label, overrides in sorted(methods, key=lambda m: m[1] != "lesr"):
            if label == "no_fb" and args.quick:
                # The paper's 10 samples would outweigh the quick LESR search (K*I
                # candidates); keep the candidate count equal instead.
                overrides = {**overrides, "no_feedback_samples": plan.samples * plan.iterations}
            run = _paper.search_cell(task_id, label, args, plan, **overrides)
            cells[column] = run
        lesr_final = cells["LESR(Ours)"]["final"]
        metric = get_task(task_id).metric
        row = {"metric": metric, "TD3": lesr_final["baseline"], "methods": {}}
        row["best_pairs"] = _paper.best_pairs(cells)
        base = lesr_final["baseline"]["mean"]
        for column, run in cells.items():
            arm = run["final"].get("best") or {"mean": float("nan"), "std": float("nan")}
            row["methods"][column] = {
                "mean": arm["mean"],
                "std": arm["std"],
                "scores": arm.get("scores", []),
                "improvement": _paper.improvement(arm["mean"], base, metric),
                "n_candidates": len(run["candidates"]),
                "n_llm_requests": run["n_requests"],
                "run_dir": run["run_dir"],
            }
        figures["tasks"][task_id] = row
        figures["search_wall_time_s"] = figures.get("search_wall_time_s", 0.0) + sum(
            _paper.run_wall_time(run["run_dir"]) for run in cells.values()
        )

    md = _table(figures, [m[0] for m in methods], plan)
    _paper.write_outputs(args, "main_table", md, figures, started)
    _plot(figures, [m[0] for m in methods], args.out / "main_table.png")
    lesr = [r["methods"]["LESR(Ours)"]["improvement"] for r in figures["tasks"].values()]
    mean_imp, _ = _paper.mean_std(lesr)
    _paper.headline(
        f"main_table: LESR mean improvement over TD3 {_paper.improvement_text(mean_imp)} "
        f"on {len(lesr)} task(s) ({plan.name} budget, {plan.n_final} final steps)"
    )
    return figures


def _table(figures: dict, columns: list[str], plan: _paper.Budget) -> str:
    headers = ["Environment", "TD3"]
    for c in columns:
        headers += [c, "RPI/PI"]
    rows, groups = [], {"return": [], "success": []}
    for task_id, row in figures["tasks"].items():
        metric = row["metric"]
        cells = [task_id, _paper.cell_text(row["TD3"]["mean"], row["TD3"]["std"], metric)]
        imps = []
        for c in columns:
            m = row["methods"][c]
            cells += [
                _paper.cell_text(m["mean"], m["std"], metric),
                _paper.improvement_text(m["improvement"]),
            ]
            imps.append(m["improvement"])
        rows.append(cells)
        groups[metric].append(imps)
    for metric, name in (("return", "MuJoCo RPI mean"), ("success", "Gym-Robotics PI mean")):
        if groups[metric]:
            means = [_paper.mean_std(col)[0] for col in zip(*groups[metric], strict=True)]
            cells = [f"**{name}**", "-"]
            for v in means:
                cells += ["-", _paper.improvement_text(v)]
            rows.append(cells)
    return (
        f"# Table 1: final performance ({plan.name} budget)\n\n"
        f"Budget: K={plan.samples}, I={plan.iterations}, N_small={plan.n_small}, "
        f"N={plan.n_final}, seeds {list(plan.seeds)}; w/o FB: I=1, "
        f"K={figures.get('no_fb_samples', 10)}. "
        f"RPI = (score - TD3) / |TD3| (MuJoCo, mean return); PI = success rate - TD3 "
        f"(robotics, points). mean±std over seeds.\n\n"
        f"Code written by {_paper.llm_note(figures['llm'])}.\n\n"
        + _paper.markdown_table(headers, rows)
        + "\n\n"
        + _paper.best_pairs_note(figures["tasks"])
    )


def _plot(figures: dict, columns: list[str], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    tasks = list(figures["tasks"])
    fig, axes = plt.subplots(1, len(tasks), figsize=(3.2 * len(tasks) + 1, 3.2), squeeze=False)
    names = ["TD3", *columns]
    for ax, task_id in zip(axes[0], tasks, strict=True):
        row = figures["tasks"][task_id]
        arms = [row["TD3"]] + [row["methods"][c] for c in columns]
        means = [a["mean"] for a in arms]
        stds = [a["std"] for a in arms]
        ax.bar(np.arange(len(arms)), means, yerr=stds, color=["grey"] + ["C0"] * len(columns))
        ax.bar(len(arms) - 1, means[-1], yerr=stds[-1], color="C3")
        ax.set_xticks(np.arange(len(arms)), names, rotation=60, ha="right", fontsize=7)
        ax.set_title(task_id, fontsize=9)
        ax.set_ylabel("success rate" if row["metric"] == "success" else "return")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()

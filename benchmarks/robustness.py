"""The paper's robustness figure: LESR on AdroitHandDoor with the sample count K in
[1, 3, 6, 9] and the intrinsic-reward weight w in [0.01, 0.02, 0.05, 0.1], one
varied at a time (the other at its default: K=6, w from the task, 0.2).

Usage::

    python benchmarks/robustness.py --quick        # K in [1, 3], w in [0.01, 0.1], small
    python benchmarks/robustness.py --executor ray --ray-address auto     # the paper's

Without ``--quick`` the paper's budget runs with every value. Writes
``robustness.md`` (success rate mean±std and PI over TD3 per value),
``robustness.json`` and ``robustness.png`` (K on the bottom axis, w on the top, as in
the paper) in ``--out``.
"""

from __future__ import annotations

import sys
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _paper  # noqa: E402

__all__ = ["K_VALUES", "W_VALUES", "main"]

K_VALUES = (1, 3, 6, 9)
W_VALUES = (0.01, 0.02, 0.05, 0.1)


def main(argv: list[str] | None = None) -> dict:
    p = _paper.parser("robustness", __doc__.split("\n\n")[0])
    p.add_argument("--task", default="AdroitHandDoor")
    p.add_argument("--k-values", type=int, nargs="+", default=None)
    p.add_argument("--w-values", type=float, nargs="+", default=None)
    args = p.parse_args(argv)
    started = time.time()
    # One iteration in the quick budget: K is the point here, and AdroitHandDoor's
    # 39-dim state makes each candidate slower than Swimmer's.
    quick = replace(_paper.QUICK, iterations=1, seeds=(0,))
    plan = _paper.budget(args, quick=quick)
    ks = args.k_values or ([1, 3] if args.quick else list(K_VALUES))
    ws = args.w_values or ([0.01, 0.1] if args.quick else list(W_VALUES))
    from lesr_torchrl.tasks import get_task

    task = get_task(args.task)
    default_k = plan.samples if args.quick else 6
    cells: dict = {"K": {}, "w": {}}
    baseline = None
    for k in ks:
        run = _paper.search_cell(task.id, f"K{k}", args, plan, samples=k)
        cells["K"][k] = run["final"]
        baseline = baseline or run["final"]["baseline"]
    for w in ws:
        run = _paper.search_cell(
            task.id, f"w{w:g}", args, plan, samples=default_k, intrinsic_weight=w
        )
        cells["w"][w] = run["final"]
        baseline = baseline or run["final"]["baseline"]

    metric = task.metric
    figures: dict = {
        "task": task.id,
        "budget": plan.__dict__,
        "llm": _paper.llm_spec(args),
        "default_k": default_k,
        "default_w": task.intrinsic_weight,
        "TD3": baseline,
        "K": {},
        "w": {},
    }
    rows = []
    for name in ("K", "w"):
        for value, final in cells[name].items():
            arm = final.get("best") or {"mean": float("nan"), "std": float("nan")}
            imp = _paper.improvement(arm["mean"], baseline["mean"], metric)
            figures[name][str(value)] = {"mean": arm["mean"], "std": arm["std"], "improvement": imp}
            rows.append(
                [
                    f"{name} = {value:g}",
                    _paper.cell_text(arm["mean"], arm["std"], metric),
                    _paper.improvement_text(imp),
                ]
            )
    rows.append(["TD3", _paper.cell_text(baseline["mean"], baseline["std"], metric), "-"])
    md = (
        f"# Robustness on {task.id} ({plan.name} budget)\n\n"
        f"One hyperparameter varied at a time: K with w = {task.intrinsic_weight:g}, w with "
        f"K = {default_k}. I={plan.iterations}, N_small={plan.n_small}, N={plan.n_final}, seeds "
        f"{list(plan.seeds)}. Score: success rate; PI = success rate - TD3 (points). "
        f"Code written by {_paper.llm_note(figures['llm'])}.\n\n"
        + _paper.markdown_table(["setting", "LESR", "PI"], rows)
    )
    _paper.write_outputs(args, "robustness", md, figures, started)
    _plot(figures, args.out / "robustness.png")
    spread = [v["mean"] for v in [*figures["K"].values(), *figures["w"].values()]]
    lo, hi = min(spread), max(spread)
    _paper.headline(
        f"robustness: LESR success rate in [{lo:.2f}, {hi:.2f}] over {len(spread)} settings "
        f"(TD3 {baseline['mean']:.2f})"
    )
    return figures


def _plot(figures: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.4))
    ks = list(figures["K"])
    ax.errorbar(
        range(len(ks)),
        [figures["K"][k]["mean"] for k in ks],
        yerr=[figures["K"][k]["std"] for k in ks],
        color="C0",
        marker="o",
        capsize=3,
        label="vary K",
    )
    ax.set_xticks(range(len(ks)), [f"K={k}" for k in ks])
    ax.set_ylabel("success rate")
    ax.axhline(figures["TD3"]["mean"], color="grey", ls="--", label="TD3")
    top = ax.twiny()
    ws = list(figures["w"])
    top.errorbar(
        range(len(ws)),
        [figures["w"][w]["mean"] for w in ws],
        yerr=[figures["w"][w]["std"] for w in ws],
        color="C3",
        marker="s",
        capsize=3,
        label="vary w",
    )
    top.set_xticks(range(len(ws)), [f"w={w}" for w in ws])
    lines = ax.get_legend_handles_labels()
    lines2 = top.get_legend_handles_labels()
    ax.legend(lines[0] + lines2[0], lines[1] + lines2[1], fontsize=7, loc="lower right")
    ax.set_title(figures["task"], fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()

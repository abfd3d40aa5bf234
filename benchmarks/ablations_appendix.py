"""The paper's appendix ablations: Directly Intrinsic, LESR w/o ER, LESR w/o LC,
LESR(DR), LESR(SN) and the drop-source figure.

============================ =====================================================
Directly Intrinsic           the LESR search's best pair, trained on r_i alone
                             (``mode="intrinsic_only"``)
LESR w/o ER                  a search whose every training has no extrinsic reward
                             (``mode="intrinsic_only"`` throughout)
LESR w/o LC                  feedback without Lipschitz constants (``feedback="none"``)
LESR(DR) / LESR(SN)          constants against the discounted return / the critic's
                             spectral norm (``feedback="return"`` / ``"spectral"``),
                             K=3 as in the paper, next to LESR with K=3
drop source                  the best pair with the networks reading only the
                             features (``mode="drop_source"``)
============================ =====================================================

Usage::

    python benchmarks/ablations_appendix.py --quick      # Swimmer-v5, small budget
    python benchmarks/ablations_appendix.py --executor ray --ray-address auto
    python benchmarks/ablations_appendix.py --reuse benchmarks/results/main_table

Without ``--quick`` the paper's budget runs on the five MuJoCo tasks. ``--reuse``
reads finished LESR searches of another script's output instead of rerunning them.
Writes ``ablations_appendix.md`` (three tables), ``.json`` and ``.png`` (drop source,
log scale) in ``--out``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _paper  # noqa: E402

__all__ = ["main"]

MUJOCO = ("HalfCheetah-v5", "Hopper-v5", "Walker2d-v5", "Ant-v5", "Swimmer-v5")

# (column, label, SearchConfig overrides)
_SEARCHES = (
    ("LESR(Ours)", "lesr", {}),
    ("LESR w/o ER", "no_er", {"mode": "intrinsic_only"}),
    ("LESR w/o LC", "no_lc", {"feedback": "none"}),
    ("LESR(DR)", "dr_k3", {"feedback": "return", "samples": 3}),
    ("LESR(SN)", "sn_k3", {"feedback": "spectral", "samples": 3}),
    ("LESR(Ours), K=3", "lesr_k3", {"samples": 3}),
)
# (column, TrainConfig mode) of the best pair's extra final trainings.
_RETRAINS = (("Directly Intrinsic", "intrinsic_only"), ("drop source", "drop_source"))


def main(argv: list[str] | None = None) -> dict:
    p = _paper.parser("ablations_appendix", __doc__.split("\n\n")[0])
    p.add_argument("--tasks", nargs="+", default=None, help="default: the 5 MuJoCo tasks")
    args = p.parse_args(argv)
    started = time.time()
    plan = _paper.budget(args)
    tasks = args.tasks or (["Swimmer-v5"] if args.quick else list(MUJOCO))
    from lesr_torchrl.tasks import get_task

    figures: dict = {"budget": plan.__dict__, "llm": _paper.llm_spec(args), "tasks": {}}
    for task_id in tasks:
        metric = get_task(task_id).metric
        runs = {
            col: _paper.search_cell(task_id, label, args, plan, **ov)
            for col, label, ov in _SEARCHES
        }
        lesr = runs["LESR(Ours)"]
        row: dict = {"metric": metric, "TD3": lesr["final"]["baseline"], "methods": {}}
        row["best_pairs"] = _paper.best_pairs(runs)
        for col, run in runs.items():
            arm = run["final"].get("best") or {"mean": float("nan"), "std": float("nan")}
            row["methods"][col] = {
                "mean": arm["mean"],
                "std": arm["std"],
                "scores": arm.get("scores", []),
            }
        jobs = []
        if lesr["best_code"]:
            for _col, mode in _RETRAINS:
                for seed in plan.seeds:
                    jobs.append(
                        {
                            "name": f"{task_id}-{mode}-seed{seed}",
                            "task": task_id,
                            "code": lesr["best_code"],
                            "config": {
                                **plan.train_overrides,
                                "steps": plan.n_final,
                                "seed": seed,
                                "mode": mode,
                            },
                        }
                    )
        results = _paper.train_cells(jobs, args, args.out / "trainings") if jobs else []
        figures["trainings_wall_time_s"] = figures.get("trainings_wall_time_s", 0.0) + sum(
            float(r.get("wall_time_s") or 0.0) for r in results
        )
        for col, mode in _RETRAINS:
            rs = [r for j, r in zip(jobs, results, strict=True) if j["config"]["mode"] == mode]
            mean, std = _paper.mean_std(r.get("score") for r in rs)
            row["methods"][col] = {"mean": mean, "std": std, "scores": [r.get("score") for r in rs]}
        base = row["TD3"]["mean"]
        for m in row["methods"].values():
            m["improvement"] = _paper.improvement(m["mean"], base, metric)
        figures["tasks"][task_id] = row
        figures["search_wall_time_s"] = figures.get("search_wall_time_s", 0.0) + sum(
            _paper.run_wall_time(run["run_dir"]) for run in runs.values()
        )

    md = _tables(figures, plan)
    _paper.write_outputs(args, "ablations_appendix", md, figures, started)
    _plot(figures, args.out / "ablations_appendix.png")
    t = figures["tasks"]
    drop = _paper.mean_std(t[k]["methods"]["drop source"]["improvement"] for k in t)[0]
    lesr = _paper.mean_std(t[k]["methods"]["LESR(Ours)"]["improvement"] for k in t)[0]
    _paper.headline(
        f"ablations_appendix: LESR {_paper.improvement_text(lesr)} vs drop source "
        f"{_paper.improvement_text(drop)} mean improvement over TD3 ({len(t)} task(s))"
    )
    return figures


def _table(figures: dict, columns: list[str]) -> str:
    rows = []
    for task_id, row in figures["tasks"].items():
        metric = row["metric"]
        cells = [task_id, _paper.cell_text(row["TD3"]["mean"], row["TD3"]["std"], metric)]
        for c in columns:
            m = row["methods"][c]
            cells.append(
                f"{_paper.cell_text(m['mean'], m['std'], metric)} "
                f"({_paper.improvement_text(m['improvement'])})"
            )
        rows.append(cells)
    return _paper.markdown_table(["Environment", "TD3", *columns], rows)


def _tables(figures: dict, plan: _paper.Budget) -> str:
    return (
        f"# Appendix ablations ({plan.name} budget)\n\n"
        f"Budget: K={plan.samples} (DR/SN tables: K=3), I={plan.iterations}, "
        f"N_small={plan.n_small}, N={plan.n_final}, seeds {list(plan.seeds)}. Cells: "
        f"mean±std over seeds (improvement over TD3: RPI for MuJoCo, PI for robotics). "
        f"Code written by {_paper.llm_note(figures['llm'])}.\n\n"
        "## The LLM-coded reward as the only reward signal (paper Table 6)\n\n"
        + _table(figures, ["Directly Intrinsic", "LESR w/o ER", "LESR w/o LC", "LESR(Ours)"])
        + "\n\n## Choices of Lipschitz constant, K=3 (paper Table 7)\n\n"
        + _table(figures, ["LESR(DR)", "LESR(SN)", "LESR(Ours), K=3"])
        + "\n\n## Dropping the source state (paper Figure 3)\n\n"
        + _table(figures, ["drop source", "LESR(Ours)"])
        + "\n\nDirectly Intrinsic and drop source retrain LESR(Ours)'s best pair.\n\n"
        + _paper.best_pairs_note(figures["tasks"])
    )


def _plot(figures: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    tasks = list(figures["tasks"])
    fig, ax = plt.subplots(figsize=(1.8 * len(tasks) + 2, 3.2))
    x = np.arange(len(tasks))
    for k, (col, color) in enumerate((("drop source", "grey"), ("LESR(Ours)", "C3"))):
        means = [figures["tasks"][t]["methods"][col]["mean"] for t in tasks]
        stds = [figures["tasks"][t]["methods"][col]["std"] for t in tasks]
        ax.bar(
            x + 0.38 * (k - 0.5), np.maximum(means, 1e-3), 0.36, yerr=stds, color=color, label=col
        )
    ax.set_yscale("log")  # as the paper's figure: returns differ by orders of magnitude
    ax.set_xticks(x, tasks, fontsize=8)
    ax.set_ylabel("final score (log)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()

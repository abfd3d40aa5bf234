"""The paper's transfer table: the best pair found with TD3, trained unchanged with
PPO and SAC (or any registered algorithms, ``--algos``) against their own baselines.

The pair comes from a finished search (``--run DIR``: its ``best/code.py``, on the
run's task) or a code file (``--code FILE --task ID``); several ``--run`` give one
row each. No search runs here: the point is that the functions carry over.

Usage::

    python benchmarks/transfer.py --quick          # examples/swimmer_pair.py on Swimmer-v5
    python benchmarks/transfer.py --run runs/FetchPush-A runs/AdroitHandDoor-B ...
    python benchmarks/transfer.py --code best.py --task FetchPush --executor ray
    python benchmarks/transfer.py --quick --algos ddpg crossq redq

Without ``--quick``: 1e6 steps per training, 5 seeds (the paper's final budget).
Writes ``transfer.md`` (PI for robotics, RPI for MuJoCo), ``transfer.json`` and
``transfer.png`` (learning curves) in ``--out``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _paper  # noqa: E402

__all__ = ["ALGOS", "main"]

ALGOS = ("ppo", "sac")  # the paper's; --algos takes any registered algorithm
_EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "swimmer_pair.py"


def _pairs(args) -> list[tuple[str, str, str]]:
    """(task, code, where it came from) per row."""
    if args.run:
        from lesr_torchrl import rundir

        out = []
        for run in args.run:
            config = rundir.read_json(run / rundir.CONFIG)
            code = (rundir.best_dir(run) / rundir.CODE).read_text()
            out.append((config["task"], code, str(run)))
        return out
    if args.code is None:
        if not args.quick:
            raise SystemExit("pass --run DIR (a finished search) or --code FILE --task ID")
        return [("Swimmer-v5", _EXAMPLE.read_text(), "examples/swimmer_pair.py")]
    return [(args.task, args.code.read_text(), str(args.code))]


def main(argv: list[str] | None = None) -> dict:
    p = _paper.parser("transfer", __doc__.split("\n\n")[0])
    p.add_argument("--run", type=Path, nargs="+", default=None, help="finished search dirs")
    p.add_argument("--code", type=Path, default=None, help="a pair's code file")
    p.add_argument("--task", default="Swimmer-v5", help="the task of --code")
    p.add_argument("--steps", type=float, default=None, help="steps per training")
    from lesr_torchrl.algorithms import algorithm_names, get_algorithm

    p.add_argument("--algos", nargs="+", default=list(ALGOS), choices=algorithm_names())
    args = p.parse_args(argv)
    started = time.time()
    plan = _paper.budget(args)
    # Quick: two PPO batches of 2048 steps (the reference PPO's batch), the same for SAC.
    steps = int(args.steps or (4_096 if args.quick else plan.n_final))
    from lesr_torchrl.tasks import get_task

    rows = _pairs(args)
    jobs = []
    for task_id, code, _ in rows:
        for algo in args.algos:
            for seed in plan.seeds:
                config = {**plan.train_overrides, "algo": algo, "steps": steps, "seed": seed}
                if get_algorithm(algo).on_policy:
                    config.pop("random_steps", None)  # on-policy: no random phase
                for arm, arm_code in (("ours", code), ("base", None)):
                    jobs.append(
                        {
                            "name": f"{task_id}-{algo}-{arm}-seed{seed}",
                            "task": task_id,
                            "code": arm_code,
                            "config": {**config, "mode": "lesr" if arm_code else "baseline"},
                        }
                    )
    results = _paper.train_cells(jobs, args, args.out / "trainings")
    by_name = {j["name"]: r for j, r in zip(jobs, results, strict=True)}

    figures: dict = {
        "steps": steps,
        "seeds": list(plan.seeds),
        "rows": {},
        "trainings_wall_time_s": sum(float(r.get("wall_time_s") or 0.0) for r in results),
    }
    table_rows, groups = (
        [],
        {"return": {a: [] for a in args.algos}, "success": {a: [] for a in args.algos}},
    )
    headers = ["Environment"]
    for algo in args.algos:
        headers += [algo.upper(), f"{algo.upper()} + Ours", "RPI/PI"]
    for task_id, _code, origin in rows:
        metric = get_task(task_id).metric
        entry: dict = {"metric": metric, "source": origin}
        cells = [task_id]
        for algo in args.algos:
            arms = {}
            for arm in ("base", "ours"):
                rs = [by_name[f"{task_id}-{algo}-{arm}-seed{s}"] for s in plan.seeds]
                mean, std = _paper.mean_std(r.get("score") for r in rs)
                arms[arm] = {
                    "mean": mean,
                    "std": std,
                    "scores": [r.get("score") for r in rs],
                    "statuses": [r.get("status") for r in rs],
                    "curves": [r.get("eval_curve", []) for r in rs],
                }
            imp = _paper.improvement(arms["ours"]["mean"], arms["base"]["mean"], metric)
            entry[algo] = {**arms, "improvement": imp}
            groups[metric][algo].append(imp)
            cells += [
                _paper.cell_text(arms["base"]["mean"], arms["base"]["std"], metric),
                _paper.cell_text(arms["ours"]["mean"], arms["ours"]["std"], metric),
                _paper.improvement_text(imp),
            ]
        figures["rows"][task_id] = entry
        table_rows.append(cells)
    for metric, name in (("return", "MuJoCo RPI mean"), ("success", "Gym-Robotics PI mean")):
        if any(groups[metric][a] for a in args.algos):
            cells = [f"**{name}**"]
            for algo in args.algos:
                cells += [
                    "-",
                    "-",
                    _paper.improvement_text(_paper.mean_std(groups[metric][algo])[0]),
                ]
            table_rows.append(cells)
    md = (
        f"# Transfer to other algorithms ({plan.name} budget)\n\n"
        f"The best pair, found with TD3, trained unchanged with "
        f"{' and '.join(a.upper() for a in args.algos)} for {steps} steps on seeds "
        f"{list(plan.seeds)}; baselines are the same algorithms on the source state and "
        f"the task's reward. Pairs: {', '.join(origin for _, _, origin in rows)}.\n\n"
        + _paper.markdown_table(headers, table_rows)
    )
    _paper.write_outputs(args, "transfer", md, figures, started)
    _plot(figures, args.algos, args.out / "transfer.png")
    parts = []
    for algo in args.algos:
        mean_imp = _paper.mean_std(r[algo]["improvement"] for r in figures["rows"].values())[0]
        parts.append(f"{algo.upper()} + Ours {_paper.improvement_text(mean_imp)}")
    _paper.headline(
        f"transfer: mean improvement over the baseline: {', '.join(parts)} "
        f"({len(figures['rows'])} task(s), {steps} steps)"
    )
    return figures


def _plot(figures: dict, algos: list[str], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    tasks = list(figures["rows"])
    fig, axes = plt.subplots(
        len(tasks), len(algos), figsize=(4 * len(algos), 3 * len(tasks)), squeeze=False
    )
    for i, task_id in enumerate(tasks):
        for j, algo in enumerate(algos):
            ax = axes[i][j]
            for arm, color, label in (("base", "grey", algo.upper()), ("ours", "C3", "+ Ours")):
                curves = [c for c in figures["rows"][task_id][algo][arm]["curves"] if c]
                if not curves:
                    continue
                n = min(len(c) for c in curves)
                steps = np.array([c[k][0] for k in range(n) for c in curves[:1]])
                vals = np.array([[c[k][1] for k in range(n)] for c in curves])
                m, s = vals.mean(0), vals.std(0)
                ax.plot(steps, m, color=color, label=label)
                ax.fill_between(steps, m - s, m + s, color=color, alpha=0.2)
            ax.set_title(f"{task_id}: {algo.upper()}", fontsize=9)
            ax.set_xlabel("env steps")
            ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()

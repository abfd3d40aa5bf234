"""The report of a run directory: ``report.md`` and PNG plots, in the paper's form.

Everything is read back from the run directory (``config.json``, each candidate's
``check.json`` and ``result.json``, ``best/``, ``final/``), so ``lesr report DIR``
rebuilds the same report any time, also for a run that has not finished (missing
parts are said to be missing).

Files written into the run directory:

- ``report.md``: the settings, the per-iteration table (candidate, status, score,
  feature count, the least and most smooth Lipschitz dimensions), the best code,
  and the final table (mean ± std over seeds, RPI for MuJoCo, PI for robotics);
- ``learning_curves.png``: evaluation score vs steps, best pair vs baseline, mean ±
  std over the final seeds;
- ``lipschitz_best.png``: the best candidate's per-dimension Lipschitz constants;
- ``best_per_iteration.png``: each iteration's best score and the best so far.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from lesr_torchrl import rundir
from lesr_torchrl._inert import inert
from lesr_torchrl.records import CheckRecord, FinalSummary
from lesr_torchrl.results import mean_std

__all__ = ["collect_run", "final_table", "rpi_is_fragile", "write_report"]

_PLOTS = ("learning_curves.png", "lipschitz_best.png", "best_per_iteration.png")


def _read(path: Path) -> Any:
    return rundir.read_json(path, default=None)


def _seeds(n: int) -> str:
    """``"1 seed"``, ``"3 seeds"``."""
    return f"{n} seed" if n == 1 else f"{n} seeds"


def _num(x: Any, digits: int = 4) -> str:
    try:
        x = float(x)
    except (TypeError, ValueError):
        return "n/a"
    return f"{x:.{digits}g}" if math.isfinite(x) else "n/a"


def collect_run(run_dir: str | Path) -> dict[str, Any]:
    """Everything the report shows, as plain values.

    Args:
        run_dir: a run directory written by ``lesr run``.

    Returns:
        The dict
        ``{"config", "iterations": [[candidate dict, ...], ...], "best", "final",
        "final_curves": {"best": [[(step, score), ...] per seed], "baseline": ...},
        "offline"}``.

    Examples:
        >>> info = collect_run("runs/Swimmer-v5-20261214-101500")  # doctest: +SKIP
        >>> len(info["iterations"])  # doctest: +SKIP
        2
    """
    run_dir = Path(run_dir)
    config = _read(run_dir / rundir.CONFIG)
    if config is None:
        raise FileNotFoundError(f"{run_dir} holds no run (no {rundir.CONFIG})")
    iterations, races = [], []
    schedule = _schedule_of(config)
    for it_dir in rundir.iteration_dirs(run_dir):
        cands = []
        for c_dir in rundir.candidate_dirs(it_dir):
            check = rundir.read_check(c_dir, default=None) or CheckRecord()
            result = rundir.read_result(c_dir, default=None)
            checked = check.checked
            cand = {
                "iteration": rundir.name_index(it_dir.name),
                "sample": rundir.name_index(c_dir.name),
                "status": "invalid" if not check.accepted else "not trained",
                "score": float("nan"),
                "n_features": checked.n_features if checked else None,
                "attempts": check.attempts,
                "error": (check.reasons or [""])[-1] if not check.accepted else "",
                "lipschitz": [],
                "lipschitz_names": [],
                "source_dim": checked.source_dim if checked else None,
            }
            if result is not None:
                values = result.lipschitz
                src = result.lipschitz_source_dim or cand["source_dim"] or 0
                cand.update(
                    status=result.status,
                    score=result.score,
                    error=result.error,
                    lipschitz=list(values),
                    lipschitz_names=_readable_names(
                        list(result.lipschitz_names),
                        len(values),
                        int(src),
                        config["task"],
                        checked.code if checked else "",
                    ),
                    source_dim=src,
                    eval_curve=list(result.eval_curve),
                    steps=result.steps,
                )
            cands.append(cand)
        iterations.append(cands)
        races.append(schedule.read_record(it_dir) if schedule is not None else None)
    best_dir = rundir.best_dir(run_dir)
    best_record = rundir.read_best(run_dir, default=None)
    best = best_record.to_dict() if best_record is not None else None
    if best is not None and (best_dir / rundir.CODE).exists():
        best["code"] = (best_dir / rundir.CODE).read_text(encoding="utf-8")
        best["lipschitz_names"] = _readable_names(
            best.get("lipschitz_names") or [],
            len(best.get("lipschitz") or []),
            int(best.get("source_dim") or 0),
            config["task"],
            best["code"],
        )
    final_record = rundir.read_final(run_dir, default=None)
    final = final_record.to_dict() if final_record is not None else None
    curves: dict[str, list[list[tuple[int, float]]]] = {"best": [], "baseline": []}
    for arm in curves:
        for seed in config.get("seeds", []):
            result = rundir.read_result(rundir.final_run_dir(run_dir, arm, seed), default=None)
            if result is not None and result.eval_curve:
                curves[arm].append([(int(s), float(v)) for s, v in result.eval_curve])
    llm = str(config.get("llm") or "")
    return {
        "config": config,
        "iterations": iterations,
        "races": races,
        "schedule": schedule,
        "best": best,
        "final": final,
        "final_curves": curves,
        "offline": llm == "offline" or llm.startswith("offline"),
    }


def _readable_names(
    names: list[str], n: int, source_dim: int, task_id: str, code: str
) -> list[str]:
    """Generic monitor names (``s_3``, ``feature_2``) replaced by the task's dimension
    names and the feature names an answer declares, where known."""
    import re

    try:
        from lesr_torchrl.tasks import get_task

        dims = [d.name for d in get_task(task_id).dims]
    except Exception:  # an unregistered custom task: keep the names as they are
        dims = []
    try:
        from lesr_torchrl.codegen import features_in_code

        features = features_in_code(code or "")
    except Exception:  # no declared names
        features = []
    out = []
    for i in range(n):
        name = names[i] if i < len(names) else ""
        if i < source_dim and i < len(dims) and (not name or re.fullmatch(r"s_?\d+", name)):
            name = dims[i]
        elif i >= source_dim and (not name or re.fullmatch(r"feature_?\d+", name)):
            j = i - source_dim
            name = features[j] if j < len(features) else f"updated_s[{i}]"
        out.append(name or f"dim {i}")
    return out


def _lipschitz_extremes(cand: dict[str, Any]) -> tuple[str, str]:
    """(worst, best): the dims with the largest and the smallest constant."""
    values = [float(v) for v in cand.get("lipschitz") or []]
    finite = [(v, i) for i, v in enumerate(values) if math.isfinite(v)]
    if not finite:
        return "n/a", "n/a"
    names = cand.get("lipschitz_names") or []

    def label(i: int) -> str:
        name = names[i] if i < len(names) else f"dim {i}"
        return f"{name} ({_num(values[i], 3)})"

    return label(max(finite)[1]), label(min(finite)[1])


# An RPI is a ratio to |baseline|: below this baseline, or beyond this improvement, a
# small difference of returns reads as a large percentage (+955% on a baseline of -0.97).
RPI_SMALL_BASELINE = 1.0
RPI_LARGE_PERCENT = 300.0


def rpi_is_fragile(final: dict[str, Any]) -> bool:
    """Whether a run's RPI is dominated by a baseline close to zero.

    True for a return metric when ``|baseline| < 1`` or ``|RPI| > 300%``: the ratio
    then says more about the small denominator than about the difference, which the
    table marks (``†``) and ``report.md`` explains.

    Examples:
        >>> rpi_is_fragile({"metric": "return", "improvement": 955.0,
        ...                 "baseline": {"mean": -0.97}})
        True
        >>> rpi_is_fragile({"metric": "return", "improvement": 50.0,
        ...                 "baseline": {"mean": 40.0}})
        False
    """
    if final.get("metric") == "success" or final.get("improvement_name") == "PI":
        return False
    imp = final.get("improvement")
    base = (final.get("baseline") or {}).get("mean")
    if imp is None or base is None or not math.isfinite(float(imp)):
        return False
    return abs(float(base)) < RPI_SMALL_BASELINE or abs(float(imp)) > RPI_LARGE_PERCENT


def final_table(final: FinalSummary | dict[str, Any], *, method_name: str = "LESR(Ours)") -> str:
    """The final table in the paper's form (Table 1): baseline, ours, improvement.

    Args:
        final: ``final/summary.json`` of a run (its record, or the dict it holds).
        method_name: the column title of the searched pair.

    An RPI that :func:`rpi_is_fragile` flags is marked ``†``.

    Examples:
        >>> final = {"task": "Swimmer-v5", "metric": "return", "improvement_name": "RPI",
        ...          "algo": "td3", "improvement": 50.0,
        ...          "baseline": {"mean": 40.0, "std": 2.0}, "best": {"mean": 60.0, "std": 4.0}}
        >>> print(final_table(final))
        | Environment | TD3 | LESR(Ours) | RPI |
        |---|---|---|---|
        | Swimmer-v5 | 40.00 ± 2.00 | 60.00 ± 4.00 | +50.0% |
    """
    if isinstance(final, FinalSummary):
        final = final.to_dict()
    name = final.get("improvement_name", "RPI")
    base_name = str(final.get("algo", "td3")).upper()

    def cell(arm: dict[str, Any] | None) -> str:
        if not arm or not math.isfinite(float(arm.get("mean", float("nan")))):
            return "n/a"
        return f"{arm['mean']:.2f} ± {arm['std']:.2f}"

    imp = final.get("improvement", float("nan"))
    if imp is None or not math.isfinite(float(imp)):
        imp_text = "n/a"
    elif name == "PI":
        imp_text = f"{imp:+.1f} pp"
    else:
        imp_text = f"{imp:+.1f}%" + (" †" if rpi_is_fragile(final) else "")
    rows = [
        f"| Environment | {base_name} | {method_name} | {name} |",
        "|---|---|---|---|",
        f"| {final.get('task', '?')} | {cell(final.get('baseline'))} | "
        f"{cell(final.get('best'))} | {imp_text} |",
    ]
    return "\n".join(rows)


def _steps_each(final: dict[str, Any]) -> str:
    n_final, baseline = final.get("n_final"), final.get("baseline_steps")
    if baseline is None or baseline == n_final:
        return f"{n_final} training steps each"
    return f"{n_final} training steps each, the baseline {baseline} (equal compute)"


def _cost_line(final: dict[str, Any], name: str) -> str:
    """What the figures cost in env steps (runs made before this was recorded: none)."""
    search = final.get("search_steps")
    if search is None:
        return ""
    n_final = int(final.get("n_final") or 0)
    baseline = int(final.get("baseline_steps") or n_final)
    total = search + n_final
    if final.get("final_budget") == "equal":
        budget = f"the TD3 baseline trained {baseline:,} steps per seed: equal compute"
    else:
        budget = (
            f"the TD3 baseline trained {baseline:,} steps per seed, the final run's own steps "
            "(`--final-budget equal` trains it for the search and the final run together)"
        )
    return (
        f"Env steps spent: the search {search:,} (every candidate, as trained) + the final "
        f"run {n_final:,} per seed = {total:,} for {name}'s result; {budget}."
    )


def _schedule_of(cfg: dict[str, Any]) -> Any:
    """The run's schedule object, or ``None`` for a schedule not registered in this
    process (a plug-in not loaded): the report then names it without its details."""
    from lesr_torchrl.search import SearchConfig
    from lesr_torchrl.search.schedules import make_schedule

    try:
        return make_schedule(SearchConfig.from_dict(cfg))
    except (TypeError, ValueError, KeyError):
        return None


def _schedule_text(info: dict[str, Any]) -> str:
    schedule = info.get("schedule")
    if schedule is None:
        return f"{info['config'].get('schedule', 'full')} (not registered in this process)"
    return schedule.settings_text(info["races"])


def _markdown(info: dict[str, Any], plots: list[str]) -> str:
    cfg = info["config"]
    method = cfg.get("method", "lesr")
    lines = [
        f"# {'EUREKA-style baseline' if method == 'eureka' else 'LESR'} run: {cfg['task']}",
        "",
    ]
    if info["offline"]:
        lines += [
            "> **No LLM was used.** The candidates were written by the offline proposer, "
            "a deterministic stand-in that builds features from the task's dimension "
            "tags; the numbers show the pipeline working, not what an LLM would find.",
            "",
        ]
    k, i = (
        (cfg.get("no_feedback_samples"), 1)
        if cfg.get("no_feedback")
        else (cfg.get("samples"), cfg.get("iterations"))
    )
    lines += [
        "## Settings",
        "",
        "| setting | value |",
        "|---|---|",
        f"| LLM | `{cfg.get('llm')}` {cfg.get('llm_options') or ''} |",
        f"| preset | {cfg.get('preset')} |",
        f"| samples K × iterations I | {k} × {i} |",
        f"| N_small (search steps) | {cfg.get('n_small')} |",
        f"| N (final steps) | {cfg.get('n_final')} |",
        f"| final seeds | {', '.join(str(s) for s in cfg.get('seeds', []))} |",
        f"| algorithm | {cfg.get('algo')} |",
        f"| feedback | {cfg.get('feedback')}{' (no feedback)' if cfg.get('no_feedback') else ''} |",
        f"| mode | {cfg.get('mode')} |",
        f"| intrinsic weight w | {cfg.get('intrinsic_weight') or 'task default'} |",
        f"| executor | {cfg.get('executor')} |",
        f"| schedule | {_schedule_text(info)} |",
        "",
        "## Iterations",
        "",
    ]
    best = info["best"] or {}
    schedule, n_small = info.get("schedule"), int(cfg.get("n_small") or 0)
    for it, cands in enumerate(info["iterations"]):
        lines += [
            f"### Iteration {it}",
            "",
            "| candidate | status | score | features | worst Lipschitz dim | best Lipschitz dim "
            "| steps |",
            "|---|---|---|---|---|---|---|",
        ]
        race = info["races"][it]
        for c in cands:
            worst, smooth = _lipschitz_extremes(c)
            mark = (
                " **(best)**"
                if best.get("found")
                and (best.get("iteration"), best.get("sample")) == (c["iteration"], c["sample"])
                else ""
            )
            feats = "" if c.get("n_features") is None else str(c["n_features"])
            steps = "" if c.get("steps") is None else f"{int(c['steps']):,}"
            stopped_by = schedule.stopped_by if schedule is not None else ""
            if stopped_by and c["status"] == "ok" and int(c.get("steps") or 0) < n_small:
                steps += f" (stopped by {stopped_by})"
            lines.append(
                f"| {c['sample']}{mark} | {c['status']} | {_num(c['score'])} | {feats} | "
                f"{worst} | {smooth} | {steps} |"
            )
        note = schedule.iteration_text(race) if schedule is not None else None
        if note:
            lines.append(f"\n{note}")
        failed = [c for c in cands if c["status"] not in ("ok", "not trained") and c["error"]]
        for c in failed:
            first = str(c["error"]).strip().splitlines()
            lines.append(f"\n- candidate {c['sample']}: {inert(first[-1]) if first else ''}")
        lines.append("")
    lines += ["## Best candidate", ""]
    if best.get("found"):
        lines += [
            f"Iteration {best['iteration']}, sample {best['sample']}: score "
            f"{_num(best['score'])}, {best.get('n_features')} extra features.",
            "",
            "```python",
            str(best.get("code", "")).rstrip(),
            "```",
            "",
        ]
    elif info["best"] is not None:
        lines += [f"No best candidate: {best.get('reason', 'none trained successfully')}.", ""]
    else:
        lines += ["The search has not finished yet.", ""]
    lines += ["## Final evaluation", ""]
    final = info["final"]
    if final:
        name = "EUREKA" if method == "eureka" else "LESR(Ours)"
        lines += [
            final_table(final, method_name=name),
            "",
            f"Mean ± std (population std) over seeds {final.get('seeds')}, "
            f"{_steps_each(final)}; score: "
            + (
                "success rate; PI = (ours - baseline) × 100, in percentage points."
                if final.get("metric") == "success"
                else "mean episode return; RPI = (ours - baseline) / |baseline| × 100."
            ),
            "",
        ]
        cost = _cost_line(final, name)
        if cost:
            lines += [cost, ""]
        if rpi_is_fragile(final):
            base = final["baseline"]["mean"]
            diff = final["best"]["mean"] - base if final.get("best") else float("nan")
            lines += [
                f"† The baseline's mean return ({_num(base)}) is close to zero next to the "
                f"difference of the means ({_num(diff)}), so the RPI mostly measures the "
                "small denominator: compare the returns themselves.",
                "",
            ]
        lines += [
            "| arm | per-seed scores | statuses |",
            "|---|---|---|",
        ]
        for arm in ("baseline", "best"):
            a = final.get(arm)
            if a:
                scores = ", ".join(_num(s) for s in a["scores"])
                lines.append(f"| {arm} | {scores} | {', '.join(a['statuses'])} |")
        lines.append("")
    else:
        lines += ["The final evaluation has not finished yet.", ""]
    if plots:
        lines += ["## Plots", ""]
        lines += [f"![{p}]({p})" for p in plots]
        lines.append("")
    return "\n".join(lines)


def _mean_std_curve(curves: list[list[tuple[int, float]]]):
    """Steps, and the mean and std over the curves at each step (:func:`mean_std`)."""
    import numpy as np

    steps = sorted({s for c in curves for s, _ in c})
    stats = [mean_std(v for c in curves for s, v in c if s == step) for step in steps]
    return np.asarray(steps), np.asarray([m for m, _ in stats]), np.asarray([d for _, d in stats])


def _plots(run_dir: Path, info: dict[str, Any]) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")  # files only, no display
    import matplotlib.pyplot as plt

    written = []
    task = info["config"]["task"]
    curves = info["final_curves"]
    if curves["best"] or curves["baseline"]:
        fig, ax = plt.subplots(figsize=(6, 4))
        labels = {"baseline": str(info["config"].get("algo", "td3")).upper(), "best": "LESR best"}
        for arm, color in (("baseline", "tab:gray"), ("best", "tab:blue")):
            if curves[arm]:
                steps, mean, std = _mean_std_curve(curves[arm])
                ax.plot(
                    steps, mean, color=color, label=f"{labels[arm]} ({_seeds(len(curves[arm]))})"
                )
                ax.fill_between(steps, mean - std, mean + std, color=color, alpha=0.25)
        ax.set_xlabel("environment steps")
        ax.set_ylabel(
            "success rate" if (info["final"] or {}).get("metric") == "success" else "return"
        )
        ax.set_title(f"{task}: final evaluation (mean ± std)")
        ax.legend()
        fig.tight_layout()
        fig.savefig(run_dir / "learning_curves.png", dpi=100)
        plt.close(fig)
        written.append("learning_curves.png")
    best = info["best"] or {}
    if best.get("found") and best.get("lipschitz"):
        values = [float(v) for v in best["lipschitz"]]
        names = best.get("lipschitz_names") or [f"dim {i}" for i in range(len(values))]
        d = int(best.get("source_dim") or len(values))
        fig, ax = plt.subplots(figsize=(max(6, 0.35 * len(values)), 4))
        colors = ["tab:gray" if i < d else "tab:orange" for i in range(len(values))]
        ax.bar(range(len(values)), values, color=colors)
        ax.set_xticks(range(len(values)), names[: len(values)], rotation=70, fontsize=7)
        ax.set_ylabel("Lipschitz constant with the reward")
        ax.set_title(f"{task}: Lipschitz constant per dim, best candidate", fontsize=10)
        from matplotlib.patches import Patch

        ax.legend(
            handles=[Patch(color="tab:gray"), Patch(color="tab:orange")],
            labels=["source dims", "extra features"],
            fontsize=8,
        )
        fig.tight_layout()
        fig.savefig(run_dir / "lipschitz_best.png", dpi=100)
        plt.close(fig)
        written.append("lipschitz_best.png")
    per_it = []
    n_small = int(info["config"].get("n_small") or 0)
    for cands in info["iterations"]:
        ok = [c for c in cands if c["status"] == "ok" and math.isfinite(float(c["score"]))]
        # A race's stopped candidates were scored part way: the full-budget ones count.
        full = [c for c in ok if int(c.get("steps") or n_small) >= n_small]
        scores = [float(c["score"]) for c in full or ok]
        per_it.append(max(scores) if scores else float("nan"))
    if any(math.isfinite(s) for s in per_it):
        running, so_far = [], -math.inf
        for s in per_it:
            so_far = max(so_far, s) if math.isfinite(s) else so_far
            running.append(so_far if math.isfinite(so_far) else float("nan"))
        fig, ax = plt.subplots(figsize=(5, 3.5))
        xs = list(range(len(per_it)))
        ax.plot(xs, per_it, "o-", label="best of the iteration")
        ax.plot(xs, running, "s--", label="best so far")
        ax.set_xticks(xs)
        ax.set_xlabel("iteration")
        ax.set_ylabel("candidate score (N_small steps)")
        ax.set_title(f"{task}: search progress")
        ax.legend()
        fig.tight_layout()
        fig.savefig(run_dir / "best_per_iteration.png", dpi=100)
        plt.close(fig)
        written.append("best_per_iteration.png")
    return written


def write_report(run_dir: str | Path, *, plots: bool = True) -> Path:
    """Write ``report.md`` (and the PNG plots) into a run directory.

    Args:
        run_dir: the run directory.
        plots: also draw the PNGs.

    Returns:
        The path of ``report.md``.

    Examples:
        >>> write_report("runs/Swimmer-v5-20261214-101500")  # doctest: +SKIP
        PosixPath('runs/Swimmer-v5-20261214-101500/report.md')
    """
    run_dir = Path(run_dir)
    info = collect_run(run_dir)
    written = _plots(run_dir, info) if plots else [p for p in _PLOTS if (run_dir / p).exists()]
    return rundir.write_text(run_dir / rundir.REPORT, _markdown(info, written))

"""TD3 learning parity: our TorchRL loop against the plain PyTorch + gymnasium loop.

Both train on HalfCheetah-v5 with Fujimoto's defaults (25k random steps, then one
update per step) and are evaluated every 5k steps with the deterministic policy
over 10 episodes on an env seeded ``seed + 100``. The plain loop is the one of
``td3_throughput.py``. Ours should land within the seeds' spread of the plain loop.

    python benchmarks/td3_parity.py --json benchmarks/results/td3_parity.json   # 50k steps, 2 seeds
    python benchmarks/td3_parity.py --quick                                     # a few minutes
    python benchmarks/td3_parity.py --seeds 0 --json s0.json &   # seeds in parallel, then
    python benchmarks/td3_parity.py --seeds 1 --json s1.json; python benchmarks/td3_parity.py --merge s0.json s1.json
    python benchmarks/td3_parity.py --seeds 0 --loops ours --json s0b.json  # rerun one loop;
    python benchmarks/td3_parity.py --merge s0.json s0b.json    # later files override earlier ones
    python benchmarks/td3_parity.py --precision bf16-mixed --seeds 0 1 2 3 --json bf16.json
    python benchmarks/td3_parity.py --env Hopper-v5 --steps 100000 --json hopper.json

``--precision bf16-mixed`` runs ours as loop ``ours_bf16`` (TrainConfig.precision); each
loop of ours is compared with the plain fp32 loop. It is refused in one line where the
hardware has no native bfloat16 (``lesr_torchrl.devices.check_hardware``).
"""

from __future__ import annotations

import json
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import fmt, markdown_table, parser, write_json  # noqa: E402
from td3_throughput import ours_td3, plain_td3  # noqa: E402

from lesr_torchrl.train import TrainConfig  # noqa: E402

__all__: list[str] = []

# Our loops, by TrainConfig.precision: each is compared with the plain fp32 loop.
OURS = {"ours": "fp32", "ours_bf16": "bf16-mixed"}

# train()'s score: the mean of the last evaluations (TrainConfig.score_last, 5)
SCORE_LAST = TrainConfig().score_last


def _spread(values: dict[str, list[float]], ours: str = "ours") -> dict:
    """Whether loop ``ours`` lands within the plain loop's seed spread on one measure."""
    lo, hi = min(values["plain"]), max(values["plain"])
    mean_ours = statistics.fmean(values[ours])
    return {
        "plain_range": [lo, hi],
        "ours_mean": mean_ours,
        "ours_mean_within_plain_range": bool(lo <= mean_ours <= hi),
        "ranges_overlap": bool(min(values[ours]) <= hi and max(values[ours]) >= lo),
    }


def _runs_json(runs: dict[str, dict[int, dict]]) -> dict[str, dict[str, dict]]:
    """``runs`` with string seed keys, as the JSON files hold them."""
    return {k: {str(s): v for s, v in runs[k].items()} for k in runs}


def _summary(runs: dict[str, dict[int, dict]], meta: dict) -> dict:
    """Table, spread check and JSON figures from ``runs[loop][seed] = {eval_curve, ...}``.

    Two measures per run: the last evaluation (``final``), and the score as ``train()``
    defines it (``score``: the mean of the last ``SCORE_LAST`` evaluations, which the
    search ranks by).
    """
    loops = ("plain", *[k for k in OURS if runs.get(k)])
    seeds = sorted(set.intersection(*(set(runs[k]) for k in loops)))
    curves = {k: [[v for _, v in runs[k][s]["eval_curve"]] for s in seeds] for k in loops}
    measures = {
        "final": {k: [c[-1] for c in curves[k]] for k in loops},
        "score": {k: [statistics.fmean(c[-SCORE_LAST:]) for c in curves[k]] for k in loops},
    }
    labels = {"final": "final eval", "score": f"score (mean of last {SCORE_LAST} evals)"}
    print()
    env = meta.get("env", "HalfCheetah-v5")
    print(f"{env}, {meta['steps']} steps ({meta['random_steps']} random), seeds {seeds}:")
    rows = []
    for measure, values in measures.items():
        for k, v in values.items():
            std = statistics.pstdev(v) if len(v) > 1 else 0.0
            rows.append(
                [
                    labels[measure],
                    k,
                    " / ".join(fmt(x, 4) for x in v),
                    f"{fmt(statistics.fmean(v), 4)} ± {fmt(std)}",
                ]
            )
    print(markdown_table(["measure", "loop", "per seed", "mean ± std"], rows))
    per_loop = {
        ours: {measure: _spread(values, ours) for measure, values in measures.items()}
        for ours in loops[1:]
    }
    for ours, loop_checks in per_loop.items():
        for measure, c in loop_checks.items():
            lo, hi = c["plain_range"]
            inside = "within" if c["ours_mean_within_plain_range"] else "outside"
            print(
                f"{labels[measure]}: {ours} mean {c['ours_mean']:.1f} vs plain range "
                f"[{lo:.1f}, {hi:.1f}]: {inside}"
                f"; seed ranges {'overlap' if c['ranges_overlap'] else 'disjoint'}"
            )
    first = loops[1]
    checks = per_loop[first]
    extra = {
        f"checks_{ours}": {"final_eval": c["final"], "score": c["score"]}
        for ours, c in per_loop.items()
        if ours != "ours"
    }
    return {
        **meta,
        "seeds": seeds,
        "runs": _runs_json(runs),
        "final": measures["final"],
        "score": measures["score"],
        "score_last": SCORE_LAST,
        "checks": {"final_eval": checks["final"], "score": checks["score"]},
        "ours_mean_within_plain_range": checks["final"]["ours_mean_within_plain_range"],
        "ranges_overlap": checks["final"]["ranges_overlap"],
        **extra,
    }


def main(argv=None) -> int:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=None, help="env steps per run (full: 50000)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    p.add_argument("--env", default="HalfCheetah-v5", help="gymnasium MuJoCo id (both loops)")
    p.add_argument(
        "--precision",
        choices=tuple(OURS.values()),
        default="fp32",
        help="ours' TrainConfig.precision (bf16-mixed: loop ours_bf16)",
    )
    p.add_argument(
        "--loops",
        nargs="+",
        choices=("plain", "ours"),
        default=["plain", "ours"],
        help="which loops to run (e.g. rerun ours only after a change, then --merge)",
    )
    p.add_argument(
        "--merge",
        nargs="+",
        metavar="JSON",
        help="summarise the --json files of runs made separately (e.g. one per seed)",
    )
    args = p.parse_args(argv)
    if args.merge:
        runs: dict[str, dict[int, dict]] = {"plain": {}, **{k: {} for k in OURS}}
        meta = {}
        for path in args.merge:
            data = json.loads(Path(path).read_text())
            meta = {
                k: data[k] for k in ("env", "steps", "random_steps", "eval_every", "eval_episodes")
            }
            for k in runs:
                runs[k].update({int(s): v for s, v in data["runs"].get(k, {}).items()})
        write_json(args.json, _summary(runs, meta))
        return 0
    ours_name = next(k for k, v in OURS.items() if v == args.precision)
    if args.precision != "fp32" and "ours" in args.loops:
        from lesr_torchrl.devices import check_hardware

        try:
            check_hardware("cpu", args.precision)
        except ValueError as err:
            p.error(str(err))
    torch.set_num_threads(1)
    if args.quick:
        steps, random_steps, eval_every, episodes = args.steps or 3000, 1000, 1000, 2
    else:
        steps, random_steps, eval_every, episodes = args.steps or 50_000, 25_000, 5000, 10
    meta = {
        "env": args.env,
        "steps": steps,
        "random_steps": random_steps,
        "eval_every": eval_every,
        "eval_episodes": episodes,
    }
    runs = {"plain": {}, ours_name: {}}
    for seed in args.seeds:  # interleaved, so that machine load hits both alike
        for name, fn in (("plain", plain_td3), ("ours", ours_td3)):
            if name not in args.loops:
                continue
            kwargs = {} if name == "plain" else {"precision": args.precision}
            name = ours_name if name == "ours" else name
            t0 = time.perf_counter()
            out = fn(
                args.env,
                steps=steps,
                random_steps=random_steps,
                seed=seed,
                eval_every=eval_every,
                eval_episodes=episodes,
                **kwargs,
            )
            out["wall_s"] = time.perf_counter() - t0
            runs[name][seed] = out
            curve = [round(v, 1) for _, v in out["eval_curve"]]
            print(f"{name} seed {seed}: eval curve {curve} ({out['wall_s']:.0f} s)", flush=True)
    if len(args.loops) < 2:  # nothing to compare yet: the runs, for a later --merge
        write_json(args.json, {**meta, "runs": _runs_json(runs)})
        only = ours_name if args.loops[0] == "ours" else "plain"
        print(f"\n{only} only: merge with the other loop's runs (--merge)")
        return 0
    write_json(args.json, _summary(runs, meta))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""K candidates on C cores: the search's training step with 1 worker, C workers and Ray.

One iteration of a search trains K candidates; the executors run them concurrently.
This script trains the same K candidates (one LLM-style pair on Swimmer-v5, K seeds,
TD3, the same budget each) three ways, interleaved over rounds:

- ``local x1``: the local executor with one worker (the candidates one after another);
- ``local xC``: the local executor with C workers (C = the machine's cores);
- ``ray xC``: a local Ray instance with C CPUs, one CPU per candidate (``ray.init``
  is timed apart and not counted: a cluster is started once per search).

Every worker runs torch with one thread, so a core does the same work in each case.
``speedup_per_core`` is (time with 1 worker / time with C workers) / C (1.0: perfect
scaling); ``ray_vs_local`` is the local C-worker time over Ray's (1.0: the same).
Times are wall-clock medians over rounds, each from submitting the K candidates to
the last result.

    python benchmarks/search_scaling.py --json benchmarks/results/search_scaling.json

(``--quick``: K = 4 candidates of 2,500 steps, 2 rounds, a few minutes.) The headline
(``speedup_per_core``) is printed last.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import at_least, fmt, given, markdown_table, median, parser, write_json  # noqa: E402

__all__ = ["measure"]

PAIR = """import numpy as np
def revise_state(s):
    half = s.shape[-1] // 2
    vel = s[..., half:]
    kinetic = 0.5 * np.sum(vel ** 2, axis=-1, keepdims=True)
    return np.concatenate([s, kinetic, np.cos(s[..., :2])], axis=-1)

def intrinsic_reward(updated_s):
    return -0.01 * updated_s[..., -3]
"""


def _jobs(k: int, steps: int, random_steps: int) -> list:
    import dataclasses

    from lesr_torchrl.codegen import check_code
    from lesr_torchrl.jobs import TrainJob
    from lesr_torchrl.train import TrainConfig

    verdict = check_code(PAIR, "Swimmer-v5")
    if not verdict.accepted:
        raise RuntimeError(f"the benchmark pair was rejected: {verdict.reason}")
    return [
        TrainJob(
            task="Swimmer-v5",
            checked=verdict.checked,
            config=dataclasses.asdict(
                TrainConfig(
                    algo="td3",
                    steps=steps,
                    random_steps=random_steps,
                    seed=seed,
                    eval_every=steps,
                    eval_episodes=1,
                )
            ),
        )
        for seed in range(k)
    ]


def _run(executor, jobs: list) -> float:
    from lesr_torchrl.jobs import run_jobs

    start = time.perf_counter()
    for index, result in run_jobs(executor, jobs):
        if result.status != "ok":
            raise RuntimeError(f"candidate {index} did not train: {result.status} {result.error}")
    return time.perf_counter() - start


def measure(k: int, steps: int, random_steps: int, rounds: int, cores: int) -> dict:
    """Wall seconds per round of each configuration, and ``ray.init``'s time.

    Args:
        k: candidates.
        steps: env steps per candidate.
        random_steps: of which uniform-random.
        rounds: interleaved rounds.
        cores: workers (and Ray CPUs) of the concurrent configurations.
    """
    import importlib.util

    from lesr_torchrl.executors import LocalExecutor, RayExecutor

    jobs = _jobs(k, steps, random_steps)
    configs = {
        "local x1": LocalExecutor(1, torch_threads=1),
        f"local x{cores}": LocalExecutor(cores, torch_threads=1),
    }
    ray_init_s = None
    if importlib.util.find_spec("ray") is None:
        print("ray is not installed (pip install 'lesr-torchrl[ray]'): local only", flush=True)
    else:
        import ray

        start = time.perf_counter()
        ray.init(num_cpus=cores, include_dashboard=False, log_to_driver=False)
        ray_init_s = time.perf_counter() - start
        configs[f"ray x{cores}"] = RayExecutor(num_cpus=1, torch_threads=1)
    times: dict[str, list[float]] = {name: [] for name in configs}
    try:
        for r in range(rounds):
            for name, executor in configs.items():
                times[name].append(_run(executor, jobs))
                print(f"round {r + 1}/{rounds}  {name}: {times[name][-1]:.1f} s", flush=True)
    finally:
        if ray_init_s is not None:
            ray.shutdown()
    return {"times_s": times, "ray_init_s": ray_init_s}


def main(argv: list[str] | None = None) -> dict:
    p = parser(__doc__.split("\n\n")[0])
    p.add_argument("--candidates", type=int, default=None, help="K (quick: 4, full: 6)")
    p.add_argument("--steps", type=int, default=None, help="steps per candidate")
    p.add_argument("--rounds", type=int, default=None, help="interleaved rounds")
    p.add_argument("--cores", type=int, default=None, help="C (default: the machine's)")
    args = p.parse_args(argv)

    k = given(args.candidates, 4 if args.quick else 6)
    steps = given(args.steps, 2500 if args.quick else 10_000)
    rounds = given(args.rounds, 2 if args.quick else 3)
    cores = given(args.cores, os.cpu_count() or 1)
    at_least(p, [("--candidates", k, 1), ("--steps", steps, 10), ("--rounds", rounds, 1),
                 ("--cores", cores, 1)])  # fmt: skip
    random_steps = steps // 5
    out = measure(k, steps, random_steps, rounds, cores)
    med = {name: median(v) for name, v in out["times_s"].items()}
    one, many, ray_t = med["local x1"], med[f"local x{cores}"], med.get(f"ray x{cores}")
    speedup = one / many
    results = {
        "machine": f"{os.cpu_count()} cores",
        "task": "Swimmer-v5",
        "candidates": k,
        "steps_per_candidate": steps,
        "random_steps": random_steps,
        "rounds": rounds,
        "cores": cores,
        **out,
        "median_s": med,
        "speedup": speedup,
        "speedup_per_core": speedup / cores,
        "ray_vs_local": many / ray_t if ray_t else None,
    }
    rows = [[name, fmt(t), fmt(one / t)] for name, t in med.items()]
    print()
    print(markdown_table(["executor", "wall s (median)", "speed-up vs 1 worker"], rows))
    if ray_t:
        print(f"\nray.init: {out['ray_init_s']:.1f} s (not counted)")
        print(f"ray_vs_local (local x{cores} / ray x{cores} time): {results['ray_vs_local']:.3f}")
    write_json(args.json, results)
    print(
        f"speedup_per_core ({k} candidates of {steps} steps, {cores} workers on "
        f"{os.cpu_count()} cores): {results['speedup_per_core']:.3f}"
    )
    return results


if __name__ == "__main__":
    main()

"""Per-step cost of the LESR transform chain in a TorchRL rollout.

For Swimmer-v5 and Ant-v5, a ``SerialEnv`` of ``--num-envs`` sub-envs is rolled out
with a fixed random action sequence (a policy that costs nothing, so the figure is
the chain's cost against the env alone, the least favourable case) in four
configurations built by ``lesr_torchrl.transforms.make_env``:

- ``plain``: the same batched env with no transform at all;
- ``baseline``: the LESR chain without a pair (same keys, ``r_i = 0``);
- ``batched``: the LESR chain with an LLM-style pair called once per step on the
  whole ``[num_envs, d]`` batch (the checker found it batch-safe);
- ``per_row``: the same pair called once per sub-env.

One single env (``num_envs = 1``, where both paths make one call; what a training
run steps) is measured too, and its ratio is reported on its own line and under
``single_env_overhead_ratio``. The envs with the chain are those a training run uses
(``make_env``: the chain as one ``LesrTransform`` pass in a ``LesrEnv``); ``plain`` is
the raw ``GymWrapper`` (or ``SerialEnv`` of them), float64 observations and all.
Rounds are interleaved (plain, baseline, batched, per_row, plain, ...) so that load
changes on the machine hit every configuration alike; the figures are medians over
rounds. Each rollout is timed twice: by the process's CPU time (the rollout is one
thread, so this is its compute, and it does not count the time other processes on a
shared machine take the core) and by the wall clock. The overhead ratio is (time per
step with the chain) / (time per step plain), from the CPU time; ``*_wall`` keys give
the wall-clock ratios.

    python benchmarks/transform_overhead.py --json benchmarks/results/transform_overhead.json \
        --md benchmarks/results/transform_overhead.md

(``--quick``: shorter rollouts, fewer rounds, under a minute.) The headline (batched
Swimmer-v5 ratio, ``overhead_ratio`` in the JSON) is printed last.
"""

from __future__ import annotations

import functools
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import fmt, markdown_table, median, parser, write_json  # noqa: E402

__all__ = ["measure"]

# An LLM-style pair (angles' cos/sin, energies, a velocity norm; reward on two of them).
# Written batch-safe, as the feedback prompt asks.
PAIR = """import numpy as np
def revise_state(s):
    n = s.shape[-1]
    half = n // 2
    pos, vel = s[..., :half], s[..., half:]
    kinetic = 0.5 * np.sum(vel ** 2, axis=-1, keepdims=True)
    speed = np.sqrt(np.sum(vel[..., :2] ** 2, axis=-1, keepdims=True))
    cos_a = np.cos(pos[..., :2])
    sin_a = np.sin(pos[..., :2])
    return np.concatenate([s, kinetic, speed, cos_a, sin_a], axis=-1)

def intrinsic_reward(updated_s):
    n = updated_s.shape[-1] - 6
    return updated_s[..., n + 1] - 0.01 * updated_s[..., n]
"""

CONFIGS = ("plain", "baseline", "batched", "per_row")


class _Replay:
    """Plays a fixed action sequence, cycling; one index and one ``set`` per step."""

    def __init__(self, actions: torch.Tensor):
        self.actions = actions
        self.t = 0

    def __call__(self, td):
        td.set("action", self.actions[self.t % self.actions.shape[0]])
        self.t += 1
        return td


def _envs(task_id: str, num_envs: int):
    from torchrl.envs import SerialEnv

    from lesr_torchrl.codegen import check_code
    from lesr_torchrl.tasks import get_task
    from lesr_torchrl.transforms import make_env
    from lesr_torchrl.transforms.factory import _make_base

    task = get_task(task_id)
    verdict = check_code(PAIR, task)
    if not verdict.accepted:
        raise RuntimeError(f"the benchmark pair was rejected on {task_id}: {verdict.reason}")
    code = verdict.checked
    if not code.batched:
        raise RuntimeError(f"the benchmark pair should be batch-safe on {task_id}")
    per_row = type(code)(**{**code.__dict__, "batched": False})
    if num_envs == 1:
        plain = _make_base(task, "cpu")
    else:
        plain = SerialEnv(num_envs, functools.partial(_make_base, task, "cpu"))
    envs = {
        "plain": plain,
        "baseline": make_env(task, None, mode="baseline", num_envs=num_envs),
        "batched": make_env(task, code, num_envs=num_envs),
        "per_row": make_env(task, per_row, num_envs=num_envs),
    }
    return task, envs


def measure(
    task_id: str, num_envs: int, steps: int, rounds: int
) -> tuple[dict[str, float], dict[str, float]]:
    """Median microseconds per rollout step (all sub-envs) for each configuration,
    by process CPU time and by wall clock.

    Args:
        task_id: registry id.
        num_envs: sub-envs of the ``SerialEnv`` (1: a single env).
        steps: rollout length per round.
        rounds: interleaved rounds.
    """
    task, envs = _envs(task_id, num_envs)
    batch = () if num_envs == 1 else (num_envs,)
    gen = torch.Generator().manual_seed(0)
    actions = torch.rand(steps, *batch, task.action_dim, generator=gen) * 2 - 1
    cpu: dict[str, list[float]] = {name: [] for name in CONFIGS}
    wall: dict[str, list[float]] = {name: [] for name in CONFIGS}
    for env in envs.values():  # warm-up: first reset, lazy spec caches
        env.set_seed(0)
        env.rollout(20, _Replay(actions), break_when_any_done=False)
    for _ in range(rounds):
        for name in CONFIGS:
            env = envs[name]
            env.set_seed(0)
            policy = _Replay(actions)
            start, start_cpu = time.perf_counter(), time.process_time()
            env.rollout(steps, policy, break_when_any_done=False)
            cpu[name].append((time.process_time() - start_cpu) / steps * 1e6)
            wall[name].append((time.perf_counter() - start) / steps * 1e6)
    for env in envs.values():
        env.close()
    return (
        {name: median(values) for name, values in cpu.items()},
        {name: median(values) for name, values in wall.items()},
    )


def main(argv: list[str] | None = None) -> dict:
    p = parser(__doc__.split("\n\n")[0])
    p.add_argument("--num-envs", type=int, default=8, help="sub-envs of the SerialEnv")
    p.add_argument("--md", metavar="PATH", default=None, help="write the table as markdown")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    steps, rounds = (60, 4) if args.quick else (400, 7)
    results: dict = {
        "num_envs": args.num_envs,
        "steps": steps,
        "rounds": rounds,
        "torch_threads": 1,
    }
    rows = []
    for task_id in ("Swimmer-v5", "Ant-v5"):
        for num_envs in (args.num_envs, 1):
            us, us_wall = measure(task_id, num_envs, steps, rounds)
            tag = f"{task_id}/{num_envs}env"
            results[tag] = {
                "us_per_step": us,
                "us_per_step_wall": us_wall,
                "ratio_batched": us["batched"] / us["plain"],
                "ratio_per_row": us["per_row"] / us["plain"],
                "ratio_baseline": us["baseline"] / us["plain"],
                "ratio_batched_vs_baseline": us["batched"] / us["baseline"],
                "ratio_batched_wall": us_wall["batched"] / us_wall["plain"],
                "ratio_per_row_wall": us_wall["per_row"] / us_wall["plain"],
            }
            rows.append(
                [
                    task_id,
                    num_envs,
                    *(fmt(us[c]) for c in CONFIGS),
                    fmt(us["batched"] / us["plain"]),
                    fmt(us["per_row"] / us["plain"]),
                    fmt(us["baseline"] / us["plain"]),
                    fmt(us_wall["batched"] / us_wall["plain"]),
                ]
            )
    n = args.num_envs
    results["overhead_ratio"] = results[f"Swimmer-v5/{n}env"]["ratio_batched"]
    results["overhead_ratio_per_row"] = results[f"Swimmer-v5/{n}env"]["ratio_per_row"]
    results["ant_overhead_ratio"] = results[f"Ant-v5/{n}env"]["ratio_batched"]
    results["ant_overhead_ratio_per_row"] = results[f"Ant-v5/{n}env"]["ratio_per_row"]
    results["single_env_overhead_ratio"] = results["Swimmer-v5/1env"]["ratio_batched"]
    results["single_env_overhead_ratio_baseline"] = results["Swimmer-v5/1env"]["ratio_baseline"]
    results["ant_single_env_overhead_ratio"] = results["Ant-v5/1env"]["ratio_batched"]
    results["overhead_ratio_wall"] = results[f"Swimmer-v5/{n}env"]["ratio_batched_wall"]
    headers = ["task", "envs", *(f"{c} cpu us/step" for c in CONFIGS)]
    headers += ["batched/plain", "per_row/plain", "baseline/plain", "batched/plain (wall)"]
    table = markdown_table(headers, rows)
    print(table)
    write_json(args.json, results)
    if args.md is not None:
        path = Path(args.md)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(
            f"Per-step CPU time of a rollout, {steps} steps x {rounds} interleaved rounds "
            f"(medians), torch threads = 1.\n\n{table}\n"
        )
    print(
        f"single env (Swimmer-v5): {results['single_env_overhead_ratio']:.3f} with the "
        f"pair, {results['single_env_overhead_ratio_baseline']:.3f} without (baseline "
        f"mode); Ant-v5: {results['ant_single_env_overhead_ratio']:.3f}"
    )
    print(
        f"overhead_ratio (Swimmer-v5, {n} envs, batched path): {results['overhead_ratio']:.3f}"
        f"  (per-row path: {results['overhead_ratio_per_row']:.3f}; wall clock, batched: "
        f"{results['overhead_ratio_wall']:.3f})"
    )
    return results


if __name__ == "__main__":
    main()

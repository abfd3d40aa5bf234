"""Per-step cost of the LESR env a training run steps, against the bare TorchRL env.

For Swimmer-v5 and Ant-v5, one env (what every training run steps) and a ``SerialEnv``
of ``--num-envs`` sub-envs are rolled out with a fixed random action sequence (a policy
that costs nothing, so the figure is the env's cost alone, the least favourable case)
in five configurations:

- ``plain``: torchrl's stock ``GymWrapper`` of the task's gymnasium env, no transform
  (what a TorchRL user has before adding LESR);
- ``base``: the task's base env as ``make_base_env`` builds it (its lean step, tested
  equal to the stock one), no transform;
- ``baseline``: ``make_env`` without a pair (the LESR chain, same keys, ``r_i = 0``);
- ``batched``: ``make_env`` with an LLM-style pair called once per step on the whole
  batch (the checker found it batch-safe);
- ``per_row``: the same pair called once per sub-env.

Rounds are interleaved (plain, base, baseline, batched, per_row, plain, ...) so that
load changes on the machine hit every configuration alike; the figures are medians over
rounds. Each rollout is timed by the process's CPU time (the rollout is one thread, so
this is its compute, and it does not count the time other processes on a shared
machine take the core) and by the wall clock. ``pair_calls_us`` is the cost of the
candidate's two function calls per state (through the callers that bound their
values), measured alone on the states of the rollout: the floor of what the chain can
cost.

The headline, ``overhead_ratio``, is the single-env ratio ``batched / plain`` on
Swimmer-v5 (CPU time); ``chain_ratio`` is ``batched / base`` (the chain alone on the
same base env); the ``SerialEnv`` figures sit beside them under ``serial_*``.

    python benchmarks/transform_overhead.py --json benchmarks/results/transform_overhead.json \
        --md benchmarks/results/transform_overhead.md

(``--quick``: shorter rollouts, fewer rounds, under a minute.) The headline is printed
last.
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

CONFIGS = ("plain", "base", "baseline", "batched", "per_row")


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
    from torchrl.envs import GymWrapper, SerialEnv

    from lesr_torchrl.codegen import check_code
    from lesr_torchrl.tasks import get_task, make_gym_env
    from lesr_torchrl.transforms import make_base_env, make_env

    task = get_task(task_id)
    verdict = check_code(PAIR, task)
    if not verdict.accepted:
        raise RuntimeError(f"the benchmark pair was rejected on {task_id}: {verdict.reason}")
    code = verdict.checked
    if not code.batched:
        raise RuntimeError(f"the benchmark pair should be batch-safe on {task_id}")
    per_row = type(code)(**{**code.__dict__, "batched": False})

    def stock():
        return GymWrapper(make_gym_env(task), device="cpu")

    def batch(make):
        return make() if num_envs == 1 else SerialEnv(num_envs, make)

    envs = {
        "plain": batch(stock),
        "base": batch(functools.partial(make_base_env, task)),
        "baseline": make_env(task, None, mode="baseline", num_envs=num_envs),
        "batched": make_env(task, code, num_envs=num_envs),
        "per_row": make_env(task, per_row, num_envs=num_envs),
    }
    return task, envs


def _pair_calls_us(env, steps: int) -> float:
    """CPU microseconds per state of the pair's two calls through their callers."""
    from lesr_torchrl.transforms import function_callers

    revise, reward = function_callers(env)
    states = env.rollout(steps, break_when_any_done=False)["source_state"]
    states = states.reshape(-1, states.shape[-1]).double().numpy()
    joint = [revise(s) for s in states]
    start = time.process_time()
    for s, u in zip(states, joint, strict=True):
        revise(s)
        reward(u)
    return (time.process_time() - start) / len(states) * 1e6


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
    cpu["pair_calls"] = [_pair_calls_us(envs["batched"], steps)]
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
        for num_envs in (1, args.num_envs):
            us, us_wall = measure(task_id, num_envs, steps, rounds)
            tag = f"{task_id}/{num_envs}env"
            results[tag] = {
                "us_per_step": us,
                "us_per_step_wall": us_wall,
                "ratio_batched": us["batched"] / us["plain"],
                "ratio_per_row": us["per_row"] / us["plain"],
                "ratio_baseline": us["baseline"] / us["plain"],
                "ratio_base": us["base"] / us["plain"],
                "chain_ratio": us["batched"] / us["base"],
                "ratio_batched_wall": us_wall["batched"] / us_wall["plain"],
            }
            rows.append(
                [
                    task_id,
                    num_envs,
                    *(fmt(us[c]) for c in CONFIGS),
                    fmt(us["pair_calls"] * num_envs),
                    fmt(us["batched"] / us["plain"]),
                    fmt(us["batched"] / us["base"]),
                    fmt(us["baseline"] / us["plain"]),
                    fmt(us_wall["batched"] / us_wall["plain"]),
                ]
            )
    n = args.num_envs
    swimmer, ant = results["Swimmer-v5/1env"], results["Ant-v5/1env"]
    results["overhead_ratio"] = swimmer["ratio_batched"]
    results["overhead_ratio_per_row"] = swimmer["ratio_per_row"]
    results["overhead_ratio_baseline"] = swimmer["ratio_baseline"]
    results["overhead_ratio_wall"] = swimmer["ratio_batched_wall"]
    results["chain_ratio"] = swimmer["chain_ratio"]
    results["pair_calls_us"] = swimmer["us_per_step"]["pair_calls"]
    results["chain_us"] = swimmer["us_per_step"]["batched"] - swimmer["us_per_step"]["base"]
    results["ant_overhead_ratio"] = ant["ratio_batched"]
    results["ant_chain_ratio"] = ant["chain_ratio"]
    results["serial_overhead_ratio"] = results[f"Swimmer-v5/{n}env"]["ratio_batched"]
    results["serial_overhead_ratio_per_row"] = results[f"Swimmer-v5/{n}env"]["ratio_per_row"]
    results["ant_serial_overhead_ratio"] = results[f"Ant-v5/{n}env"]["ratio_batched"]
    headers = ["task", "envs", *(f"{c} cpu us/step" for c in CONFIGS), "pair calls us/step"]
    headers += ["batched/plain", "batched/base", "baseline/plain", "batched/plain (wall)"]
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
        f"{n}-env SerialEnv (Swimmer-v5): {results['serial_overhead_ratio']:.3f} batched, "
        f"{results['serial_overhead_ratio_per_row']:.3f} per row; Ant-v5 single env: "
        f"{results['ant_overhead_ratio']:.3f}"
    )
    print(
        f"the chain alone (Swimmer-v5, batched / base): {results['chain_ratio']:.3f}, "
        f"{results['chain_us']:.0f} us per step, of which the pair's two calls "
        f"{results['pair_calls_us']:.0f} us"
    )
    print(
        f"overhead_ratio (Swimmer-v5, single env, make_env with the pair / stock "
        f"GymWrapper): {results['overhead_ratio']:.3f}"
    )
    return results


if __name__ == "__main__":
    main()

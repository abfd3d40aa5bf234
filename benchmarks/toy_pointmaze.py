"""The paper's first figure: the PointMaze toy, source state vs one distance feature.

Two TD3 agents on ``PointMaze-Toy`` (a 10 x 10 open maze, start bottom-left, goal
top-right, reward = minus the distance to the goal): one reads the source state
(ball x, y and goal x, y), the other also reads the distance from the ball to the
goal (``revise_state`` = s ++ [||ball - goal||], no intrinsic reward, as the
figure's "LLM-Generated" state). Learning curves over seeds, and each critic's value
map Q(s, pi(s)) over the maze with the goal fixed (the paper's figure shows a
smoother map with the distance feature; the table measures the map's roughness).

Training uses the TD3 script of ``examples/td3_lesr.py`` (it returns the trained
critic for the value map).

Trainings run one after another in this process (the value map needs the
trained networks), so ``--executor`` does not apply.

Usage::

    python benchmarks/toy_pointmaze.py --quick       # 2 seeds x 3e3 steps
    python benchmarks/toy_pointmaze.py               # 5 seeds x 1e5 steps

Writes ``toy_pointmaze.md``/``.json`` and ``toy_pointmaze.png`` (curves and value
maps) in ``--out``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

_HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(_HERE))
sys.path.insert(0, str(_HERE.parent / "examples"))

import _paper  # noqa: E402

__all__ = ["DISTANCE_PAIR", "main", "value_map"]

TASK = "PointMaze-Toy"

DISTANCE_PAIR = """import numpy as np


def revise_state(s):
    s = np.asarray(s, dtype=np.float64)
    distance = np.linalg.norm(s[0:2] - s[2:4])  # ball to goal
    return np.concatenate([s, [distance]])


def intrinsic_reward(updated_s):
    return -float(updated_s[4])
"""


def value_map(actor, qvalue, in_key: str, goal, features, cells: int = 41):
    """Q(s, pi(s)) over a ``cells x cells`` grid of ball positions, goal fixed.

    Args:
        actor: the trained policy (writes ``"action"``).
        qvalue: the trained critic (writes ``"state_action_value"``).
        in_key: the key both read.
        goal: the goal's (x, y).
        features: ``revise_state`` for the LESR arm (numpy, one state), or ``None``.
        cells: grid resolution.

    Returns:
        ``(xs, ys, values)`` with ``values[i, j]`` at ``(xs[j], ys[i])``.
    """
    import numpy as np
    import torch
    from tensordict import TensorDict

    from lesr_torchrl.tasks import get_task

    maze = get_task(TASK).env_kwargs["maze_map"]
    half_x, half_y = len(maze[0]) / 2 - 1, len(maze) / 2 - 1  # inside the outer walls
    xs, ys = np.linspace(-half_x, half_x, cells), np.linspace(-half_y, half_y, cells)
    grid = np.array([[x, y, goal[0], goal[1]] for y in ys for x in xs], dtype=np.float64)
    if features is not None:
        grid = np.stack([features(g) for g in grid])
    td = TensorDict({in_key: torch.as_tensor(grid, dtype=torch.float32)}, [len(grid)])
    with torch.no_grad():
        actor(td)
        qvalue(td)
    return xs, ys, td["state_action_value"].reshape(cells, cells).numpy()


def main(argv: list[str] | None = None) -> dict:
    p = _paper.parser("toy_pointmaze", __doc__.split("\n\n")[0])
    p.add_argument("--steps", type=float, default=None, help="TD3 steps (quick 3e3, paper 1e5)")
    args = p.parse_args(argv)
    started = time.time()
    import numpy as np
    import td3_lesr

    from lesr_torchrl.codegen import load_pair
    from lesr_torchrl.transforms import policy_key

    task_id = TASK
    plan = _paper.budget(args)
    steps = int(args.steps or (3_000 if args.quick else 100_000))
    seeds = list(plan.seeds)
    pair_path = args.out / "distance_pair.py"
    pair_path.parent.mkdir(parents=True, exist_ok=True)
    pair_path.write_text(DISTANCE_PAIR)
    revise_state, _ = load_pair(DISTANCE_PAIR)
    arms = {"Source": [], "LLM-Generated": []}
    maps: dict = {}
    for seed in seeds:
        for arm in arms:
            argv_ = ["--task", task_id, "--steps", str(steps), "--seed", str(seed)]
            argv_ += ["--buffer-size", str(steps), "--eval-max-steps", "300"]
            argv_ += ["--eval-every", str(max(1, steps // 6)), "--eval-episodes", "3"]
            if args.quick:
                argv_ += ["--random-steps", "1000"]
            if arm == "LLM-Generated":
                argv_ += ["--code", str(pair_path), "--mode", "no_intrinsic"]
            result, actor, qvalue, env = td3_lesr.train_td3(td3_lesr.parse_args(argv_))
            arms[arm].append(result)
            if seed == seeds[0]:
                goal = env.reset()["source_state"][2:4].numpy()
                mode = "no_intrinsic" if arm == "LLM-Generated" else "baseline"
                feats = revise_state if arm == "LLM-Generated" else None
                maps[arm] = value_map(actor, qvalue, policy_key(mode), goal, feats)

    figures: dict = {"task": task_id, "steps": steps, "seeds": seeds, "arms": {}}
    rows = []
    for arm, results in arms.items():
        final = [r["score"] for r in results]
        auc = [float(np.mean([v for _, v in r["eval_curve"]])) for r in results]
        m, s = _paper.mean_std(final)
        am, asd = _paper.mean_std(auc)
        figures["arms"][arm] = {
            "final_return": {"mean": m, "std": s, "values": final},
            "mean_eval_return": {"mean": am, "std": asd, "values": auc},
            "curves": [r["eval_curve"] for r in results],
            "lipschitz": [r["lipschitz"] for r in results],
            "lipschitz_names": results[0]["lipschitz_names"],
        }
        rows.append([arm, _paper.cell_text(m, s, "return"), _paper.cell_text(am, asd, "return")])
    for arm, (_, _, values) in maps.items():
        # Roughness of the value map: mean |gradient| between neighbouring cells.
        figures["arms"][arm]["value_map_roughness"] = float(
            np.mean(np.abs(np.diff(values, axis=0))) + np.mean(np.abs(np.diff(values, axis=1)))
        )
    md = (
        f"# PointMaze toy: source state vs the distance feature\n\n"
        f"TD3 on {task_id} for {steps} steps on seeds {seeds}; score = mean eval return "
        "(reward = minus the distance to the goal, as in the paper), the area under the curve "
        "as the mean over evals.\n\n"
        + _paper.markdown_table(["state", "final return", "mean eval return (AUC)"], rows)
        + "\n\nValue-map roughness (mean |difference| of Q between neighbouring grid cells, "
        "seed 0): "
        + ", ".join(f"{a} {figures['arms'][a]['value_map_roughness']:.3g}" for a in maps)
        + "\n"
    )
    _paper.write_outputs(args, "toy_pointmaze", md, figures, started)
    _plot(figures, maps, args.out / "toy_pointmaze.png")
    src = figures["arms"]["Source"]["mean_eval_return"]["mean"]
    llm = figures["arms"]["LLM-Generated"]["mean_eval_return"]["mean"]
    _paper.headline(
        f"toy_pointmaze: mean eval return Source {src:.1f} vs LLM-Generated {llm:.1f} "
        f"({len(seeds)} seeds x {steps} steps)"
    )
    return figures


def _plot(figures: dict, maps: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    for arm, color in (("Source", "grey"), ("LLM-Generated", "C3")):
        curves = [c for c in figures["arms"][arm]["curves"] if c]
        n = min(len(c) for c in curves)
        steps = np.array([p[0] for p in curves[0][:n]])
        vals = np.array([[p[1] for p in c[:n]] for c in curves])
        axes[0].plot(steps, vals.mean(0), color=color, label=arm)
        axes[0].fill_between(
            steps, vals.mean(0) - vals.std(0), vals.mean(0) + vals.std(0), color=color, alpha=0.2
        )
    axes[0].set_xlabel("env steps")
    axes[0].set_ylabel("eval return")
    axes[0].legend(fontsize=8)
    axes[0].set_title("learning curves", fontsize=9)
    for ax, arm in zip(axes[1:], ("Source", "LLM-Generated"), strict=True):
        if arm not in maps:
            continue
        xs, ys, values = maps[arm]
        im = ax.imshow(
            values, origin="lower", extent=(xs[0], xs[-1], ys[0], ys[-1]), cmap="viridis"
        )
        ax.set_title(f"value map: {arm}", fontsize=9)
        fig.colorbar(im, ax=ax)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()

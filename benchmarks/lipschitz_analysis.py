"""The paper's Lipschitz analysis (its Ant figure): run a trained LESR policy, build
T1 = {s_t, r_t} and T2 = {F(s_t), r_t}, compare the two datasets' Lipschitz
constants and draw both with t-SNE, coloured by reward.

The policy is trained here with the TD3 script of ``examples/td3_lesr.py`` (it
returns the trained actor; ``lesr train`` keeps only the result record), then
played deterministically for ``--episodes`` episodes. ``F(s_t)`` is the joint state
``revise_state(s_t)`` = (s_t, features) the networks read; r_t is the extrinsic
reward. Constants come from ``lesr_torchrl.monitor.dataset_lipschitz`` (exact up to
4096 points, nearest-neighbour estimate above); t-SNE from scikit-learn.

Note: F(s) keeps s, so every distance in T2 is at least the one in T1 and
L(T2) <= L(T1) for any such F; the paper's point is how much lower, and the plots
show how the reward is laid out.

The one training runs in this process (its actor is needed afterwards), so
``--executor`` does not apply.

Usage::

    python benchmarks/lipschitz_analysis.py --quick                 # short training
    python benchmarks/lipschitz_analysis.py --run runs/Ant-v5-...   # a search's best pair
    python benchmarks/lipschitz_analysis.py --code best.py          # paper: 1e6 steps, 20 episodes

Without ``--code``/``--run`` the pair is the offline proposer's first answer for the
task. Writes ``lipschitz_analysis.md``/``.json``/``.png`` in ``--out``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

_HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(_HERE))
sys.path.insert(0, str(_HERE.parent / "examples"))

import _paper  # noqa: E402

__all__ = ["build_datasets", "main"]


def _pair(args, task) -> tuple[str, str]:
    if args.code is not None:
        return args.code.read_text(), str(args.code)
    if args.run is not None:
        from lesr_torchrl import rundir

        path = rundir.best_dir(args.run) / rundir.CODE
        return path.read_text(), str(path)
    from lesr_torchrl.codegen import extract_code
    from lesr_torchrl.llm import Request, make_llm

    request = Request(
        messages=({"role": "user", "content": "offline"},),
        meta={"task_id": task.id, "iteration": 0, "sample": 0, "kind": "propose"},
    )
    return extract_code(make_llm("offline").complete(request).text), "offline proposer, sample 0"


def build_datasets(env, policy, episodes: int, max_steps: int):
    """Roll ``policy`` out deterministically and return ``(s, F(s), r)`` as numpy.

    ``s`` is ``"source_state"``, ``F(s)`` the ``"joint_state"`` (source then
    features) and ``r`` the extrinsic reward of the step taken in ``s_t``.

    Args:
        env: an env from ``lesr_torchrl.transforms.make_env`` (mode ``"lesr"``).
        policy: a TorchRL policy module.
        episodes: number of episodes.
        max_steps: cap per episode.
    """
    import numpy as np
    import torch
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    xs, fs, rs = [], [], []
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        for _ in range(episodes):
            td = env.rollout(max_steps, policy, break_when_any_done=True)
            xs.append(td["source_state"].numpy())
            fs.append(td["joint_state"].numpy())
            rs.append(td["next", "extrinsic_reward"].reshape(-1).numpy())
    return np.concatenate(xs), np.concatenate(fs), np.concatenate(rs)


def main(argv: list[str] | None = None) -> dict:
    p = _paper.parser("lipschitz_analysis", __doc__.split("\n\n")[0])
    p.add_argument("--task", default="Ant-v5")
    p.add_argument("--code", type=Path, default=None, help="a pair's code file")
    p.add_argument("--run", type=Path, default=None, help="a finished search dir (best pair)")
    p.add_argument("--steps", type=float, default=None, help="TD3 steps (paper 1e6, quick 3e3)")
    p.add_argument("--episodes", type=int, default=None, help="episodes (paper 20, quick 3)")
    p.add_argument("--tsne-points", type=int, default=None, help="points per plot")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    started = time.time()
    import numpy as np
    import td3_lesr

    from lesr_torchrl.monitor import dataset_lipschitz
    from lesr_torchrl.tasks import get_task

    task = get_task(args.task)
    code, origin = _pair(args, task)
    steps = int(args.steps or (3_000 if args.quick else 1_000_000))
    episodes = args.episodes or (3 if args.quick else 20)
    n_points = args.tsne_points or (800 if args.quick else 5_000)
    code_path = args.out / "pair.py"
    code_path.parent.mkdir(parents=True, exist_ok=True)
    code_path.write_text(code)
    td3_argv = ["--task", task.id, "--code", str(code_path), "--steps", str(steps)]
    td3_argv += ["--seed", str(args.seed), "--eval-every", str(steps), "--eval-episodes", "1"]
    td3_argv += ["--buffer-size", str(steps)]  # the storage is allocated at full size
    if args.quick:
        td3_argv += ["--random-steps", "1000"]
    result, actor, _qvalue, eval_env = td3_lesr.train_td3(td3_lesr.parse_args(td3_argv))
    s, fs, r = build_datasets(eval_env, actor, episodes, task.max_episode_steps or 1000)
    l1, l2 = dataset_lipschitz(s, r), dataset_lipschitz(fs, r)
    d1, d2 = _direct_lipschitz(s, r), _direct_lipschitz(fs, r)
    np.savez_compressed(args.out / "datasets.npz", s=s, f_s=fs, r=r)
    figures = {
        "task": task.id,
        "pair": origin,
        "train_steps": steps,
        "train_score": result["score"],
        "episodes": episodes,
        "n_states": len(r),
        "source_dim": int(s.shape[1]),
        "joint_dim": int(fs.shape[1]),
        "lipschitz_T1": l1,
        "lipschitz_T2": l2,
        "ratio_T2_over_T1": l2 / l1 if l1 > 0 else float("nan"),
        "direct_T1": d1,
        "direct_T2": d2,
        "reward_mean": float(np.mean(r)),
    }
    md = (
        f"# Lipschitz constants of T1 = {{s, r}} and T2 = {{F(s), r}} on {task.id}\n\n"
        f"Policy: TD3 with the pair ({origin}) trained for {steps} steps (score "
        f"{result['score']:.1f}), then {episodes} deterministic episodes: {len(r)} states.\n\n"
        + _paper.markdown_table(
            ["dataset", "dims", "Lipschitz constant (monitor)", "direct differences"],
            [
                ["T1 = {s_t, r_t}", s.shape[1], f"{l1:.4g}", f"{d1:.4g}"],
                ["T2 = {F(s_t), r_t}", fs.shape[1], f"{l2:.4g}", f"{d2:.4g}"],
            ],
        )
        + "\n\n`monitor.dataset_lipschitz` is the library's estimate; the last column "
        "recomputes the supremum from explicit differences x_i - x_j (no |x|^2 + |y|^2 - "
        "2 x.y shortcut) as a cross-check on near-duplicate states."
        + f"\n\nL(T2) / L(T1) = {figures['ratio_T2_over_T1']:.3f}. F(s) keeps s, so L(T2) <= "
        "L(T1) for any such F; the t-SNE plots show how the reward is laid out.\n"
    )
    _paper.write_outputs(args, "lipschitz_analysis", md, figures, started)
    _plot(s, fs, r, l1, l2, n_points, args.seed, args.out / "lipschitz_analysis.png")
    _paper.headline(
        f"lipschitz_analysis: L(T1) = {l1:.4g}, L(T2) = {l2:.4g} on {task.id} ({len(r)} states)"
    )
    return figures


def _direct_lipschitz(x, y, chunk: int = 64) -> float:
    """sup |y_i - y_j| / ||x_i - x_j|| over distinct pairs, from explicit differences."""
    import numpy as np

    x = np.asarray(x, dtype=np.float64).reshape(len(x), -1)
    y = np.asarray(y, dtype=np.float64).reshape(len(y), -1)
    best = 0.0
    for start in range(0, len(x), chunk):
        dx = np.linalg.norm(x[start : start + chunk, None] - x[None], axis=-1)
        dy = np.linalg.norm(y[start : start + chunk, None] - y[None], axis=-1)
        ratio = np.divide(dy, dx, out=np.zeros_like(dy), where=dx > 0)
        best = max(best, float(ratio.max()))
    return best


def _plot(s, fs, r, l1, l2, n_points, seed, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from sklearn.manifold import TSNE

    rng = np.random.default_rng(seed)
    idx = rng.choice(len(r), size=min(n_points, len(r)), replace=False)
    span = float(r.max() - r.min()) or 1.0
    # The paper normalizes rewards to [0, 1] and discretizes them for the colours.
    colour = np.floor((r[idx] - r.min()) / span * 9.999) / 9.0
    fig, axes = plt.subplots(1, 2, figsize=(9, 4))
    for ax, data, title in (
        (axes[0], s, f"T1: s (L={l1:.3g})"),
        (axes[1], fs, f"T2: F(s) (L={l2:.3g})"),
    ):
        std = data[idx].std(0)
        x = (data[idx] - data[idx].mean(0)) / np.where(std > 0, std, 1.0)
        perplexity = float(min(30, max(5, (len(idx) - 1) // 3)))
        emb = TSNE(2, perplexity=perplexity, init="pca", random_state=seed).fit_transform(x)
        sc = ax.scatter(emb[:, 0], emb[:, 1], c=colour, cmap="viridis", s=5)
        ax.set_title(title, fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    fig.colorbar(sc, ax=axes, label="normalized reward")
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()

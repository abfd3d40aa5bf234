"""TD3 with a LESR pair of functions, written as a plain TorchRL script.

This script composes its own TorchRL pieces, in the style of torchrl's
``sota-implementations/td3`` (networks, ``TD3Loss``, ``SoftUpdate``, ``Collector``,
replay buffer and the training loop all live here), and takes from lesr-torchrl only:

* ``lesr_torchrl.transforms.make_env``: the task's env with the LESR transforms
  (``"joint_state"`` for the networks, ``"extrinsic_reward"`` / ``"intrinsic_reward"``
  kept apart, training ``"reward"`` = r + w * r_i);
* ``lesr_torchrl.monitor.LipschitzMonitor``: per-dimension Lipschitz constants of the
  extrinsic reward, attached to the collector;
* ``lesr_torchrl.codegen.check_code``: validates the code file before training.

Usage::

    python examples/td3_lesr.py --task Swimmer-v5 --code examples/swimmer_pair.py \
        --steps 1000000
    python examples/td3_lesr.py --task Swimmer-v5 --steps 1000000   # plain TD3

Defaults are the TD3 reference implementation's (Fujimoto et al., 2018,
github.com/sfujim/TD3), the one the paper used. The last line printed is the final
evaluation score; ``--json PATH`` writes the eval curve and the Lipschitz constants.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

# torch, torchrl and the LESR pieces are imported inside the functions that use them,
# so that --help answers at once.

__all__ = ["main", "parse_args", "train_td3"]


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--task", default="Swimmer-v5", help="task id of the registry")
    p.add_argument(
        "--code", type=Path, default=None, help="file with revise_state/intrinsic_reward"
    )
    p.add_argument(
        "--mode", default="lesr", help="lesr, no_intrinsic, no_state, intrinsic_only, drop_source"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of torch, numpy and the env")
    # Total env steps: the paper trains the final pair for 1e6 steps.
    p.add_argument("--steps", type=int, default=1_000_000, help="total env steps")
    # Random actions before learning starts: TD3 reference, start_timesteps=25e3.
    p.add_argument("--random-steps", type=int, default=25_000, help="random steps first")
    # Batch 256, Adam 3e-4, 256-256 ReLU networks: TD3 reference.
    p.add_argument("--batch-size", type=int, default=256, help="replay batch size")
    p.add_argument("--lr", type=float, default=3e-4, help="Adam learning rate")
    p.add_argument("--hidden", type=int, nargs="+", default=[256, 256], help="hidden layer sizes")
    # Exploration noise 0.1, target policy noise 0.2 clipped at 0.5: TD3 reference.
    p.add_argument("--expl-noise", type=float, default=0.1, help="exploration noise std")
    p.add_argument("--policy-noise", type=float, default=0.2, help="target policy noise std")
    p.add_argument("--noise-clip", type=float, default=0.5, help="target noise clip")
    # Actor and target updates every 2 critic updates: TD3 reference, policy_freq=2.
    p.add_argument("--policy-delay", type=int, default=2, help="critic updates per actor update")
    # tau = 0.005 and gamma = 0.99: TD3 reference.
    p.add_argument("--tau", type=float, default=0.005, help="target soft-update rate")
    p.add_argument("--gamma", type=float, default=0.99, help="discount")
    # Collect this many steps, then run as many updates: keeps one update per step.
    p.add_argument("--frames-per-batch", type=int, default=50, help="env steps per collected batch")
    p.add_argument("--buffer-size", type=int, default=1_000_000, help="replay buffer size")
    # Evaluation every 5e3 steps over 10 episodes: TD3 reference, eval_freq=5e3.
    p.add_argument("--eval-every", type=int, default=5_000, help="env steps between evaluations")
    p.add_argument("--eval-episodes", type=int, default=10, help="episodes per evaluation")
    p.add_argument("--eval-max-steps", type=int, default=None, help="cap an eval episode")
    p.add_argument("--json", type=Path, default=None, help="write curve and constants here")
    # One thread: small networks gain nothing from more, and threads fight on a busy machine.
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    return p.parse_args(argv)


def make_td3_agent(env, in_key: str, hidden: list[int], expl_noise: float):
    """Actor (MLP + tanh to the action bounds), critic, and the exploration policy."""
    import torch
    from tensordict.nn import TensorDictModule, TensorDictSequential
    from torch import nn
    from torchrl.modules import MLP, AdditiveGaussianModule, TanhModule, ValueOperator

    action_spec = env.action_spec_unbatched
    actor = TensorDictSequential(
        TensorDictModule(
            MLP(num_cells=hidden, out_features=action_spec.shape[-1], activation_class=nn.ReLU),
            in_keys=[in_key],
            out_keys=["param"],
        ),
        TanhModule(in_keys=["param"], out_keys=["action"], spec=action_spec),
    )
    qvalue = ValueOperator(
        MLP(num_cells=hidden, out_features=1, activation_class=nn.ReLU),
        in_keys=["action", in_key],
    )
    with torch.no_grad():  # materialize the lazy layers
        td = env.fake_tensordict()
        actor(td)
        qvalue(td)
    # sigma stays 1, so the noise std is expl_noise in action units; the reference
    # multiplies by max_action, which is 1 on the paper's tasks.
    explore = TensorDictSequential(
        actor,
        AdditiveGaussianModule(spec=action_spec, sigma_init=1.0, sigma_end=1.0, std=expl_noise),
    )
    return actor, qvalue, explore


def evaluate(env, actor, episodes: int, max_steps: int) -> float:
    """Mean episode return of the extrinsic reward (the task's own score)."""
    import torch
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    returns = []
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        for _ in range(episodes):
            rollout = env.rollout(max_steps, actor, break_when_any_done=True)
            returns.append(rollout["next", "extrinsic_reward"].sum().item())
    return float(np.mean(returns))


def train_td3(args: argparse.Namespace):
    """Train TD3 as the options say; returns ``(result, actor, qvalue, eval_env)``.

    ``result`` is a plain dict (eval curve, score, Lipschitz constants); the trained
    actor and critic and the evaluation env are returned for analyses that need
    them (value maps, rollouts of the final policy).
    """
    import torch
    from torch import optim
    from torchrl.collectors import Collector
    from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
    from torchrl.objectives import SoftUpdate
    from torchrl.objectives.td3 import TD3Loss

    from lesr_torchrl import LipschitzMonitor, check_code, get_task, make_env, policy_key

    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    np.random.seed(args.seed)
    task = get_task(args.task)

    # The pair is validated once; the env loads it from the checked code text.
    checked, mode = None, "baseline"
    if args.code is not None:
        verdict = check_code(args.code.read_text(), task)
        if not verdict.accepted:
            raise SystemExit(f"{args.code} was rejected ({verdict.stage}): {verdict.reason}")
        checked, mode = verdict.checked, args.mode
    in_key = policy_key(mode)

    train_env = make_env(task, checked, mode=mode, seed=args.seed)
    eval_env = make_env(task, checked, mode=mode, seed=args.seed + 10_000)
    actor, qvalue, explore = make_td3_agent(train_env, in_key, args.hidden, args.expl_noise)

    loss_module = TD3Loss(
        actor_network=actor,
        qvalue_network=qvalue,
        num_qvalue_nets=2,
        action_spec=train_env.action_spec_unbatched,
        policy_noise=args.policy_noise,
        noise_clip=args.noise_clip,
        delay_actor=True,
        delay_qvalue=True,
    )
    loss_module.make_value_estimator(gamma=args.gamma)
    target_updater = SoftUpdate(loss_module, tau=args.tau)
    optim_actor = optim.Adam(loss_module.actor_network_params.flatten_keys().values(), lr=args.lr)
    optim_critic = optim.Adam(loss_module.qvalue_network_params.flatten_keys().values(), lr=args.lr)

    collector = Collector(
        train_env,
        explore,
        frames_per_batch=args.frames_per_batch,
        total_frames=args.steps,
        init_random_frames=args.random_steps,
    )
    # Per-dim constants of "source_state" ++ "lesr_features" against the extrinsic reward.
    monitor = LipschitzMonitor(names=[d.name for d in task.dims])
    monitor.attach(collector)
    buffer = TensorDictReplayBuffer(
        storage=LazyTensorStorage(args.buffer_size), batch_size=args.batch_size
    )

    max_steps = args.eval_max_steps or task.max_episode_steps or 1000
    curve: list[tuple[int, float]] = []
    frames, updates, next_eval, start = 0, 0, args.eval_every, time.time()
    for batch in collector:
        buffer.extend(batch.reshape(-1))
        frames += batch.numel()
        if frames >= args.random_steps:
            for _ in range(batch.numel()):  # one update per env step
                sample = buffer.sample()
                q_loss, _ = loss_module.value_loss(sample)
                optim_critic.zero_grad(set_to_none=True)
                q_loss.backward()
                optim_critic.step()
                updates += 1
                if updates % args.policy_delay == 0:
                    actor_loss, _ = loss_module.actor_loss(sample)
                    optim_actor.zero_grad(set_to_none=True)
                    actor_loss.backward()
                    optim_actor.step()
                    target_updater.step()
        if frames >= next_eval or frames >= args.steps:
            score = evaluate(eval_env, actor, args.eval_episodes, max_steps)
            curve.append((frames, score))
            print(
                f"step {frames:>8d}  eval {score:10.3f}  {frames / (time.time() - start):6.1f} steps/s"
            )
            next_eval += args.eval_every
    collector.shutdown()

    summary = monitor.summary()
    result = {
        "task": task.id,
        "mode": mode,
        "steps": frames,
        "updates": updates,
        "eval_curve": curve,
        "score": curve[-1][1] if curve else float("nan"),
        "lipschitz": [float(v) for v in summary["values"]],
        "lipschitz_names": list(summary["names"]),
        "source_dim": int(summary["source_dim"]),
        "wall_time_s": time.time() - start,
    }
    return result, actor, qvalue, eval_env


def main(argv: list[str] | None = None) -> dict:
    args = parse_args(argv)
    result, *_ = train_td3(args)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2))
    names = result["lipschitz_names"]
    if names:
        worst = int(np.argmax(result["lipschitz"]))
        print(f"largest Lipschitz constant: {names[worst]} = {result['lipschitz'][worst]:.4g}")
    print(f"final eval score {result['score']:.3f}")
    return result


if __name__ == "__main__":
    main()

"""TD3 throughput: our TorchRL loop against a plain PyTorch + gymnasium TD3 loop.

The plain loop below is written in the style of Fujimoto's reference implementation
(sfujim/TD3 ``main.py`` + ``TD3.py``: numpy replay buffer, ``select_action`` per
step, one ``train`` call per env step, same networks, batch and update ratio). Both
run on HalfCheetah-v5 with one torch thread; each round runs ``random`` uniform
steps, then ``learn`` steps with one update per step, and only the learning phase is
timed (env steps/s). Rounds are interleaved (plain, ours, ours stock, plain, ...) so
that load changes on the machine hit every contender alike; the figure is the
median over rounds. Evaluation is off in these rounds (``throughput_ratio``).

What a user waits for is the whole run: the random phase, the learning phase and the
evaluations. The whole-run rounds time both loops from start to end on one protocol
(``--whole-steps`` env steps of which ``--whole-random`` random, an evaluation of
``--whole-eval-episodes`` episodes every ``--whole-eval-every`` steps: by default the
paper's protocol at 1/20 scale, 50k steps, 25k random, 10 episodes every 5k; quick:
5k steps, 1k random, 10 episodes at the end, so that evaluation steps the env twice as
often as training as in the paper), interleaved plain, ours, plain, ...;
``whole_run_ratio`` is the plain loop's median wall time over ours (above 1: ours is
faster).

    python benchmarks/td3_throughput.py --quick --json benchmarks/results/td3_throughput.json

bf16 (``TrainConfig.precision="bf16-mixed"``): where the CPU runs bfloat16 natively
(AVX512-BF16 or AMX; ``lesr_torchrl.devices.check_hardware``), the update-only rounds
add TD3's fast update in bf16-mixed (``bf16_update_ratio``: its updates/s over the fp32
fast update's, in the same rounds) and the whole-run rounds add ours in bf16-mixed
(``bf16_whole_run_ratio``: the plain fp32 loop's wall time over it). Elsewhere both are
``null`` with the reason under ``bf16``; ``--bf16 on`` measures the update anyway (bfloat16
emulated: what bf16-mixed would cost on this CPU, which is why it is refused there).

``collection_ratio``: ours over plain, milliseconds per env step of collection with the
learning policy (``collect_rates``).

The headline (``whole_run_ratio``, then the learning-phase ratio) is printed last.
"""

from __future__ import annotations

import copy
import sys
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import at_least, fmt, given, markdown_table, median, parser, write_json  # noqa: E402

__all__ = ["collect_rates", "ours_td3", "plain_td3", "update_rates"]


# ---------------------------------------------------------------- the plain loop
class _Actor(nn.Module):
    def __init__(self, state_dim, action_dim, max_action):
        super().__init__()
        self.l1 = nn.Linear(state_dim, 256)
        self.l2 = nn.Linear(256, 256)
        self.l3 = nn.Linear(256, action_dim)
        self.max_action = max_action

    def forward(self, state):
        a = F.relu(self.l1(state))
        a = F.relu(self.l2(a))
        return self.max_action * torch.tanh(self.l3(a))


class _Critic(nn.Module):
    def __init__(self, state_dim, action_dim):
        super().__init__()
        self.l1 = nn.Linear(state_dim + action_dim, 256)
        self.l2 = nn.Linear(256, 256)
        self.l3 = nn.Linear(256, 1)
        self.l4 = nn.Linear(state_dim + action_dim, 256)
        self.l5 = nn.Linear(256, 256)
        self.l6 = nn.Linear(256, 1)

    def forward(self, state, action):
        sa = torch.cat([state, action], 1)
        q1 = self.l3(F.relu(self.l2(F.relu(self.l1(sa)))))
        q2 = self.l6(F.relu(self.l5(F.relu(self.l4(sa)))))
        return q1, q2

    def Q1(self, state, action):  # noqa: N802 (the reference's name)
        sa = torch.cat([state, action], 1)
        return self.l3(F.relu(self.l2(F.relu(self.l1(sa)))))


class _TD3:
    def __init__(self, state_dim, action_dim, max_action):
        self.actor = _Actor(state_dim, action_dim, max_action)
        self.actor_target = copy.deepcopy(self.actor)
        self.actor_optimizer = torch.optim.Adam(self.actor.parameters(), lr=3e-4)
        self.critic = _Critic(state_dim, action_dim)
        self.critic_target = copy.deepcopy(self.critic)
        self.critic_optimizer = torch.optim.Adam(self.critic.parameters(), lr=3e-4)
        self.max_action = max_action
        self.discount, self.tau = 0.99, 0.005
        self.policy_noise, self.noise_clip = 0.2 * max_action, 0.5 * max_action
        self.policy_freq = 2
        self.total_it = 0

    def select_action(self, state):
        state = torch.FloatTensor(state.reshape(1, -1))
        return self.actor(state).cpu().data.numpy().flatten()

    def train(self, rb, batch_size=256):
        self.total_it += 1
        state, action, next_state, reward, not_done = rb.sample(batch_size)
        with torch.no_grad():
            noise = (torch.randn_like(action) * self.policy_noise).clamp(
                -self.noise_clip, self.noise_clip
            )
            next_action = (self.actor_target(next_state) + noise).clamp(
                -self.max_action, self.max_action
            )
            target_q1, target_q2 = self.critic_target(next_state, next_action)
            target_q = reward + not_done * self.discount * torch.min(target_q1, target_q2)
        current_q1, current_q2 = self.critic(state, action)
        critic_loss = F.mse_loss(current_q1, target_q) + F.mse_loss(current_q2, target_q)
        self.critic_optimizer.zero_grad()
        critic_loss.backward()
        self.critic_optimizer.step()
        if self.total_it % self.policy_freq == 0:
            actor_loss = -self.critic.Q1(state, self.actor(state)).mean()
            self.actor_optimizer.zero_grad()
            actor_loss.backward()
            self.actor_optimizer.step()
            for p, tp in zip(
                self.critic.parameters(), self.critic_target.parameters(), strict=True
            ):
                tp.data.copy_(self.tau * p.data + (1 - self.tau) * tp.data)
            for p, tp in zip(self.actor.parameters(), self.actor_target.parameters(), strict=True):
                tp.data.copy_(self.tau * p.data + (1 - self.tau) * tp.data)


class _ReplayBuffer:
    def __init__(self, state_dim, action_dim, max_size):
        self.max_size, self.ptr, self.size = max_size, 0, 0
        self.state = np.zeros((max_size, state_dim))
        self.action = np.zeros((max_size, action_dim))
        self.next_state = np.zeros((max_size, state_dim))
        self.reward = np.zeros((max_size, 1))
        self.not_done = np.zeros((max_size, 1))

    def add(self, state, action, next_state, reward, done):
        i = self.ptr
        self.state[i], self.action[i], self.next_state[i] = state, action, next_state
        self.reward[i], self.not_done[i] = reward, 1.0 - done
        self.ptr = (self.ptr + 1) % self.max_size
        self.size = min(self.size + 1, self.max_size)

    def sample(self, batch_size):
        ind = np.random.randint(0, self.size, size=batch_size)
        return (
            torch.FloatTensor(self.state[ind]),
            torch.FloatTensor(self.action[ind]),
            torch.FloatTensor(self.next_state[ind]),
            torch.FloatTensor(self.reward[ind]),
            torch.FloatTensor(self.not_done[ind]),
        )


def _plain_eval(policy, env_id, seed, episodes):
    import gymnasium as gym

    env = gym.make(env_id)
    total = 0.0
    for k in range(episodes):
        state, _ = env.reset(seed=seed + 100 if k == 0 else None)
        done = False
        while not done:
            state, reward, term, trunc, _ = env.step(policy.select_action(np.array(state)))
            total += reward
            done = term or trunc
    env.close()
    return float(total / episodes)


def plain_td3(
    env_id: str = "HalfCheetah-v5",
    *,
    steps: int,
    random_steps: int,
    seed: int = 0,
    eval_every: int = 0,
    eval_episodes: int = 10,
) -> dict:
    """Fujimoto's TD3 loop on gymnasium; returns the learning-phase time and eval curve.

    Args:
        env_id: gymnasium id.
        steps: total env steps (random phase included).
        random_steps: uniform-random steps before learning (reference: 25e3).
        seed: seeds torch, numpy and the env (eval env: seed + 100).
        eval_every: steps between evaluations (0: none).
        eval_episodes: episodes per evaluation.
    """
    import gymnasium as gym

    env = gym.make(env_id)
    torch.manual_seed(seed)
    np.random.seed(seed)
    env.action_space.seed(seed)
    state_dim = env.observation_space.shape[0]
    action_dim = env.action_space.shape[0]
    max_action = float(env.action_space.high[0])
    policy = _TD3(state_dim, action_dim, max_action)
    rb = _ReplayBuffer(state_dim, action_dim, max(steps, 1))
    state, _ = env.reset(seed=seed)
    curve = []
    t_learn = None
    for t in range(steps):
        if t == random_steps:
            t_learn = time.perf_counter()
        if t < random_steps:
            action = env.action_space.sample()
        else:
            action = (
                policy.select_action(np.array(state))
                + np.random.normal(0, max_action * 0.1, size=action_dim)
            ).clip(-max_action, max_action)
        next_state, reward, term, trunc, _ = env.step(action)
        rb.add(state, action, next_state, reward, float(term))  # truncation bootstraps
        state = next_state
        if t >= random_steps:
            policy.train(rb, 256)
        if term or trunc:
            state, _ = env.reset()
        if eval_every and (t + 1) % eval_every == 0:
            curve.append((t + 1, _plain_eval(policy, env_id, seed, eval_episodes)))
    learn_s = time.perf_counter() - t_learn if t_learn is not None else float("nan")
    env.close()
    return {"learn_s": learn_s, "learn_steps": steps - random_steps, "eval_curve": curve}


# ---------------------------------------------------------------- ours
def ours_td3(
    task: str = "HalfCheetah-v5",
    *,
    steps: int,
    random_steps: int,
    seed: int = 0,
    eval_every: int = 0,
    eval_episodes: int = 10,
    **config,
) -> dict:
    """``lesr_torchrl.train.train`` on the baseline; times the learning phase the same way.

    Args:
        task: task id.
        steps: total env steps.
        random_steps: uniform-random steps before learning.
        seed: run seed.
        eval_every: steps between evaluations (0: none).
        eval_episodes: episodes per evaluation.
        **config: further ``TrainConfig`` fields (``loss``, ``frames_per_batch``, ...).
    """
    from lesr_torchrl.train import TrainConfig, train

    marks: dict[str, float] = {}

    def progress(step, total, _rate, _score):
        if step >= random_steps and "start" not in marks:
            marks["start"] = time.perf_counter()
            marks["start_step"] = step
        # train() reports once more after its closing evaluation, at the same step:
        # that report must not move the end mark (the plain loop evaluates nothing)
        if step > marks.get("end_step", -1):
            marks["end"] = time.perf_counter()
            marks["end_step"] = step

    cfg = TrainConfig(
        algo="td3",
        steps=steps,
        random_steps=random_steps,
        seed=seed,
        eval_every=eval_every,
        eval_episodes=eval_episodes,
        raise_errors=True,
        **config,
    )
    result = train(task, None, cfg, progress=progress)
    if result.status != "ok":
        raise RuntimeError(f"our TD3 run ended {result.status}: {result.error}")
    return {
        "learn_s": marks["end"] - marks["start"],
        "learn_steps": marks["end_step"] - marks["start_step"],
        "eval_curve": result.eval_curve,
        "score": result.score,
    }


def whole_run_times(
    rounds: int,
    *,
    steps: int,
    random_steps: int,
    eval_every: int,
    eval_episodes: int,
    bf16: bool = False,
) -> dict[str, list[float]]:
    """Wall seconds of whole runs (env construction, random phase, learning, every
    evaluation) of the plain loop and ours (and with ``bf16`` ours in bf16-mixed,
    ``ours_bf16``) on one protocol, rounds interleaved."""
    protocol = dict(
        steps=steps, random_steps=random_steps, eval_every=eval_every, eval_episodes=eval_episodes
    )
    runs = {
        "plain": lambda s: plain_td3(seed=s, **protocol),
        "ours": lambda s: ours_td3(seed=s, loss="fast", **protocol),
    }
    if bf16:
        runs["ours_bf16"] = lambda s: ours_td3(
            seed=s, loss="fast", precision="bf16-mixed", **protocol
        )
    times: dict[str, list[float]] = {k: [] for k in runs}
    for r in range(rounds):
        for name, fn in runs.items():
            start = time.perf_counter()
            out = fn(r)
            times[name].append(time.perf_counter() - start)
            print(
                f"whole run {r + 1}/{rounds}  {name}: {times[name][-1]:.1f} s "
                f"(final eval {out['eval_curve'][-1][1]:.1f})",
                flush=True,
            )
    return times


def collect_rates(rounds: int = 3, n: int = 2000) -> dict[str, float]:
    """Milliseconds per env step of collection alone (no updates), HalfCheetah-v5.

    ``plain``: gymnasium ``step`` + the reference ``select_action`` + Gaussian noise
    (numpy), as in the plain loop; ``ours``: the collector ``train()`` builds
    (``_make_collector``: a ``LeanCollector``, torchrl's ``Collector`` with the lean
    rollout) over ``make_env`` (the LESR chain in baseline mode) with the TD3
    exploration policy (``FastExplorationPolicy``), 50-step batches. Medians of
    interleaved rounds.
    """
    import gymnasium as gym

    from lesr_torchrl.objectives import make_td3
    from lesr_torchrl.train import _make_collector
    from lesr_torchrl.transforms import make_env, policy_key

    genv = gym.make("HalfCheetah-v5")
    plain = _TD3(17, 6, 1.0)
    env = make_env("HalfCheetah-v5", None, mode="baseline", seed=0)
    key = policy_key("baseline")
    parts = make_td3(env.observation_spec[key].shape[-1], env.action_spec, obs_key=key)

    def plain_run() -> float:
        state, _ = genv.reset(seed=0)
        t0 = time.perf_counter()
        for _ in range(n):
            action = (plain.select_action(np.array(state)) + np.random.normal(0, 0.1, 6)).clip(
                -1.0, 1.0
            )
            state, _r, term, trunc, _ = genv.step(action)
            if term or trunc:
                state, _ = genv.reset()
        return (time.perf_counter() - t0) / n * 1e3

    def ours_run() -> float:
        collector = _make_collector(env, parts.exploration_policy, 50, n, 0)
        t0 = time.perf_counter()
        for _ in collector:
            pass
        ms = (time.perf_counter() - t0) / n * 1e3
        collector.shutdown(close_env=False)  # the next round reuses the env
        return ms

    fns = {"plain": plain_run, "ours": ours_run}
    out: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(rounds):
        for k, fn in fns.items():
            out[k].append(fn())
    genv.close()
    env.close()
    return {k: median(v) for k, v in out.items()}


def update_rates(
    rounds: int = 3, n: int = 200, *, bf16: bool = False, bf16_n: int | None = None
) -> dict[str, float]:
    """Updates/s of one TD3 update alone (HalfCheetah sizes, batch 256, a filled buffer).

    ``plain``: the reference-style ``_TD3.train``; ``fast``: ``FastTD3Loss`` through
    ``TD3Parts.update_tensors`` with directly indexed storage; ``stock``: torchrl's
    ``TD3Loss`` + ``SoftUpdate`` + ``ReplayBuffer.sample``; with ``bf16``, ``fast_bf16``:
    the fast update in bf16-mixed (as ``TrainConfig.precision`` sets it), timed over
    ``bf16_n`` updates (default ``n``; fewer where bfloat16 is emulated). Medians of
    interleaved rounds.
    """
    from tensordict import TensorDict
    from torchrl.data import Bounded, LazyTensorStorage, ReplayBuffer

    from lesr_torchrl.objectives import make_td3

    d, a, size = 17, 6, 20_000
    g = torch.Generator().manual_seed(0)
    data = TensorDict(
        {
            "obs": torch.randn(size, d, generator=g),
            "action": torch.rand(size, a, generator=g) * 2 - 1,
            "next": {
                "obs": torch.randn(size, d, generator=g),
                "reward": torch.randn(size, 1, generator=g),
                "terminated": torch.zeros(size, 1, dtype=torch.bool),
                "done": torch.zeros(size, 1, dtype=torch.bool),
            },
        },
        [size],
    )
    rb = ReplayBuffer(storage=LazyTensorStorage(size), batch_size=256)
    rb.extend(data)
    plain_rb = _ReplayBuffer(d, a, size)
    plain_rb.state[:] = data["obs"].numpy()
    plain_rb.action[:] = data["action"].numpy()
    plain_rb.next_state[:] = data["next", "obs"].numpy()
    plain_rb.reward[:] = data["next", "reward"].numpy()
    plain_rb.not_done[:] = 1.0
    plain_rb.size = size
    plain = _TD3(d, a, 1.0)
    spec = Bounded(-1.0, 1.0, shape=(a,))
    fast = make_td3(d, spec, obs_key="obs", loss="fast")
    stock = make_td3(d, spec, obs_key="obs", loss="stock")
    tensors = [data.get(k) for k in ("obs", "action", ("next", "reward"), ("next", "obs"))]
    tensors.append(data.get(("next", "terminated")))
    count = {"fast": 0, "stock": 0}

    def fast_step():
        count["fast"] += 1
        idx = torch.randint(0, size, (256,))
        fast.update_tensors(*(t[idx] for t in tensors), update_actor=count["fast"] % 2 == 0)

    def stock_step():
        count["stock"] += 1
        stock.update(rb.sample(), update_actor=count["stock"] % 2 == 0)

    fns = {"plain": lambda: plain.train(plain_rb), "fast": fast_step, "stock": stock_step}
    if bf16:
        fast_bf16 = make_td3(d, spec, obs_key="obs", loss="fast")
        fast_bf16.loss.autocast_dtype = torch.bfloat16  # what precision="bf16-mixed" sets
        count["fast_bf16"] = 0

        def bf16_step():
            count["fast_bf16"] += 1
            idx = torch.randint(0, size, (256,))
            fast_bf16.update_tensors(
                *(t[idx] for t in tensors), update_actor=count["fast_bf16"] % 2 == 0
            )

        fns["fast_bf16"] = bf16_step
    rates: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(rounds):
        for k, fn in fns.items():
            m = bf16_n if k == "fast_bf16" and bf16_n else n
            for _ in range(min(10, m)):
                fn()
            t0 = time.perf_counter()
            for _ in range(m):
                fn()
            rates[k].append(m / (time.perf_counter() - t0))
    return {k: median(v) for k, v in rates.items()}


def main(argv=None) -> int:
    p = parser(__doc__.splitlines()[0])
    p.add_argument(
        "--rounds", type=int, default=None, help="interleaved rounds (quick: 3, full: 5)"
    )
    p.add_argument("--learn-steps", type=int, default=None, help="timed steps per round")
    p.add_argument("--random-steps", type=int, default=1000, help="untimed random steps per round")
    p.add_argument("--no-stock", action="store_true", help="skip the stock TD3Loss contender")
    p.add_argument("--no-updates", action="store_true", help="skip the update-only measurement")
    p.add_argument("--no-whole", action="store_true", help="skip the whole-run rounds")
    p.add_argument("--whole-steps", type=int, default=None, help="whole run: env steps")
    p.add_argument("--whole-random", type=int, default=None, help="whole run: random steps")
    p.add_argument(
        "--whole-eval-every", type=int, default=None, help="whole run: steps between evals"
    )
    p.add_argument(
        "--whole-eval-episodes", type=int, default=10, help="whole run: episodes per eval"
    )
    p.add_argument(
        "--whole-rounds", type=int, default=None, help="whole run: rounds (quick: 2, full: 3)"
    )
    p.add_argument(
        "--bf16",
        choices=("auto", "on", "off"),
        default="auto",
        help="bf16-mixed contenders: auto (where the CPU has native bfloat16), on (the "
        "update also where it is emulated), off",
    )
    args = p.parse_args(argv)

    rounds = given(args.rounds, 3 if args.quick else 5)
    learn = given(args.learn_steps, 1000 if args.quick else 5000)
    protocol = {
        "steps": given(args.whole_steps, 5000 if args.quick else 50_000),
        "random_steps": given(args.whole_random, 1000 if args.quick else 25_000),
        "eval_every": given(args.whole_eval_every, 5000),
        "eval_episodes": args.whole_eval_episodes,
    }
    whole_rounds = given(args.whole_rounds, 2 if args.quick else 3)
    checks = [("--rounds", rounds, 1), ("--learn-steps", learn, 1), ("--random-steps", args.random_steps, 0),
              ("--whole-steps", protocol["steps"], 1), ("--whole-random", protocol["random_steps"], 0),
              ("--whole-eval-every", protocol["eval_every"], 1), ("--whole-eval-episodes", protocol["eval_episodes"], 1),
              ("--whole-rounds", whole_rounds, 1)]  # fmt: skip
    at_least(p, checks)
    if protocol["random_steps"] >= protocol["steps"]:
        p.error("--whole-random must be below --whole-steps (the run needs a learning phase)")
    torch.set_num_threads(1)
    from lesr_torchrl.devices import check_hardware

    try:
        check_hardware("cpu", "bf16-mixed")
        bf16_reason = None
    except ValueError as err:
        bf16_reason = str(err)
    bf16_updates = args.bf16 == "on" or (args.bf16 == "auto" and bf16_reason is None)
    bf16_whole = args.bf16 != "off" and bf16_reason is None
    contenders = {
        "plain PyTorch + gymnasium (reference style)": lambda s: plain_td3(
            steps=args.random_steps + learn, random_steps=args.random_steps, seed=s
        ),
        "ours (loss=fast)": lambda s: ours_td3(
            steps=args.random_steps + learn,
            random_steps=args.random_steps,
            seed=s,
            loss="fast",
            eval_episodes=1,
        ),
    }
    if not args.no_stock:
        contenders["ours (loss=stock, torchrl TD3Loss unchanged)"] = lambda s: ours_td3(
            steps=args.random_steps + learn,
            random_steps=args.random_steps,
            seed=s,
            loss="stock",
            eval_episodes=1,
        )
    rates: dict[str, list[float]] = {k: [] for k in contenders}
    for r in range(rounds):
        for name, fn in contenders.items():
            out = fn(r)
            rates[name].append(out["learn_steps"] / out["learn_s"])
            print(f"round {r + 1}/{rounds}  {name}: {rates[name][-1]:.1f} steps/s", flush=True)
    updates = collect = None
    if not args.no_updates:
        updates = update_rates(
            rounds=rounds, bf16=bf16_updates, bf16_n=None if bf16_reason is None else 20
        )
        print(
            "update only (updates/s): "
            + ", ".join(f"{k} {v:.1f} ({v / updates['plain']:.2f}x)" for k, v in updates.items()),
            flush=True,
        )
        collect = collect_rates(rounds=rounds)
        print(
            "collection only (ms per env step, no updates): "
            + ", ".join(f"{k} {v:.3f}" for k, v in collect.items())
            + f"; collection_ratio (ours / plain) {collect['ours'] / collect['plain']:.2f}",
            flush=True,
        )
    whole = None
    if not args.no_whole:
        whole = whole_run_times(whole_rounds, **protocol, bf16=bf16_whole)
    med = {k: median(v) for k, v in rates.items()}
    names = list(contenders)
    plain = med[names[0]]
    rows = [[k, fmt(v), fmt(v / plain)] for k, v in med.items()]
    print()
    print(markdown_table(["loop", "env steps/s (median)", "vs plain"], rows))
    ratio = med["ours (loss=fast)"] / plain
    bf16_update_ratio = (
        updates["fast_bf16"] / updates["fast"] if updates and "fast_bf16" in updates else None
    )
    bf16_whole_run_ratio = (
        median(whole["plain"]) / median(whole["ours_bf16"])
        if whole and "ours_bf16" in whole
        else None
    )
    write_json(
        args.json,
        {
            "env": "HalfCheetah-v5",
            "rounds": rounds,
            "learn_steps_per_round": learn,
            "random_steps_per_round": args.random_steps,
            "torch_threads": 1,
            "steps_per_s": rates,
            "median_steps_per_s": med,
            "update_only_per_s": updates,
            "collect_only_ms_per_step": collect,
            "collection_ratio": collect["ours"] / collect["plain"] if collect else None,
            "throughput_ratio": ratio,
            "stock_ratio": med.get(names[-1], float("nan")) / plain if len(names) > 2 else None,
            "whole_run_protocol": protocol if whole else None,
            "whole_run_s": whole,
            "whole_run_median_s": {k: median(v) for k, v in whole.items()} if whole else None,
            "whole_run_ratio": median(whole["plain"]) / median(whole["ours"]) if whole else None,
            "bf16": {
                "native": bf16_reason is None,
                "reason": bf16_reason,
                "update_measured": bool(updates and "fast_bf16" in updates),
                "whole_run_measured": bool(whole and "ours_bf16" in whole),
            },
            "bf16_update_ratio": bf16_update_ratio,
            "bf16_whole_run_ratio": bf16_whole_run_ratio,
        },
    )
    if collect:
        print(
            f"\ncollection_ratio (ours / plain, ms per env step): {collect['ours'] / collect['plain']:.3f}"
        )
    if bf16_update_ratio is not None:
        emulated = "" if bf16_reason is None else " (bfloat16 emulated on this CPU)"
        print(f"bf16_update_ratio (bf16-mixed / fp32 updates/s){emulated}: {bf16_update_ratio:.3f}")
    if bf16_whole_run_ratio is not None:
        print(
            f"bf16_whole_run_ratio (plain fp32 / ours bf16-mixed, wall time): {bf16_whole_run_ratio:.3f}"
        )
    if bf16_reason is not None:
        print(f"bf16-mixed not measured as a whole run: {bf16_reason}")
    print(f"\nthroughput_ratio (ours / plain, env steps/s while learning): {ratio:.3f}")
    if whole:
        print(
            f"whole_run_ratio (plain / ours, wall time of a whole run: "
            f"{protocol['steps']} steps, {protocol['random_steps']} random, "
            f"{protocol['eval_episodes']} episodes every {protocol['eval_every']}): "
            f"{median(whole['plain']) / median(whole['ours']):.3f}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())

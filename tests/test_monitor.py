"""Tests of the Lipschitz feedback: per-dimension constants against brute force, soft
update, trajectories split across batches and interleaved across envs, the discounted
return mode, the dataset constant and the spectral bound.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from lesr_torchrl.monitor import (
    LipschitzMonitor,
    dataset_lipschitz,
    discounted_returns,
    spectral_norm_bound,
    trajectory_lipschitz,
)

__all__: list[str] = []


def brute_force(x: np.ndarray, r: np.ndarray, eps: float) -> np.ndarray:
    """max over all pairs (j != k) of |r_j - r_k| / (|x_j - x_k| + eps), per dim."""
    t, d = x.shape
    out = np.zeros(d)
    for i in range(d):
        for j, k in itertools.combinations(range(t), 2):
            gap = abs(x[j, i] - x[k, i])
            diff = abs(r[j] - r[k])
            if eps == 0 and gap == 0:
                value = np.inf if diff > 0 else 0.0
            else:
                value = diff / (gap + eps)
            out[i] = max(out[i], value)
    return out


def sorted_consecutive(x: np.ndarray, r: np.ndarray, eps: float) -> np.ndarray:
    """The design formula, literally, for data without ties."""
    out = []
    for i in range(x.shape[1]):
        order = np.argsort(x[:, i])
        xs, rs = x[order, i], r[order]
        out.append(np.max(np.abs(np.diff(rs)) / (np.abs(np.diff(xs)) + eps)))
    return np.array(out)


@pytest.mark.parametrize("seed", range(4))
def test_matches_all_pairs_without_ties(seed):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(40, 5))
    r = rng.normal(size=40)
    got = trajectory_lipschitz(torch.tensor(x), torch.tensor(r), eps=0.0).numpy()
    np.testing.assert_allclose(got, brute_force(x, r, 0.0), rtol=1e-12)
    np.testing.assert_allclose(got, sorted_consecutive(x, r, 0.0), rtol=1e-12)
    # With eps the all-pairs value can only exceed the consecutive one by ~eps / gap.
    got = trajectory_lipschitz(torch.tensor(x), torch.tensor(r), eps=1e-6).numpy()
    np.testing.assert_allclose(got, brute_force(x, r, 1e-6), rtol=1e-4)
    np.testing.assert_allclose(got, sorted_consecutive(x, r, 1e-6), rtol=1e-12)


@pytest.mark.parametrize("seed", range(4))
def test_matches_all_pairs_with_ties(seed):
    rng = np.random.default_rng(seed)
    # Few distinct values per dim: many ties, some with different rewards.
    x = rng.integers(0, 5, size=(30, 4)).astype(float)
    x[:, 3] = 2.0  # a constant dimension: one tie group
    r = rng.integers(0, 3, size=30).astype(float)
    for eps in (1e-3, 0.5):
        got = trajectory_lipschitz(torch.tensor(x), torch.tensor(r), eps=eps).numpy()
        np.testing.assert_allclose(got, brute_force(x, r, eps), rtol=1e-12)
    # A constant dimension: the reward spread over eps.
    assert got[3] == pytest.approx((r.max() - r.min()) / 0.5)
    # Independent of the order of the trajectory (ties in any order).
    perm = rng.permutation(30)
    again = trajectory_lipschitz(torch.tensor(x[perm]), torch.tensor(r[perm]), eps=0.5)
    np.testing.assert_array_equal(again.numpy(), got)


def test_hand_computed():
    x = torch.tensor([[0.0, 1.0], [1.0, 1.0], [3.0, 1.0]])
    r = torch.tensor([0.0, 2.0, 3.0])
    got = trajectory_lipschitz(x, r, eps=0.1)
    # dim 0: gaps 1 and 2 -> max(2 / 1.1, 1 / 2.1); dim 1: one tie group -> 3 / 0.1.
    np.testing.assert_allclose(got.numpy(), [2 / 1.1, 3 / 0.1])
    assert trajectory_lipschitz(x[:1], r[:1]).tolist() == [0.0, 0.0]


def test_discounted_returns_brute_force():
    rng = np.random.default_rng(0)
    r = rng.normal(size=700)
    for gamma in (0.99, 0.5, 1.0):
        expected = np.array([sum(gamma**j * r[t + j] for j in range(700 - t)) for t in range(700)])
        got = discounted_returns(torch.tensor(r), gamma).numpy()
        np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-9)


def _batch(states, rewards, dones, traj=None, features=None):
    """A collector-like batch: root state s_t, ("next", ...) reward and done."""
    lead = rewards.shape
    fields = {
        "source_state": torch.as_tensor(states, dtype=torch.float32),
        "next": {
            "extrinsic_reward": torch.as_tensor(rewards, dtype=torch.float32).unsqueeze(-1),
            "done": torch.as_tensor(dones).unsqueeze(-1),
            "truncated": torch.zeros(*lead, 1, dtype=torch.bool),
        },
    }
    if features is not None:
        fields["lesr_features"] = torch.as_tensor(features, dtype=torch.float32)
    if traj is not None:
        fields["collector"] = {"traj_ids": torch.as_tensor(traj)}
    return TensorDict(fields, batch_size=lead)


def _lip(states, rewards, eps):
    return trajectory_lipschitz(
        torch.as_tensor(states, dtype=torch.float32),
        torch.as_tensor(rewards, dtype=torch.float32),
        eps=eps,
    )


def test_soft_update_and_split_trajectories():
    rng = np.random.default_rng(1)
    lengths = [7, 5, 9]
    trajs = [(rng.normal(size=(n, 3)), rng.normal(size=n)) for n in lengths]
    states = np.concatenate([s for s, _ in trajs])
    rewards = np.concatenate([r for _, r in trajs])
    dones = np.zeros(len(rewards), dtype=bool)
    dones[np.cumsum(lengths) - 1] = True
    traj = np.repeat(np.arange(3), lengths)
    # Cut the stream into batches of 4 steps: trajectories span batch boundaries.
    monitor = LipschitzMonitor(tau=0.7, eps=1e-3)
    for start in range(0, len(rewards), 4):
        sl = slice(start, start + 4)
        monitor.update(_batch(states[sl], rewards[sl], dones[sl], traj[sl]))
    c = [_lip(s, r, 1e-3) for s, r in trajs]
    expected = 0.7 * (0.7 * c[0] + 0.3 * c[1]) + 0.3 * c[2]
    assert monitor.n_trajectories == 3
    torch.testing.assert_close(monitor.values, expected)


def test_incomplete_trajectories_do_not_count():
    monitor = LipschitzMonitor()
    states = np.arange(12, dtype=float).reshape(6, 2)
    rewards = np.arange(6, dtype=float) ** 2
    monitor.update(_batch(states, rewards, np.zeros(6, dtype=bool)))
    assert monitor.values is None and monitor.summary()["values"] == []
    # A collector reset (new traj id without done) drops the cut trajectory.
    monitor.update(_batch(states, rewards, [False] * 5 + [True], traj=[3] * 6))
    assert monitor.n_trajectories == 1
    torch.testing.assert_close(monitor.values, _lip(states, rewards, monitor.eps))


def test_interleaved_envs_and_features():
    """[N, T] batches: each env's stream is its own sequence of trajectories."""
    rng = np.random.default_rng(2)
    n_env, t = 2, 6
    states = rng.normal(size=(n_env, 2 * t, 2))
    feats = rng.normal(size=(n_env, 2 * t, 1))
    rewards = rng.normal(size=(n_env, 2 * t))
    dones = np.zeros((n_env, 2 * t), dtype=bool)
    dones[0, [3, 11]] = True  # env 0: trajectories [0..3], [4..11]
    dones[1, [8]] = True  # env 1: [0..8], then an unfinished one
    monitor = LipschitzMonitor(tau=0.5, eps=1e-4, names=["a", "b"])
    for half in (slice(0, t), slice(t, 2 * t)):
        monitor.update(
            _batch(states[:, half], rewards[:, half], dones[:, half], features=feats[:, half])
        )
    joint = np.concatenate([states, feats], -1)
    c_first = [_lip(joint[0, :4], rewards[0, :4], 1e-4), _lip(joint[1, :9], rewards[1, :9], 1e-4)]
    c_last = _lip(joint[0, 4:], rewards[0, 4:], 1e-4)
    # Order of completion: batch 1 completes env 0's first; batch 2 env 0's second, env 1's.
    expected = 0.5 * (0.5 * c_first[0] + 0.5 * c_last) + 0.5 * c_first[1]
    assert monitor.n_trajectories == 3
    torch.testing.assert_close(monitor.values, expected)
    summary = monitor.summary()
    assert summary["names"] == ["a", "b", "feature_0"]
    assert summary["source_dim"] == 2 and summary["mode"] == "reward"


def test_return_mode_and_state_dict():
    rng = np.random.default_rng(3)
    states, rewards = rng.normal(size=(10, 2)), rng.normal(size=10)
    dones = np.zeros(10, dtype=bool)
    dones[-1] = True
    monitor = LipschitzMonitor(mode="return", gamma=0.9)
    monitor.update(_batch(states, rewards, dones))
    returns = discounted_returns(torch.tensor(rewards, dtype=torch.float32), 0.9)
    torch.testing.assert_close(
        monitor.values, trajectory_lipschitz(torch.tensor(states, dtype=torch.float32), returns)
    )
    restored = LipschitzMonitor(mode="return", gamma=0.9)
    restored.load_state_dict(monitor.state_dict())
    a, b = restored.summary(), monitor.summary()
    assert np.isnan(a.pop("spectral_norm")) and np.isnan(b.pop("spectral_norm"))
    assert a == b and a["n_trajectories"] == 1
    with pytest.raises(ValueError, match="mode"):
        LipschitzMonitor().load_state_dict(monitor.state_dict())


def test_spectral_bound_matches_matrix_norm():
    torch.manual_seed(0)
    critic = torch.nn.Sequential(
        torch.nn.Linear(6, 16),
        torch.nn.ReLU(),
        torch.nn.Linear(16, 16),
        torch.nn.ReLU(),
        torch.nn.Linear(16, 1),
    )
    expected = 1.0
    for layer in critic:
        if isinstance(layer, torch.nn.Linear):
            expected *= torch.linalg.matrix_norm(layer.weight.double(), ord=2).item()
            # Against the largest singular value from an SVD too.
            s_max = torch.linalg.svdvals(layer.weight.double())[0].item()
            assert s_max == pytest.approx(
                torch.linalg.matrix_norm(layer.weight.double(), ord=2).item()
            )
    assert spectral_norm_bound(critic) == pytest.approx(expected, rel=1e-12)
    # It bounds the network's slope between random inputs.
    x1, x2 = torch.randn(200, 6), torch.randn(200, 6)
    with torch.no_grad():
        slope = (critic(x1) - critic(x2)).abs().squeeze(-1) / (x1 - x2).norm(dim=-1)
    assert slope.max().item() <= expected
    monitor = LipschitzMonitor(mode="spectral", critic=critic)
    assert monitor.summary()["spectral_norm"] == pytest.approx(expected, rel=1e-12)
    assert np.isnan(LipschitzMonitor(mode="spectral").summary()["spectral_norm"])
    with pytest.raises(ValueError, match="Linear"):
        spectral_norm_bound(torch.nn.ReLU())


def test_dataset_lipschitz_exact_and_nearest_neighbour():
    rng = np.random.default_rng(4)
    x = rng.normal(size=(300, 3))
    y = np.sin(x).sum(1)
    dx = np.linalg.norm(x[:, None] - x[None], axis=-1)
    dy = np.abs(y[:, None] - y[None])
    expected = np.max(np.where(dx > 0, dy / np.where(dx > 0, dx, 1), 0))
    assert dataset_lipschitz(x, y, chunk=64) == pytest.approx(expected, rel=1e-12)
    # The neighbour estimate is a lower bound, and close for a smooth map.
    approx = dataset_lipschitz(x, y, exact_max=10, k=10, neighbours="torch")
    assert approx <= expected + 1e-12 and approx >= 0.8 * expected
    # Brute-force k nearest neighbours give the same estimate.
    dist = np.where(np.eye(300, dtype=bool), np.inf, dx)
    knn = np.argsort(dist, axis=1)[:, :10]
    rows = np.arange(300)[:, None]
    assert approx == pytest.approx(np.max(dy[rows, knn] / dx[rows, knn]), rel=1e-12)
    try:
        import sklearn  # noqa: F401
    except ImportError:
        pass
    else:
        assert dataset_lipschitz(x, y, exact_max=10, neighbours="sklearn") == pytest.approx(approx)
    # Duplicated points are left out rather than dividing by zero.
    assert np.isfinite(dataset_lipschitz(np.vstack([x, x[:5]]), np.concatenate([y, y[:5] + 1])))


def test_padded_split_trajectories_use_the_mask():
    rng = np.random.default_rng(5)
    states, rewards = rng.normal(size=(2, 6, 2)), rng.normal(size=(2, 6))
    dones = np.zeros((2, 6), dtype=bool)
    dones[0, 3] = dones[1, 5] = True  # row 0: 4 valid steps then padding
    batch = _batch(states, rewards, dones, traj=[[0] * 6, [1] * 6])
    batch["collector", "mask"] = torch.tensor([[True] * 4 + [False] * 2, [True] * 6])
    monitor = LipschitzMonitor(tau=0.5)
    assert monitor.update(batch) == 2
    expected = 0.5 * _lip(states[0, :4], rewards[0, :4], monitor.eps) + 0.5 * _lip(
        states[1], rewards[1], monitor.eps
    )
    torch.testing.assert_close(monitor.values, expected)

"""Tests of the algorithm builders: the fast TD3 path equals torchrl's stock TD3Loss,
the TD3 target equals a hand computation, SAC/PPO pieces compute what they claim."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.data import Bounded
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import AdditiveGaussianModule
from torchrl.objectives import SoftUpdate, TD3Loss

from lesr_torchrl.objectives import (
    FastGaussianNoise,
    FastTD3Loss,
    ForeachSoftUpdate,
    RunningNorm,
    make_ppo,
    make_sac,
    make_td3,
)
from lesr_torchrl.objectives._nets import DirectWriteModule

__all__: list[str] = []

D, A, B = 5, 2, 32


def _batch(seed: int = 0, low: float = -1.0, high: float = 1.0) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    terminated = torch.rand(B, 1, generator=g) < 0.3
    truncated = (torch.rand(B, 1, generator=g) < 0.3) & ~terminated
    return TensorDict(
        {
            "obs": torch.randn(B, D, generator=g),
            "action": low + (high - low) * torch.rand(B, A, generator=g),
            "next": {
                "obs": torch.randn(B, D, generator=g),
                "reward": torch.randn(B, 1, generator=g),
                "terminated": terminated,
                "truncated": truncated,
                "done": terminated | truncated,
            },
        },
        [B],
    )


def _pair(low=-1.0, high=1.0, hidden=(16, 16)):
    spec = Bounded(low, high, shape=(A,))
    torch.manual_seed(0)
    fast = make_td3(D, spec, obs_key="obs", hidden=hidden, loss="fast")
    stock = make_td3(D, spec, obs_key="obs", hidden=hidden, loss="stock")
    stock.loss.load_state_dict(fast.loss.state_dict())
    assert type(stock.loss) is TD3Loss and type(fast.loss) is FastTD3Loss
    return fast, stock


def _losses_and_grads(parts, td, seed):
    loss = parts.loss
    q_params = list(loss.qvalue_network_params.values(True, True))
    a_params = [p for p in loss.actor_network_params.values(True, True) if p.requires_grad]
    torch.manual_seed(seed)  # the target-policy noise comes from the global RNG
    q_loss, _ = loss.value_loss(td.clone())
    a_loss, _ = loss.actor_loss(td.clone())
    q_grads = torch.autograd.grad(q_loss, q_params)
    a_grads = torch.autograd.grad(a_loss, a_params, allow_unused=True)
    # the actor loss must not reach the critic's parameters (the stock one detaches them)
    a_on_q = torch.autograd.grad(loss.actor_loss(td.clone())[0], q_params, allow_unused=True)
    return q_loss, a_loss, q_grads, a_grads, a_on_q


@pytest.mark.parametrize("bounds", [(-1.0, 1.0), (-0.4, 0.4)])
def test_fast_td3_loss_equals_stock_values_and_gradients(bounds):
    fast, stock = _pair(*bounds)
    td = _batch(1, *bounds)
    f = _losses_and_grads(fast, td, seed=3)
    s = _losses_and_grads(stock, td, seed=3)
    torch.testing.assert_close(f[0], s[0], rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(f[1], s[1], rtol=1e-5, atol=1e-6)
    for gf, gs in zip(f[2], s[2], strict=True):
        torch.testing.assert_close(gf, gs, rtol=1e-4, atol=1e-6)
    for gf, gs in zip(f[3], s[3], strict=True):
        torch.testing.assert_close(gf, gs, rtol=1e-4, atol=1e-6)
    assert all(g is None for g in f[4]) and all(g is None for g in s[4])
    # the noise scale follows the reference: policy_noise * max_action
    assert fast.loss.policy_noise == pytest.approx(0.2 * bounds[1])


def test_fast_and_stock_training_stay_equal_over_updates():
    fast, stock = _pair()
    for it in range(1, 7):
        td = _batch(10 + it)
        torch.manual_seed(it)
        qf, af = fast.update(td.clone(), update_actor=it % 2 == 0)
        torch.manual_seed(it)
        qs, as_ = stock.update(td.clone(), update_actor=it % 2 == 0)
        assert qf == pytest.approx(qs, rel=1e-4)
        assert (af != af and as_ != as_) or af == pytest.approx(as_, rel=1e-4)
    for (k, a), (k2, b) in zip(
        fast.loss.state_dict().items(), stock.loss.state_dict().items(), strict=True
    ):
        assert k == k2
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6)


def test_update_tensors_equals_update_from_tensordict():
    spec = Bounded(-1.0, 1.0, shape=(A,))
    torch.manual_seed(0)
    a = make_td3(D, spec, obs_key="obs", hidden=(8,))
    b = make_td3(D, spec, obs_key="obs", hidden=(8,))
    b.loss.load_state_dict(a.loss.state_dict())
    td = _batch(4)
    torch.manual_seed(5)
    ra = a.update(td, update_actor=True)
    torch.manual_seed(5)
    n = td["next"]
    rb = b.update_tensors(
        td["obs"], td["action"], n["reward"], n["obs"], n["terminated"], update_actor=True
    )
    assert ra == rb


def test_td3_target_matches_hand_computation():
    """y = r + gamma * (1 - terminated) * min_j Q'_j(s', clip(pi'(s') + clip(eps)))."""
    fast, stock = _pair(hidden=(4,))
    td = _batch(7)
    loss = stock.loss
    torch.manual_seed(11)
    _, meta = loss.value_loss(td.clone())
    torch.manual_seed(11)
    noise = (torch.randn(B, A) * 0.2).clamp(-0.5, 0.5).numpy().astype(np.float64)

    def np_params(params, prefix):
        return {k: v.detach().numpy().astype(np.float64) for k, v in params.items(True, True)}

    ta = np_params(loss.target_actor_network_params, ())
    tq = np_params(loss.target_qvalue_network_params, ())
    s2 = td["next", "obs"].numpy().astype(np.float64)
    h = np.maximum(s2 @ ta[("module", "0", "0", "weight")].T + ta[("module", "0", "0", "bias")], 0)
    pre = h @ ta[("module", "0", "2", "weight")].T + ta[("module", "0", "2", "bias")]
    a2 = np.clip(np.tanh(pre) + noise, -1.0, 1.0)
    sa = np.concatenate([s2, a2], 1)
    qs = []
    for j in range(2):
        hq = np.maximum(sa @ tq[("module", "0", "weight")][j].T + tq[("module", "0", "bias")][j], 0)
        qs.append(hq @ tq[("module", "2", "weight")][j].T + tq[("module", "2", "bias")][j])
    q_next = np.minimum(qs[0], qs[1])[:, 0]
    r = td["next", "reward"].numpy()[:, 0]
    term = td["next", "terminated"].numpy()[:, 0]
    y = r + 0.99 * (1.0 - term) * q_next
    np.testing.assert_allclose(meta["target_value"].numpy(), y, rtol=1e-5, atol=1e-5)
    # terminated rows do not bootstrap, truncated rows do
    assert term.any() and td["next", "truncated"].any()
    np.testing.assert_allclose(y[term], r[term], rtol=0, atol=1e-7)
    trunc = td["next", "truncated"].numpy()[:, 0]
    assert np.all(np.abs(y[trunc] - r[trunc]) > 0)
    # the fast loss is sum_j mean((Q_j(s, a) - y)^2) with the same y
    q = []
    qp = np_params(loss.qvalue_network_params, ())
    sa = np.concatenate([td["obs"].numpy(), td["action"].numpy()], 1).astype(np.float64)
    for j in range(2):
        hq = np.maximum(sa @ qp[("module", "0", "weight")][j].T + qp[("module", "0", "bias")][j], 0)
        q.append((hq @ qp[("module", "2", "weight")][j].T + qp[("module", "2", "bias")][j])[:, 0])
    expected = sum(np.mean((qj - y) ** 2) for qj in q)
    torch.manual_seed(11)
    value = fast.loss.value_loss(td.clone())[0].item()
    assert value == pytest.approx(expected, rel=1e-5)


def test_foreach_soft_update_equals_stock():
    fast, stock = _pair()
    with torch.no_grad():
        for params in (fast.loss.actor_network_params, fast.loss.qvalue_network_params):
            for p in params.values(True, True):
                p.add_(0.5)
    stock.loss.load_state_dict(fast.loss.state_dict())
    assert isinstance(fast.target_updater, ForeachSoftUpdate)
    assert type(stock.target_updater) is SoftUpdate
    for _ in range(3):
        fast.target_updater.step()
        stock.target_updater.step()
    for (k, a), (_, b) in zip(
        fast.loss.state_dict().items(), stock.loss.state_dict().items(), strict=True
    ):
        assert torch.equal(a, b), k
    # and it moved the targets by tau towards the sources
    key = ("module", "0", "0", "bias")
    src = fast.loss.actor_network_params.get(key).detach()
    tgt = fast.loss.target_actor_network_params.get(key)
    expected_gap = 0.5 * (1 - 0.005) ** 3
    torch.testing.assert_close(src - tgt, torch.full_like(src, expected_gap), rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("low, high", [(-1.0, 1.0), (-0.4, 2.0)])
def test_fast_exploration_noise_equals_stock(low, high):
    fast, stock = _pair(low, high)
    fast_noise, stock_noise = fast.exploration_policy[1], stock.exploration_policy[1]
    assert type(fast_noise) is FastGaussianNoise and type(stock_noise) is AdditiveGaussianModule
    # actions near and beyond the bounds, so that the clamp matters on both sides
    action = torch.linspace(low - 0.3, high + 0.3, 64 * A).reshape(64, A)
    with set_exploration_type(ExplorationType.RANDOM):
        outs = []
        for module in (fast_noise, stock_noise):
            torch.manual_seed(3)
            outs.append(module(TensorDict(action=action.clone(), batch_size=[64]))["action"])
    assert torch.equal(outs[0], outs[1])
    assert outs[0].min() == low and outs[0].max() == high  # clamped
    inside = (action > low + 0.35) & (action < high - 0.35)
    assert 0.05 < (outs[0] - action)[inside].std() < 0.2 * (high - low)  # std 0.1 * max_action
    # the deterministic policy adds no noise, like the stock module
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        td = TensorDict(action=action.clone(), batch_size=[64])
        assert torch.equal(fast_noise(td)["action"], action)


def test_fast_loss_refuses_other_architectures():
    actor = TensorDictModule(
        nn.Sequential(nn.Linear(D, 8), nn.ELU(), nn.Linear(8, A)),
        in_keys=["obs"],
        out_keys=["action"],
    )
    critic = TensorDictModule(
        nn.Sequential(nn.Linear(D + A, 8), nn.ReLU(), nn.Linear(8, 1)),
        in_keys=["obs", "action"],
        out_keys=["state_action_value"],
    )
    with pytest.raises(TypeError, match="loss='stock'"):
        FastTD3Loss(actor, critic, bounds=(-1.0, 1.0), loss_function="l2")


def test_direct_write_module_matches_tensordict_module():
    net = nn.Linear(3, 2)
    x = TensorDict(x=torch.randn(4, 3), batch_size=[4])
    a = DirectWriteModule(net, in_keys=["x"], out_keys=["y"])(x.clone())
    b = TensorDictModule(net, in_keys=["x"], out_keys=["y"])(x.clone())
    assert torch.equal(a["y"], b["y"])


def test_running_norm_matches_numpy():
    rng = np.random.default_rng(0)
    chunks = [rng.normal(3.0, 2.0, size=(n, 4)) for n in (5, 17, 1, 40)]
    norm = RunningNorm(4)
    for c in chunks:
        norm.update(torch.as_tensor(c, dtype=torch.float32))
    data = np.concatenate(chunks)
    x = rng.normal(size=(3, 4))
    expected = (x - data.mean(0)) / (data.std(0) + 1e-8)
    got = norm(torch.as_tensor(x, dtype=torch.float32)).numpy()
    np.testing.assert_allclose(got, expected, rtol=1e-4, atol=1e-4)


def test_sac_update_moves_temperature_towards_target_entropy():
    torch.manual_seed(0)
    parts = make_sac(D, Bounded(-1.0, 1.0, shape=(A,)), obs_key="obs", hidden=(16, 16))
    assert float(parts.loss.target_entropy) == -A
    td = _batch(2)
    before = {k: v.detach().clone() for k, v in parts.loss.state_dict().items()}
    q, a = parts.update(td)
    assert np.isfinite(q) and np.isfinite(a)
    # with entropy above the target (a fresh wide policy) alpha decreases
    assert parts.loss.log_alpha.item() < 0
    moved = [k for k, v in parts.loss.state_dict().items() if not torch.equal(v, before[k])]
    assert any("actor" in k for k in moved) and any(k.startswith("qvalue") for k in moved)
    assert any(k.startswith("target_qvalue") for k in moved)  # SoftUpdate every step


def test_ppo_update_is_finite_and_updates_normaliser():
    torch.manual_seed(0)
    parts = make_ppo(
        D, Bounded(-1.0, 1.0, shape=(A,)), obs_key="obs", hidden=(8, 8), minibatch_size=8, epochs=2
    )
    td = _batch(3).exclude("action")
    with torch.no_grad():
        parts.actor(td)
    assert "action_log_prob" in td.keys()
    q, a = parts.update(td)
    assert np.isfinite(q) and np.isfinite(a)
    np.testing.assert_allclose(parts.norm.mean.numpy(), td["obs"].double().mean(0).numpy())
    assert parts.norm.count.item() == B


def test_untested_torchrl_takes_the_stock_paths_of_the_fast_pieces(monkeypatch):
    """On a torchrl / tensordict other than the tested ones the objectives' fast pieces
    that read private hooks step aside: the exploration noise is the stock module's
    draw, the modules write through the parent's path, sampling is rb.sample."""
    from tensordict import TensorDict
    from torchrl.data import Bounded, LazyTensorStorage, ReplayBuffer
    from torchrl.modules import AdditiveGaussianModule

    from lesr_torchrl import _versions
    from lesr_torchrl.objectives import make_parts
    from lesr_torchrl.objectives.parts import DirectSampler

    spec = Bounded(-1.0, 1.0, (2,))
    learner = make_parts("td3", 3, spec, obs_key="obs", hidden=(8,), lr=3e-4, gamma=0.99)
    rb = ReplayBuffer(storage=LazyTensorStorage(10), batch_size=4)
    assert isinstance(learner.sampler(rb, 4), DirectSampler)
    monkeypatch.setattr(_versions, "internals_tested", lambda: False)
    assert learner.sampler(rb, 4) == rb.sample
    noise = learner.parts.exploration_policy[1]
    stock = AdditiveGaussianModule(spec=spec, sigma_init=1.0, sigma_end=1.0, std=0.1)
    action = torch.tensor([0.95, -0.2])
    torch.manual_seed(0)
    ours = noise._add_noise(action.clone())
    torch.manual_seed(0)
    assert torch.equal(ours, stock._add_noise(action.clone()))
    td = learner.parts.actor(TensorDict(obs=torch.zeros(5, 3), batch_size=[5]))
    assert td["action"].shape == (5, 2)

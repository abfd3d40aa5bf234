"""Tests of the algorithm registry and of DDPG, CrossQ and REDQ: each learner's update
equals torchrl's stock loss module driven by hand on the same batch (values, gradients
and the parameters after the step), as TD3's fast path is checked in
tests/test_objectives.py; and the registry's refusals."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded
from torchrl.objectives import SoftUpdate

from lesr_torchrl.objectives import make_parts

__all__: list[str] = []

D, A, B = 5, 2, 32


def _batch(seed: int = 0) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    terminated = torch.rand(B, 1, generator=g) < 0.3
    return TensorDict(
        {
            "obs": torch.randn(B, D, generator=g),
            "action": 2 * torch.rand(B, A, generator=g) - 1,
            "next": {
                "obs": torch.randn(B, D, generator=g),
                "reward": torch.randn(B, 1, generator=g),
                "terminated": terminated,
                "truncated": torch.zeros(B, 1, dtype=torch.bool),
                "done": terminated,
            },
        },
        [B],
    )


def _learner(algo: str, **options):
    torch.manual_seed(0)
    spec = Bounded(-1.0, 1.0, shape=(A,))
    return make_parts(algo, D, spec, obs_key="obs", hidden=(16, 16), lr=1e-2, gamma=0.99, **options)


def _trainable(params):
    return [p for p in params.values(True, True) if p.requires_grad]


def _grads(loss) -> dict[str, torch.Tensor]:
    return {name: p.grad.clone() for name, p in loss.named_parameters() if p.grad is not None}


def _assert_same_module(ours, stock) -> None:
    mine, theirs = dict(ours.named_parameters()), dict(stock.named_parameters())
    assert mine.keys() == theirs.keys()
    for name in mine:
        torch.testing.assert_close(mine[name], theirs[name], rtol=0, atol=0, msg=name)
    for (name, a), (_, b) in zip(ours.named_buffers(), stock.named_buffers(), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0, msg=name)


def _assert_same_grads(ours, stock) -> None:
    mine, theirs = _grads(ours), _grads(stock)
    assert mine.keys() == theirs.keys() and mine
    for name in mine:
        torch.testing.assert_close(mine[name], theirs[name], rtol=0, atol=0, msg=name)


def _step(opt, loss) -> None:
    opt.zero_grad(set_to_none=True)
    loss.backward()
    opt.step()


def test_ddpg_update_equals_the_stock_ddpg_loss():
    learner = _learner("ddpg")
    stock = _learner("ddpg").parts.loss  # the same weights (seed), driven by hand
    opt_c = torch.optim.Adam(_trainable(stock.value_network_params), lr=1e-2)
    opt_a = torch.optim.Adam(_trainable(stock.actor_network_params), lr=1e-2)
    target = SoftUpdate(stock, tau=0.005)
    batch = _batch()
    q, a, actor = learner.learn(batch.clone(), 1)
    # "our DDPG" by hand on the stock module: critic, actor on the new critic, targets
    q_ref, _ = stock.loss_value(batch.clone())
    _step(opt_c, q_ref)
    a_ref, _ = stock.loss_actor(batch.clone())
    _step(opt_a, a_ref)
    target.step()
    assert actor and q == q_ref.item() and a == a_ref.item()
    _assert_same_grads(learner.parts.loss, stock)
    _assert_same_module(learner.parts.loss, stock)
    assert learner.collect_policy is learner.parts.exploration_policy


@pytest.mark.parametrize("update", [1, 3])
def test_crossq_update_equals_the_stock_crossq_loss(update):
    learner = _learner("crossq", critic_hidden=(32, 32))
    stock = _learner("crossq", critic_hidden=(32, 32)).parts.loss
    betas = (0.5, 0.999)
    opt_c = torch.optim.Adam(_trainable(stock.qvalue_network_params), lr=1e-2, betas=betas)
    opt_a = torch.optim.Adam(_trainable(stock.actor_network_params), lr=1e-2, betas=betas)
    opt_alpha = torch.optim.Adam([stock.log_alpha], lr=1e-2, betas=betas)
    batch = _batch(1)
    torch.manual_seed(7)
    q, a, actor = learner.learn(batch.clone(), update)
    torch.manual_seed(7)
    q_ref, _ = stock.qvalue_loss(batch.clone())
    _step(opt_c, q_ref)
    assert q == q_ref.item() and actor == (update % 3 == 0)
    if actor:
        a_ref, meta = stock.actor_loss(batch.clone())
        alpha_ref = stock.alpha_loss(meta["log_prob"])
        opt_a.zero_grad(set_to_none=True)
        opt_alpha.zero_grad(set_to_none=True)
        (a_ref + alpha_ref).backward()
        opt_a.step()
        opt_alpha.step()
        assert a == a_ref.item()
    _assert_same_grads(learner.parts.loss, stock)
    _assert_same_module(learner.parts.loss, stock)  # BatchRenorm statistics included


def test_redq_update_equals_the_stock_redq_loss():
    learner = _learner("redq", num_critics=4, critic_subset=2, utd_ratio=3)
    assert learner.parts.loss.num_qvalue_nets == 4 and learner.parts.utd_ratio == 3
    stock = _learner("redq", num_critics=4, critic_subset=2, utd_ratio=3).parts.loss
    opt_c = torch.optim.Adam(_trainable(stock.qvalue_network_params), lr=1e-2)
    opt_a = torch.optim.Adam(_trainable(stock.actor_network_params), lr=1e-2)
    opt_alpha = torch.optim.Adam([stock.log_alpha], lr=1e-2)
    target = SoftUpdate(stock, tau=0.005)
    batches = [_batch(s) for s in range(3)]
    torch.manual_seed(3)
    q, a, actor = learner.learn([b.clone() for b in batches], 1)
    torch.manual_seed(3)
    q_refs = []
    for i, b in enumerate(batches):
        out = stock(b.clone())
        opts = [opt_c] + ([opt_a, opt_alpha] if i == 2 else [])
        total = out["loss_qvalue"] + (out["loss_actor"] + out["loss_alpha"] if i == 2 else 0)
        for opt in opts:
            opt.zero_grad(set_to_none=True)
        total.backward()
        for opt in opts:
            opt.step()
        target.step()
        q_refs.append(out["loss_qvalue"].item())
    assert actor and q == pytest.approx(sum(q_refs) / 3, abs=0) and a == out["loss_actor"].item()
    _assert_same_grads(learner.parts.loss, stock)
    _assert_same_module(learner.parts.loss, stock)


def test_redq_samples_utd_ratio_batches_per_env_step():
    from torchrl.data import LazyTensorStorage, ReplayBuffer

    learner = _learner("redq", utd_ratio=4)
    rb = ReplayBuffer(storage=LazyTensorStorage(64), batch_size=8)
    rb.extend(_batch())
    draws = learner.sampler(rb, 8)()
    assert len(draws) == 4 and all(d.batch_size == torch.Size([8]) for d in draws)


@pytest.mark.parametrize("algo", ["ddpg", "crossq", "redq"])
def test_new_learners_round_trip_their_state(algo):
    options = {"critic_hidden": (16,)} if algo == "crossq" else {}
    options |= {"num_critics": 3, "utd_ratio": 2} if algo == "redq" else {}
    one, two = _learner(algo, **options), _learner(algo, **options)
    batch = _batch()
    sample = [batch, batch] if algo == "redq" else batch
    one.learn(sample, 3)
    two.load_state_dict(one.state_dict())
    torch.manual_seed(1)
    left = one.learn(sample, 6)
    torch.manual_seed(1)
    right = two.learn(sample, 6)
    assert left == right
    assert one.critic_spectral_norm() == one.critic_spectral_norm()  # a number, not an error


def test_registry_defaults_and_refusals():
    from lesr_torchrl.algorithms import algorithm_names, get_algorithm, register_algorithm
    from lesr_torchrl.search import SearchConfig
    from lesr_torchrl.train_config import TrainConfig

    assert set(algorithm_names()) >= {"td3", "sac", "ppo", "ddpg", "crossq", "redq"}
    assert get_algorithm("crossq").lr == 1e-3 and get_algorithm("redq").random_steps == 5000
    for make in (
        lambda: TrainConfig(algo="ddgp"),
        lambda: SearchConfig(task="Hopper-v5", algo="ddgp"),
    ):
        with pytest.raises(ValueError, match="ddgp.*crossq, ddpg, ppo, redq, sac, .*td3"):
            make()
    with pytest.raises(ValueError, match="no option 'utd'.*utd_ratio"):
        TrainConfig(algo="redq", algo_options={"utd": 2})
    with pytest.raises(ValueError, match="utd_ratio='2': must be int"):
        TrainConfig(algo="redq", algo_options={"utd_ratio": "2"})
    with pytest.raises(ValueError, match="registered already"):
        register_algorithm("td3", get_algorithm("td3").build)
    # old configs keep their names: TD3's fields are TD3's options
    opts = get_algorithm("td3").options_for(TrainConfig(policy_delay=3))
    assert opts.policy_delay == 3 and opts.loss == "fast"

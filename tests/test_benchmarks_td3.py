"""The TD3 speed and parity benchmarks on tiny budgets: the throughput script times
only the learning phase of both loops and writes its figures, and the parity summary
computes its spread checks on both measures from hand-made curves."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))

import td3_parity  # noqa: E402
import td3_throughput  # noqa: E402

__all__: list[str] = []

pytestmark = pytest.mark.timeout(600)


@pytest.fixture(autouse=True)
def _threads():
    n = torch.get_num_threads()
    yield
    torch.set_num_threads(n)


def test_ours_times_the_learning_phase_only():
    out = td3_throughput.ours_td3(steps=120, random_steps=60, seed=0, eval_every=0,
                                  eval_episodes=1, hidden=(16, 16), frames_per_batch=20)  # fmt: skip
    # timed from the first report at/after the random phase to the last new step;
    # the closing evaluation (one 1000-step episode) is not in it
    assert out["learn_steps"] == 60
    assert 0 < out["learn_s"] < 30
    assert len(out["eval_curve"]) == 1  # train() still evaluates once at the end


def test_plain_loop_learns_and_evaluates():
    out = td3_throughput.plain_td3(steps=300, random_steps=200, seed=0, eval_every=150,
                                   eval_episodes=1)  # fmt: skip
    assert out["learn_steps"] == 100 and out["learn_s"] > 0
    assert [t for t, _ in out["eval_curve"]] == [150, 300]


def test_throughput_script_writes_its_figures(tmp_path: Path, capsys):
    path = tmp_path / "t.json"
    args = ["--rounds", "1", "--learn-steps", "40", "--random-steps", "40", "--no-stock"]
    whole = ["--whole-steps", "300", "--whole-random", "100", "--whole-eval-every", "150",
             "--whole-eval-episodes", "2", "--whole-rounds", "1"]  # fmt: skip
    assert td3_throughput.main([*args, *whole, "--json", str(path)]) == 0
    data = json.loads(path.read_text())
    assert data["throughput_ratio"] > 0 and data["rounds"] == 1
    assert data["whole_run_protocol"] == {
        "steps": 300, "random_steps": 100, "eval_every": 150, "eval_episodes": 2
    }  # fmt: skip
    assert len(data["whole_run_s"]["plain"]) == len(data["whole_run_s"]["ours"]) == 1
    ratio = data["whole_run_median_s"]["plain"] / data["whole_run_median_s"]["ours"]
    assert data["whole_run_ratio"] == pytest.approx(ratio)
    assert set(data["update_only_per_s"]) == {"plain", "fast", "stock"}
    assert set(data["collect_only_ms_per_step"]) == {"plain", "ours"}
    assert all(v > 0 for v in data["collect_only_ms_per_step"].values())
    collect = data["collect_only_ms_per_step"]
    assert data["collection_ratio"] == pytest.approx(collect["ours"] / collect["plain"])
    from lesr_torchrl.devices import cpu_has_bf16

    native = cpu_has_bf16()
    assert data["bf16"]["native"] is native and (data["bf16"]["reason"] is None) is native
    if not native:  # --bf16 auto: nothing measured where bfloat16 is emulated
        assert data["bf16_update_ratio"] is None and data["bf16_whole_run_ratio"] is None
    else:
        assert data["bf16_update_ratio"] > 0 and data["bf16_whole_run_ratio"] > 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert (
        lines[-2].startswith("throughput_ratio") and f"{data['throughput_ratio']:.3f}" in lines[-2]
    )
    assert lines[-1].startswith("whole_run_ratio") and f"{data['whole_run_ratio']:.3f}" in lines[-1]


def _curve(values):
    return {"eval_curve": [(5000 * (i + 1), v) for i, v in enumerate(values)]}


def test_parity_summary_compares_each_of_our_loops_with_plain():
    runs = {
        "plain": {0: _curve([10]), 1: _curve([20])},
        "ours": {0: _curve([12]), 1: _curve([18])},
        "ours_bf16": {0: _curve([30]), 1: _curve([40])},
    }
    meta = {"env": "Hopper-v5", "steps": 5000, "random_steps": 0, "eval_every": 5000,
            "eval_episodes": 1}  # fmt: skip
    out = td3_parity._summary(runs, meta)
    assert out["final"]["ours_bf16"] == [30, 40]
    assert out["checks"]["final_eval"]["ours_mean_within_plain_range"] is True
    assert out["checks_ours_bf16"]["final_eval"]["ours_mean_within_plain_range"] is False
    del runs["ours"]  # a bf16-only file merged with the plain loop's
    alone = td3_parity._summary(runs, meta)
    assert alone["checks"]["final_eval"]["ours_mean"] == 35


def test_parity_summary_checks_both_measures(tmp_path: Path):
    runs = {
        # final evals: plain 10 / 20, ours 12 / 40 (mean 26: outside [10, 20])
        # scores (last 5): plain 2 / 4, ours 2.4 / 8 -> mean 5.2, outside [2, 4]
        "plain": {0: _curve([0, 0, 0, 0, 10]), 1: _curve([0, 0, 0, 0, 20])},
        "ours": {0: _curve([0, 0, 0, 0, 12]), 1: _curve([0, 0, 0, 0, 40])},
    }
    meta = {"env": "x", "steps": 25000, "random_steps": 0, "eval_every": 5000,
            "eval_episodes": 1}  # fmt: skip
    out = td3_parity._summary(runs, meta)
    assert out["final"] == {"plain": [10, 20], "ours": [12, 40]}
    assert out["score"]["ours"] == pytest.approx([2.4, 8.0])
    assert out["checks"]["final_eval"]["ours_mean_within_plain_range"] is False
    assert out["checks"]["final_eval"]["ranges_overlap"] is True
    # ours at 15 / 17 lands inside on the final eval
    runs["ours"][1] = _curve([0, 0, 0, 0, 18])
    runs["ours"][0] = _curve([0, 0, 0, 0, 16])
    out = td3_parity._summary(runs, meta)
    assert out["checks"]["final_eval"]["ours_mean_within_plain_range"] is True
    assert out["checks"]["score"]["ours_mean"] == pytest.approx(3.4)
    # --merge reads per-seed files back into the same summary
    for seed in (0, 1):
        one = {**meta, "runs": {k: {str(seed): runs[k][seed]} for k in runs}}
        (tmp_path / f"s{seed}.json").write_text(json.dumps(one))
    merged = tmp_path / "m.json"
    assert td3_parity.main(["--merge", str(tmp_path / "s0.json"), str(tmp_path / "s1.json"),
                            "--json", str(merged)]) == 0  # fmt: skip
    assert json.loads(merged.read_text())["final"] == {"plain": [10, 20], "ours": [16, 18]}


def _load_reference_weights(parts, ref):
    """Copy the reference TD3's weights (actor, twin critics, targets) into ``parts``."""
    loss = parts.loss

    def linear_prefixes(params):
        return sorted({k[:-1] for k in params.keys(True, True) if k[-1] == "weight"}, key=str)

    with torch.no_grad():
        for params, actor in (
            (loss.actor_network_params, ref.actor),
            (loss.target_actor_network_params, ref.actor_target),
        ):
            for prefix, layer in zip(
                linear_prefixes(params), (actor.l1, actor.l2, actor.l3), strict=True
            ):
                params.get((*prefix, "weight")).copy_(layer.weight)
                params.get((*prefix, "bias")).copy_(layer.bias)
        for params, critic in (
            (loss.qvalue_network_params, ref.critic),
            (loss.target_qvalue_network_params, ref.critic_target),
        ):
            twins = ((critic.l1, critic.l4), (critic.l2, critic.l5), (critic.l3, critic.l6))
            for prefix, (q1, q2) in zip(linear_prefixes(params), twins, strict=True):
                for j, layer in enumerate((q1, q2)):
                    params.get((*prefix, "weight"))[j].copy_(layer.weight)
                    params.get((*prefix, "bias"))[j].copy_(layer.bias)


def test_fast_update_equals_the_reference_update():
    """From the same weights, batch and noise draws, TD3Parts.update_tensors (the fast
    path) moves actor, critics and both targets as the reference TD3.train does."""
    from torchrl.data import Bounded

    from lesr_torchrl.objectives import make_td3

    d, a, b = 17, 6, 64
    torch.manual_seed(0)
    ref = td3_throughput._TD3(d, a, 1.0)
    ours = make_td3(d, Bounded(-1.0, 1.0, shape=(a,)), obs_key="obs", hidden=(256, 256))
    _load_reference_weights(ours, ref)
    g = torch.Generator().manual_seed(1)
    s, act = torch.randn(b, d, generator=g), torch.rand(b, a, generator=g) * 2 - 1
    r, s2 = torch.randn(b, 1, generator=g), torch.randn(b, d, generator=g)
    not_done = (torch.rand(b, 1, generator=g) > 0.2).float()

    class _Batch:
        def sample(self, batch_size):
            return s, act, s2, r, not_done

    x = torch.randn(8, d, generator=g)
    for it in range(1, 7):  # three actor/target updates (policy delay 2)
        torch.manual_seed(100 + it)
        ref.train(_Batch(), b)
        torch.manual_seed(100 + it)
        ours.update_tensors(s, act, r, s2, not_done == 0, update_actor=it % 2 == 0)
        with torch.no_grad():
            torch.testing.assert_close(ours.actor.module(x), ref.actor(x), atol=1e-6, rtol=1e-5)
    loss = ours.loss
    first = ("module", "0", "weight")
    with torch.no_grad():
        torch.testing.assert_close(loss.qvalue_network_params.get(first)[1], ref.critic.l4.weight)
        torch.testing.assert_close(
            loss.target_qvalue_network_params.get(first)[0], ref.critic_target.l1.weight
        )
        # and the update did move them (the test would pass vacuously otherwise)
        assert not torch.allclose(ref.critic.l1.weight, ref.critic_target.l1.weight)

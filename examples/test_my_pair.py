"""How to unit-test your own pair of functions, and the LESR transforms alone.

Run it with ``pytest examples/test_my_pair.py`` or ``python examples/test_my_pair.py``. It checks a pair the way the
search does (``check_code`` validates it on real states in a child process), then
calls the functions directly, then steps a TorchRL env carrying the transforms and
checks what lands in the tensordict: the joint state the networks read and the
extrinsic / intrinsic rewards kept apart. Last, torchrl's own transform contract
(``lesr_torchrl.testing``): the chain with your pair in single, serial and parallel
envs, in a ``Compose``, before a module and in a replay buffer, each offline use
equal to the env's values.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from lesr_torchrl.codegen import check_code, load_pair
from lesr_torchrl.tasks import get_task
from lesr_torchrl.testing import CONTRACT, TransformContract, check_pair
from lesr_torchrl.transforms import lesr_transforms, make_base_env, make_env, policy_key

__all__: list[str] = []

PAIR = Path(__file__).with_name("swimmer_pair.py")
TASK = "Swimmer-v5"


@pytest.fixture(scope="module")
def checked():
    verdict = check_code(PAIR.read_text(), get_task(TASK))
    assert verdict.accepted, verdict.reason
    return verdict.checked


def test_the_checker_accepts_the_pair(checked):
    # 8 source dims + 6 trig + 3 relative angles + 1 kinetic term.
    assert checked.source_dim == 8
    assert checked.n_features == 10
    assert checked.feature_dim == 18


def test_the_features_mean_what_they_say():
    revise_state, intrinsic_reward = load_pair(PAIR.read_text())
    s = np.array([0.3, -0.2, 0.5, 1.0, 0.0, 0.0, 0.0, 0.0])
    out = revise_state(s)
    np.testing.assert_allclose(out[:8], s)  # the source state comes first
    np.testing.assert_allclose(out[8], np.cos(0.3))  # cos of the tip angle
    np.testing.assert_allclose(out[14:17], [-0.2, 0.5, 0.3])  # relative angles
    np.testing.assert_allclose(out[17], 0.5)  # kinetic proxy: 0.5 * vx^2
    assert intrinsic_reward(out) == pytest.approx(1.0 + 0.1 * np.cos(0.3) - 0.01 * 0.5)


def test_the_env_carries_features_and_both_rewards(checked):
    env = make_env(TASK, checked, mode="lesr", seed=0)
    td = env.rollout(5)
    assert td[policy_key("lesr")].shape == (5, 18)
    joint = td["joint_state"]
    torch.testing.assert_close(joint[:, :8], td["source_state"])
    torch.testing.assert_close(joint[:, 8:], td["lesr_features"])
    nxt = td["next"]
    # Training reward = extrinsic + w * intrinsic (w = 0.02 on MuJoCo tasks).
    w = get_task(TASK).intrinsic_weight
    torch.testing.assert_close(nxt["reward"], nxt["extrinsic_reward"] + w * nxt["intrinsic_reward"])


def test_the_ablation_modes_change_inputs_and_rewards(checked):
    no_state = make_env(TASK, checked, mode="no_state", seed=0).rollout(3)
    assert policy_key("no_state") == "source_state"
    assert no_state["source_state"].shape == (3, 8)
    no_ir = make_env(TASK, checked, mode="no_intrinsic", seed=0).rollout(3)["next"]
    torch.testing.assert_close(no_ir["reward"], no_ir["extrinsic_reward"])


@pytest.mark.parametrize("check", CONTRACT)
def test_torchrls_transform_contract(checked, check):
    # One check of the eleven per test: a failure names the check and the entry.
    contract = TransformContract(
        lambda: make_base_env(TASK),
        lambda: lesr_transforms(get_task(TASK), checked),
        env_only_keys=("episode_extrinsic_reward", "episode_intrinsic_reward"),
    )
    getattr(contract, check)()


def test_the_whole_contract_in_one_call():
    # The same for the ablation a transfer run uses, on the fused and the stock chain.
    report = check_pair(TASK, PAIR.read_text(), modes=("no_state",), checks=["transform_rb"])
    assert report == {("no_state", True): ["transform_rb"], ("no_state", False): ["transform_rb"]}


if __name__ == "__main__":
    # Run as a script: the same tests, through pytest, with each one's name and verdict.
    sys.exit(pytest.main([__file__, "-v", "-p", "no:cacheprovider"]))

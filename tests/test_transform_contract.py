"""torchrl's transform contract (the eleven methods of its test suite's ``TransformBase``)
for every public transform of the package, through ``lesr_torchrl.testing``.

The small transforms run on torchrl's own mock env (``ContinuousActionVecMockEnv``,
7-dim observation) with a pair that adds 3 features, so that a reset that skipped a
transform would show as a wrong shape; the fused transform and the task chains run on
Hopper-v5's base env with a 7-feature pair of the kind an LLM writes.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import Compose, TransformedEnv
from torchrl.testing.mocking_classes import ContinuousActionVecMockEnv

from lesr_torchrl.codegen import check_code, load_pair
from lesr_torchrl.tasks import get_task
from lesr_torchrl.testing import CONTRACT, ContractError, TransformContract, check_pair
from lesr_torchrl.transforms import (
    IntrinsicReward,
    LesrCompose,
    LesrTransform,
    SourceState,
    StateRepresentation,
    lesr_transforms,
    make_base_env,
)

__all__: list[str] = []

ROOT = Path(__file__).resolve().parents[1]
HOPPER = get_task("Hopper-v5")
EPISODE_KEYS = ("episode_extrinsic_reward", "episode_intrinsic_reward")


def revise_state(s):
    return np.concatenate([s, [s @ s, np.sin(s[0]), s[1] * s[2]]], axis=-1)


def intrinsic_reward(updated_s):
    return float(updated_s[7] - 0.5 * updated_s[9])


def _mock_source_env():
    return TransformedEnv(ContinuousActionVecMockEnv(), SourceState())


def _mock_joint_env():
    return TransformedEnv(
        ContinuousActionVecMockEnv(),
        Compose(SourceState(), StateRepresentation(revise_state, source_dim=7, n_features=3)),
    )


@pytest.fixture(scope="module")
def hopper_code():
    verdict = check_code((ROOT / "tests" / "pairs" / "hopper_llm.py").read_text(), HOPPER)
    assert verdict.accepted, verdict.reason
    assert verdict.checked.n_features == 7
    return verdict.checked


class _Contract:
    """The eleven methods, each one check of :class:`TransformContract`."""

    def contract(self, request) -> TransformContract:
        raise NotImplementedError

    def test_single_trans_env_check(self, request):
        self.contract(request).single_trans_env_check()

    def test_serial_trans_env_check(self, request):
        self.contract(request).serial_trans_env_check()

    def test_parallel_trans_env_check(self, request):
        self.contract(request).parallel_trans_env_check()

    def test_trans_serial_env_check(self, request):
        self.contract(request).trans_serial_env_check()

    def test_trans_parallel_env_check(self, request):
        self.contract(request).trans_parallel_env_check()

    def test_transform_no_env(self, request):
        self.contract(request).transform_no_env()

    def test_transform_compose(self, request):
        self.contract(request).transform_compose()

    def test_transform_env(self, request):
        self.contract(request).transform_env()

    def test_transform_model(self, request):
        self.contract(request).transform_model()

    def test_transform_rb(self, request):
        self.contract(request).transform_rb()

    def test_transform_inverse(self, request):
        # None of the LESR transforms has an inverse: inv is the identity, and the
        # chain is known to have none (LesrCompose skips the inverse pass's copy).
        contract = self.contract(request)
        contract.transform_inverse()
        t = contract.make_transform()
        assert not t.in_keys_inv and not t.out_keys_inv


class TestSourceState(_Contract):
    def contract(self, request):
        return TransformContract(ContinuousActionVecMockEnv, SourceState)

    def test_values(self):
        env = TransformedEnv(ContinuousActionVecMockEnv(), SourceState())
        td = env.rollout(3)
        base = env.base_env
        assert "observation" not in td.keys() and td["source_state"].dtype == torch.float32
        assert (
            env.observation_spec["source_state"].shape == base.observation_spec["observation"].shape
        )


class TestStateRepresentation(_Contract):
    def contract(self, request):
        return TransformContract(
            _mock_source_env,
            lambda: StateRepresentation(revise_state, source_dim=7, n_features=3),
        )

    def test_values(self):
        td = _mock_joint_env().rollout(4)
        s = td["source_state"].double().numpy()
        want = np.stack([revise_state(row) for row in s]).astype(np.float32)
        np.testing.assert_array_equal(td["joint_state"].numpy(), want)
        assert td["lesr_features"].shape == (4, 3) and td["next", "joint_state"].shape == (4, 10)


class TestIntrinsicReward(_Contract):
    def contract(self, request):
        return TransformContract(
            _mock_joint_env,
            lambda: IntrinsicReward(intrinsic_reward, intrinsic_weight=0.1),
            env_only_keys=EPISODE_KEYS,
        )

    def test_values(self):
        env = TransformedEnv(
            _mock_joint_env(), IntrinsicReward(intrinsic_reward, intrinsic_weight=0.1)
        )
        td = env.rollout(5)
        want = np.array([intrinsic_reward(u) for u in td["joint_state"].double().numpy()])
        np.testing.assert_allclose(td["next", "intrinsic_reward"].squeeze(-1), want, rtol=1e-6)
        np.testing.assert_allclose(td["state_intrinsic_reward"].squeeze(-1), want, rtol=1e-6)
        torch.testing.assert_close(
            td["next", "reward"],
            td["next", "extrinsic_reward"] + 0.1 * td["next", "intrinsic_reward"],
        )
        torch.testing.assert_close(
            td["next", "episode_intrinsic_reward"], td["next", "intrinsic_reward"].cumsum(0)
        )


class TestLesrTransform(_Contract):
    def contract(self, request):
        code = request.getfixturevalue("hopper_code")

        def make():
            rs, ir = load_pair(code.code, batched=code.batched)
            return LesrTransform(
                SourceState(),
                StateRepresentation(
                    rs, source_dim=11, n_features=code.n_features, batched=code.batched
                ),
                IntrinsicReward(ir, intrinsic_weight=0.02, batched=code.batched),
            )

        return TransformContract(lambda: make_base_env(HOPPER), make, env_only_keys=EPISODE_KEYS)


class TestLesrCompose(_Contract):
    """The task's fused chain (a LesrCompose), what ``lesr_transforms`` returns."""

    def contract(self, request):
        code = request.getfixturevalue("hopper_code")
        return TransformContract(
            lambda: make_base_env(HOPPER),
            lambda: lesr_transforms(HOPPER, code, fused=True),
            env_only_keys=EPISODE_KEYS,
        )

    def test_is_a_lesr_compose(self, hopper_code):
        assert isinstance(lesr_transforms(HOPPER, hopper_code, fused=True), LesrCompose)


class TestStockChain(_Contract):
    """The task's stock chain (torchrl's CatTensors and RewardSum), ``fused=False``."""

    def contract(self, request):
        code = request.getfixturevalue("hopper_code")
        return TransformContract(
            lambda: make_base_env(HOPPER),
            lambda: lesr_transforms(HOPPER, code, fused=False),
            env_only_keys=EPISODE_KEYS,
        )


# ------------------------------------------------------------ the contract can fail


class _ResetSkipper(StateRepresentation):
    """A transform with the trap torchrl warns of: its reset does not run _call."""

    def _reset(self, tensordict, tensordict_reset):
        return tensordict_reset


class _Inplace(StateRepresentation):
    """Revises the root state only (torchrl's default forward reads one level)."""

    def forward(self, tensordict):
        return self._call(tensordict)


def test_the_contract_finds_a_reset_gap_and_a_one_level_forward():
    gap = TransformContract(
        _mock_source_env, lambda: _ResetSkipper(revise_state, source_dim=7, n_features=3)
    )
    with pytest.raises(ContractError, match="reset\\(\\) wrote no 'lesr_features'"):
        gap.single_trans_env_check()
    one_level = TransformContract(
        _mock_source_env, lambda: _Inplace(revise_state, source_dim=7, n_features=3)
    )
    one_level.single_trans_env_check()  # fine in an env
    with pytest.raises(ContractError, match="missing"):
        one_level.transform_rb()


def test_check_pair_on_a_users_pair_and_a_rejected_one():
    code = (ROOT / "examples" / "swimmer_pair.py").read_text()
    report = check_pair("Swimmer-v5", code, modes=("lesr", "no_state"), fused=(True,))
    assert report == {("lesr", True): list(CONTRACT), ("no_state", True): list(CONTRACT)}
    with pytest.raises(ContractError, match="rejected by the checker"):
        check_pair("Swimmer-v5", "def revise_state(s):\n    return s\n")
    with pytest.raises(ValueError, match="unknown checks"):
        check_pair("Swimmer-v5", code, checks=["transform_rbb"])


def test_forward_returns_the_result_and_leaves_its_input_as_it_was(hopper_code):
    """A full replay buffer hands its storage itself to the transform on ``rb[:]``: the
    stored raw observation and reward must survive the reading."""
    raw = make_base_env(HOPPER).rollout(3)
    for fused in (True, False):
        data = raw.clone()
        out = lesr_transforms(HOPPER, hopper_code, fused=fused)(data)
        assert "joint_state" in out.keys() and ("next", "joint_state") in out.keys(True)
        assert "observation" not in out.keys() and ("next", "observation") not in out.keys(True)
        assert set(data.keys(True)) == set(raw.keys(True)) and (data == raw).all()
    assert isinstance(out, TensorDict)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_the_chain_on_a_cuda_env(hopper_code):
    """The same contract with the env's tensors on the GPU (the candidate's functions
    run on the CPU; their outputs land on the env's device)."""
    for fused in (True, False):
        contract = TransformContract(
            lambda: make_base_env(HOPPER, device="cuda"),
            lambda f=fused: lesr_transforms(HOPPER, hopper_code, fused=f),
            env_only_keys=EPISODE_KEYS,
            atol=1e-6,
        )
        td = contract.single_trans_env_check()
        assert td["joint_state"].device.type == "cuda"
        contract.transform_rb()


def test_wrong_inputs_are_one_line_errors(hopper_code):
    from torchrl.data import LazyTensorStorage, ReplayBuffer

    with pytest.raises(TypeError, match="make_env must build a fresh EnvBase"):
        TransformContract(make_base_env(HOPPER), SourceState)
    with pytest.raises(TypeError, match="make_transform must build a fresh Transform"):
        TransformContract(ContinuousActionVecMockEnv, SourceState())
    with pytest.raises(ValueError, match="steps must be an int >= 1"):
        TransformContract(ContinuousActionVecMockEnv, SourceState, steps=0)
    # The LESR env's transitions in a buffer whose transform is the chain: they hold no
    # raw observation; the error says what to store instead.
    env = TransformedEnv(make_base_env(HOPPER), lesr_transforms(HOPPER, hopper_code))
    for fused in (True, False):
        rb = ReplayBuffer(
            storage=LazyTensorStorage(10),
            transform=lesr_transforms(HOPPER, hopper_code, fused=fused),
        )
        rb.extend(env.rollout(3))
        with pytest.raises(KeyError, match="store the transitions of make_base_env"):
            rb.sample(2)

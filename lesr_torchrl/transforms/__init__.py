"""TorchRL transforms of LESR: the source state, the LLM features and the intrinsic reward.

Keys written (all float32): ``"source_state"`` (d), ``"lesr_features"`` (n),
``"joint_state"`` (d + n), ``"extrinsic_reward"``, ``"intrinsic_reward"``, ``"reward"``
(training reward), ``"episode_extrinsic_reward"``, ``"episode_intrinsic_reward"``,
``"state_intrinsic_reward"`` (``r_i`` of the state, kept with it until the step that
leaves it) and, for robotics tasks, ``"success"``. Each transform passes torchrl's
transform contract (:mod:`lesr_torchrl.testing`): in any position of a ``Compose``,
in batched envs, and offline in a replay buffer, where it revises both states of a
transition.

:func:`make_base_env` is a task's own env (its reward, its observation); :func:`make_env`
runs the chain as one :class:`LesrTransform` pass (the work of
:class:`SourceState`, :class:`StateRepresentation` and :class:`IntrinsicReward`, which
stay available to compose alone) in a :class:`LesrEnv`.
"""

from __future__ import annotations

from lesr_torchrl.transforms._functions import CandidateFunctionError, CandidateTimeoutError
from lesr_torchrl.transforms._internals import LesrEnv
from lesr_torchrl.transforms.chain import LesrCompose, LesrTransform
from lesr_torchrl.transforms.factory import (
    MODES,
    call_limit_s,
    function_callers,
    lesr_transforms,
    make_base_env,
    make_env,
    make_eval_env,
    nonfinite_counts,
    policy_key,
)
from lesr_torchrl.transforms.reward import IntrinsicReward
from lesr_torchrl.transforms.state import SourceState, StateRepresentation

__all__ = [
    "MODES",
    "CandidateFunctionError",
    "CandidateTimeoutError",
    "IntrinsicReward",
    "LesrCompose",
    "LesrEnv",
    "LesrTransform",
    "SourceState",
    "StateRepresentation",
    "call_limit_s",
    "function_callers",
    "lesr_transforms",
    "make_base_env",
    "make_env",
    "make_eval_env",
    "nonfinite_counts",
    "policy_key",
]

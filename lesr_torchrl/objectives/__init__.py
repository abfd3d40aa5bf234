"""Builders around torchrl's stock losses, one module per algorithm: TD3 (``TD3Loss``),
SAC (``SACLoss``), PPO (``ClipPPOLoss`` + ``GAE``), DDPG (``DDPGLoss``), CrossQ
(``CrossQLoss``) and REDQ (``REDQLoss``), with networks, optimizers and target
updates, each behind the :class:`Learner` interface the training loop drives.

Which algorithm a name means is the registry's (:mod:`lesr_torchrl.algorithms`,
:func:`register_algorithm`). :class:`FastTD3Loss` is the stock ``TD3Loss`` computed on
plain tensors (the profile of the TD3 loop puts most of the stock module's cost in
call overhead); it is tested equal to the stock module in values and gradients.
"""

from __future__ import annotations

from lesr_torchrl.algorithms import algorithm_names, get_algorithm, register_algorithm
from lesr_torchrl.objectives._nets import ScaledTanh
from lesr_torchrl.objectives.crossq import CrossQLearner, CrossQParts, make_crossq
from lesr_torchrl.objectives.ddpg import DDPGLearner, DDPGParts, make_ddpg
from lesr_torchrl.objectives.parts import Learner, make_learner, make_parts
from lesr_torchrl.objectives.ppo import PPOLearner, PPOParts, RunningNorm, make_ppo
from lesr_torchrl.objectives.redq import REDQLearner, REDQParts, make_redq
from lesr_torchrl.objectives.sac import SACLearner, SACParts, make_sac
from lesr_torchrl.objectives.td3 import (
    FastGaussianNoise,
    FastTD3Loss,
    ForeachSoftUpdate,
    TD3Learner,
    TD3Parts,
    make_td3,
)

__all__ = [
    "CrossQLearner",
    "CrossQParts",
    "DDPGLearner",
    "DDPGParts",
    "FastGaussianNoise",
    "FastTD3Loss",
    "ForeachSoftUpdate",
    "Learner",
    "PPOLearner",
    "PPOParts",
    "REDQLearner",
    "REDQParts",
    "RunningNorm",
    "SACLearner",
    "SACParts",
    "ScaledTanh",
    "TD3Learner",
    "TD3Parts",
    "algorithm_names",
    "get_algorithm",
    "make_crossq",
    "make_ddpg",
    "make_learner",
    "make_parts",
    "make_ppo",
    "make_redq",
    "make_sac",
    "make_td3",
    "register_algorithm",
]

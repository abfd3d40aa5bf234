"""Builders around torchrl's stock losses: TD3 (``TD3Loss``), SAC (``SACLoss``) and PPO
(``ClipPPOLoss`` + ``GAE``), with networks, optimizers and target updates.

:class:`FastTD3Loss` is the stock ``TD3Loss`` computed on plain tensors (the profile
of the TD3 loop puts most of the stock module's cost in call overhead); it is tested
equal to the stock module in values and gradients.
"""

from __future__ import annotations

from lesr_torchrl.objectives._nets import ScaledTanh
from lesr_torchrl.objectives.parts import Learner, make_parts
from lesr_torchrl.objectives.ppo import PPOParts, RunningNorm, make_ppo
from lesr_torchrl.objectives.sac import SACParts, make_sac
from lesr_torchrl.objectives.td3 import (
    FastGaussianNoise,
    FastTD3Loss,
    ForeachSoftUpdate,
    TD3Parts,
    make_td3,
)

__all__ = [
    "FastGaussianNoise",
    "FastTD3Loss",
    "ForeachSoftUpdate",
    "Learner",
    "PPOParts",
    "RunningNorm",
    "SACParts",
    "ScaledTanh",
    "TD3Parts",
    "make_parts",
    "make_ppo",
    "make_sac",
    "make_td3",
]

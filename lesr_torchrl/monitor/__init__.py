"""Lipschitz feedback: per-dimension constants over trajectories on a collector or a
torchrl trainer (:class:`LipschitzMonitor`, a trainer hook whose ``stats()`` any torchrl
logger records), a dataset's global constant, a critic's spectral bound.
"""

from __future__ import annotations

from lesr_torchrl.monitor.lipschitz import (
    DEFAULT_EPS,
    DEFAULT_TAU,
    LipschitzMonitor,
    dataset_lipschitz,
    discounted_returns,
    spectral_norm_bound,
    trajectory_lipschitz,
)

__all__ = [
    "DEFAULT_EPS",
    "DEFAULT_TAU",
    "LipschitzMonitor",
    "dataset_lipschitz",
    "discounted_returns",
    "spectral_norm_bound",
    "trajectory_lipschitz",
]

"""Training algorithms as plug-ins: one module each, listed in one registry.

Each module here declares one algorithm in a light file (no torch at import): its
options dataclass (every hyperparameter of its own, with its reference default and the
source), its shared defaults (batch size, hidden sizes, learning rate, random steps)
and a ``build`` that imports its torchrl pieces (:mod:`lesr_torchrl.objectives`) when
a training starts; the module ends with its one :func:`register_algorithm` call. The
training loop, :class:`~lesr_torchrl.train_config.TrainConfig` and the CLI's
``--algo`` read the registry, never a name.

Built in: ``td3`` (Fujimoto et al. 2018; the paper's), ``sac`` (Haarnoja et al. 2018),
``ppo`` (Schulman et al. 2017), ``ddpg`` (Lillicrap et al. 2016, as the TD3 paper's
"our DDPG"), ``crossq`` (Bhatt et al. 2024), ``redq`` (Chen et al. 2021).

Examples:
    >>> algorithm_names()[:3]
    ('crossq', 'ddpg', 'ppo')
    >>> get_algorithm("redq").options().utd_ratio
    20
"""

from __future__ import annotations

from lesr_torchrl.algorithms.registry import (
    PLUGINS_ENV,
    Algorithm,
    algorithm_names,
    get_algorithm,
    load_plugins,
    register_algorithm,
)

__all__ = [
    "PLUGINS_ENV",
    "Algorithm",
    "algorithm_names",
    "get_algorithm",
    "load_plugins",
    "register_algorithm",
]

# The built-in algorithms register themselves on import (light modules).
from lesr_torchrl.algorithms import crossq, ddpg, ppo, redq, sac, td3  # noqa: E402, F401

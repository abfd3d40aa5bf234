"""TD3 with a LESR pair, driven by torchrl's trainer configs (config.yaml here).

torchrl's own few lines (its ``sota-implementations/td3_trainer/train.py``), with the
LESR configs registered first. Any field is a Hydra override::

    python examples/lesr_trainer/train.py
    python examples/lesr_trainer/train.py trainer.total_frames=200 \
        collector.frames_per_batch=50 collector.init_random_frames=100 \
        replay_buffer.storage.max_size=1000 trainer.progress_bar=false

The CSV logger writes under the run's directory (``outputs/<date>/<time>/csv`` or
``hydra.run.dir``): one file per scalar, the Lipschitz constants as
``scalars/lipschitz/<state key>/<dim>.csv``.
"""

from __future__ import annotations

import hydra
from torchrl.trainers.algorithms.configs import *  # noqa: F401, F403

from lesr_torchrl.configs import register_configs

__all__ = ["main"]

register_configs()


@hydra.main(config_path=".", config_name="config", version_base="1.3")
def main(cfg):
    trainer = hydra.utils.instantiate(cfg.trainer)
    trainer.train()


if __name__ == "__main__":
    main()

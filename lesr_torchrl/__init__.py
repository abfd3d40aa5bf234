"""LESR: LLM-Empowered State Representation for RL, as TorchRL components.

Importing the package is cheap: torch, torchrl and anthropic are imported only by
the submodules that need them.
"""

from __future__ import annotations

__all__ = ["__version__"]

__version__ = "0.1.0"

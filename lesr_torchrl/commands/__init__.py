"""Subcommands of the ``lesr`` command, one module each.

A module defines ``register(subparsers)``, which adds its parser and sets
``func`` to its runner. ``register`` must stay light (argparse only); heavy
imports go inside the runner.
"""

from __future__ import annotations

__all__: list[str] = []

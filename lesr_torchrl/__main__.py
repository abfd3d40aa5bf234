"""``python -m lesr_torchrl``: the ``lesr`` command."""

from __future__ import annotations

import sys

from lesr_torchrl.cli import main

__all__: list[str] = []

if __name__ == "__main__":
    sys.exit(main())

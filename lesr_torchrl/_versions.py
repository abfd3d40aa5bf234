"""The torchrl and tensordict versions the fast paths were written and tested against.

Every fast path that reads a private torchrl / tensordict name (the fused env in
:mod:`lesr_torchrl.transforms._internals`, the objectives' direct writes, noise,
sampling and target update, their private reads in
:mod:`lesr_torchrl.objectives._internals`) asks :func:`internals_tested` first and
takes the stock path on any other version.
"""

from __future__ import annotations

import functools

__all__ = ["TESTED", "internals_tested", "versions"]

# (torchrl, tensordict) major.minor the fast paths were written and tested against.
TESTED = (("0", "14"), ("0", "14"))


def versions() -> tuple[str, str]:
    """The installed torchrl and tensordict versions."""
    import tensordict
    import torchrl

    return torchrl.__version__, tensordict.__version__


def _major_minor(version: str) -> tuple[str, ...]:
    return tuple(version.split("+")[0].split(".")[:2])


@functools.cache
def internals_tested() -> bool:
    """Whether the installed torchrl and tensordict are the versions the fast paths
    were tested on (same major.minor as :data:`TESTED`)."""
    tr, td = versions()
    return (_major_minor(tr), _major_minor(td)) == TESTED

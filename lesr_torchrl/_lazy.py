"""Module-level lazy attributes (PEP 562), so that importing a package stays light."""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any

__all__ = ["lazy_getattr"]


def lazy_getattr(package: str, table: Mapping[str, str], namespace: dict) -> Callable[[str], Any]:
    """A ``__getattr__`` for ``package`` that imports ``table[name]`` on first use.

    The value is cached in ``namespace`` (the package's ``globals()``), so later
    lookups do not come back here.

    Examples:
        >>> g = {}
        >>> get = lazy_getattr("pkg", {"sqrt": "math"}, g)
        >>> get("sqrt")(4.0), "sqrt" in g
        (2.0, True)
    """

    def __getattr__(name: str) -> Any:
        module = table.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(module), name)
        namespace[name] = value
        return value

    return __getattr__

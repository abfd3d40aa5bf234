"""Every Examples: block of the package runs as written (each module's doctests)."""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest

import lesr_torchrl

__all__: list[str] = []

# Every module of the package but the entry point (importing it runs the CLI).
MODULES = sorted(
    m.name
    for m in pkgutil.walk_packages(lesr_torchrl.__path__, prefix="lesr_torchrl.")
    if not m.name.endswith("__main__")
)


# Modules whose examples are their documentation: losing them all would go unnoticed.
WITH_EXAMPLES = {
    "lesr_torchrl.llm",
    "lesr_torchrl.llm.replay",
    "lesr_torchrl.codegen.types",
    "lesr_torchrl.transforms.factory",
    "lesr_torchrl.watchdog",
    "lesr_torchrl.executors",
    "lesr_torchrl.search",
}


@pytest.fixture(autouse=True)
def _task_registry_kept():
    """Examples register tasks of their own (``MyPendulumFile``); the tests after these
    see the registry as it was."""
    from lesr_torchrl.tasks import registry

    saved = dict(registry._REGISTRY)
    yield
    registry._REGISTRY.clear()
    registry._REGISTRY.update(saved)


@pytest.mark.parametrize("name", MODULES)
def test_examples(name):
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS)
    assert result.failed == 0
    if name in WITH_EXAMPLES:
        assert result.attempted > 0

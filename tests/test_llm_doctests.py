"""The Examples: blocks of the llm package run as written."""

from __future__ import annotations

import doctest
import importlib

import pytest

__all__: list[str] = []

MODULES = [
    "lesr_torchrl.llm",
    "lesr_torchrl.llm._common",
    "lesr_torchrl.llm.anthropic_llm",
    "lesr_torchrl.llm.offline",
    "lesr_torchrl.llm.replay",
    "lesr_torchrl.llm.transcript",
]


@pytest.mark.parametrize("name", MODULES)
def test_examples(name):
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS)
    assert result.failed == 0
    assert result.attempted > 0

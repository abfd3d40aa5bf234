"""DESIGN.md's layout names every module and subpackage of the package."""

from __future__ import annotations

import re
from pathlib import Path

import lesr_torchrl

__all__: list[str] = []

ROOT = Path(__file__).resolve().parents[1]


def test_design_layout_names_every_package_module():
    design = (ROOT / "DESIGN.md").read_text(encoding="utf-8")
    layout = design[design.index("## Layout") : design.index("## Contracts")]
    named = set(re.findall(r"^\s+([\w.]+/?)\s", layout, flags=re.M))
    package = Path(lesr_torchrl.__file__).parent
    entries = {p.name + "/" for p in package.iterdir() if (p / "__init__.py").exists()}
    entries |= {p.name for p in package.glob("*.py")} - {"__main__.py"}
    missing = sorted(entries - named)
    assert not missing, f"DESIGN.md's layout does not name {missing}"

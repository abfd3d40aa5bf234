"""Sphinx configuration of the lesr-torchrl documentation.

Build: ``.venv/bin/python -m sphinx -W -b html docs docs/_build/html``.

The API reference is generated at build time: one page per public module of the
package (every module found by walking ``lesr_torchrl``, private ``_x`` modules and
``__main__`` skipped), written to ``docs/api/generated/``, so a module added later
is documented without editing the docs. A module that cannot be imported fails the
build instead of being dropped.
"""

from __future__ import annotations

import importlib
import importlib.util
import inspect
import os
import pkgutil
import sys
from pathlib import Path

from sphinx.ext.autodoc.mock import mock

__all__: list[str] = []

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
sys.path.insert(0, str(ROOT))

import lesr_torchrl  # noqa: E402

project = "lesr-torchrl"
author = "lesr-torchrl contributors"
copyright = "lesr-torchrl contributors, MIT License"  # noqa: A001
release = version = lesr_torchrl.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.napoleon",
    "myst_parser",
]
# autosummary only for the tables of re-exported names: no generated stub pages.
autosummary_generate = False
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build"]
html_theme = "alabaster"
html_title = f"lesr-torchrl {release}"

# Google-style docstrings (Args:, Returns:, Raises:, Examples:).
napoleon_google_docstring = True
napoleon_numpy_docstring = False
autodoc_default_options = {"members": True, "show-inheritance": True}
autodoc_member_order = "bysource"
autodoc_typehints = "signature"
# Mocked only when absent, so that a module needing them still documents.
autodoc_mock_imports = [m for m in ("hydra", "omegaconf") if importlib.util.find_spec(m) is None]
myst_heading_anchors = 3


# ---------------------------------------------------------------- the API pages

GENERATED = DOCS / "api" / "generated"


def public_modules() -> list[str]:
    """Every public module of the package, imported, the package root first.

    Raises:
        ImportError: a module (or subpackage) cannot be imported; the reference would
            otherwise miss it without a word.
    """

    def fail(name: str) -> None:
        raise ImportError(f"docs: cannot import {name}; the API reference would miss it")

    names = ["lesr_torchrl"]
    with mock(autodoc_mock_imports):
        for info in pkgutil.walk_packages(
            lesr_torchrl.__path__, prefix="lesr_torchrl.", onerror=fail
        ):
            if any(part.startswith("_") for part in info.name.split(".")):
                continue
            try:
                importlib.import_module(info.name)
            except Exception as exc:
                raise ImportError(f"docs: cannot import {info.name}: {exc!r}") from exc
            names.append(info.name)
    return names


def _members(name: str) -> dict[str, object]:
    """The names a module's page documents: its ``__all__``, else what it defines."""
    module = sys.modules[name]
    names = getattr(module, "__all__", None)
    if names is None:
        names = [
            n
            for n, obj in vars(module).items()
            if not n.startswith("_") and getattr(obj, "__module__", name) == name
        ]
    return {n: getattr(module, n) for n in names if not n.startswith("__")}


def _directive(obj: object) -> str | None:
    if inspect.isclass(obj):
        return "autoexception" if issubclass(obj, BaseException) else "autoclass"
    if inspect.isfunction(obj) or inspect.isbuiltin(obj):
        return "autofunction"
    return None  # data: documented under its own name on every page, no alias


def _homes(modules: list[str]) -> dict[int, str]:
    """Object id -> the full name under which the reference indexes it.

    Its home is the page of the module defining it when that page documents it, else
    the most specific page that does; there it is documented in full. The package
    root's page documents its names in full too, unindexed (``:no-index:``); any other
    page lists them with a link home (one object, one target for cross-references).
    """
    exporters: dict[int, dict[str, str]] = {}
    defined_in: dict[int, str] = {}
    for name in modules:
        for member, obj in _members(name).items():
            if _directive(obj) is None:
                continue
            exporters.setdefault(id(obj), {})[name] = member
            defined_in[id(obj)] = getattr(obj, "__module__", "")
    homes = {}
    for key, pages in exporters.items():
        page = defined_in[key] if defined_in[key] in pages else max(pages, key=len)
        homes[key] = f"{page}.{pages[page]}"
    return homes


def module_page(name: str, homes: dict[int, str]) -> str:
    title = f"``{name}``"
    members = _members(name)
    elsewhere = {
        n: obj
        for n, obj in members.items()
        if _directive(obj) is not None and homes[id(obj)] != f"{name}.{n}"
    }
    lines = [title, "=" * len(title), "", f".. automodule:: {name}"]
    if elsewhere:
        lines.append(f"   :exclude-members: {', '.join(elsewhere)}")
    if name == "lesr_torchrl":  # the front door: every name in full
        for member, obj in elsewhere.items():
            lines += [
                "",
                f".. {_directive(obj)}:: {name}.{member}",
                "   :no-index:",
                "",
                f"   Indexed as :py:obj:`{homes[id(obj)]}`.",
            ]
    elif elsewhere:
        lines += ["", ".. rubric:: Also importable from here", "", ".. currentmodule:: None"]
        lines += ["", ".. autosummary::", ""]
        lines += [f"   ~{homes[id(obj)]}" for obj in elsewhere.values()]
    return "\n".join(lines) + "\n"


def write_api_pages() -> None:
    """Writes one page per public module; rewrites only what changed, removes stale."""
    GENERATED.mkdir(parents=True, exist_ok=True)
    modules = public_modules()
    homes = _homes(modules)
    wanted = {f"{name}.rst": module_page(name, homes) for name in modules}
    for path in GENERATED.glob("*.rst"):
        if path.name not in wanted:
            path.unlink()
    for file_name, text in wanted.items():
        path = GENERATED / file_name
        if not path.exists() or path.read_text(encoding="utf-8") != text:
            tmp = path.with_suffix(f".{os.getpid()}.tmp")
            tmp.write_text(text, encoding="utf-8")
            tmp.replace(path)


write_api_pages()

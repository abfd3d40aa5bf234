"""The documentation builds with warnings as errors, and holds what a reader looks for:
the API page of the package root and of every public module, the how-to pages, and
the README's TorchRL snippet as the how-to page shows it."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

import lesr_torchrl

__all__: list[str] = []

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"

HOWTO = [
    "installation",
    "own-script",
    "search",
    "reliability",
    "testing-your-pair",
    "benchmarks",
    "paper-experiments",
]


def _public_modules() -> list[str]:
    """Read from the files, not imported: a check independent of docs/conf.py's walk."""
    root = Path(lesr_torchrl.__file__).parent.parent
    names = []
    for path in (root / "lesr_torchrl").rglob("*.py"):
        parts = path.relative_to(root).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        packaged = all(
            (root.joinpath(*parts[:i]) / "__init__.py").exists() for i in range(1, len(parts))
        )
        if packaged and not any(part.startswith("_") for part in parts):
            names.append(".".join(parts))
    return sorted(names)


@pytest.fixture(scope="module")
def html(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("docs") / "html"
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    proc = subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html"]
        + [str(DOCS), str(out)],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, f"sphinx-build failed:\n{proc.stdout}\n{proc.stderr}"
    return out


def _text(path: Path) -> str:
    return path.read_text(encoding="utf-8")


def test_every_public_module_has_an_api_page(html):
    pages = html / "api" / "generated"
    missing = [m for m in _public_modules() if not (pages / f"{m}.html").exists()]
    assert not missing, f"no API page for {missing}"
    assert "lesr_transforms" in _text(pages / "lesr_torchrl.transforms.html")
    assert "LipschitzMonitor" in _text(pages / "lesr_torchrl.monitor.html")


def test_the_front_door_page_documents_every_exported_name(html):
    page = _text(html / "api" / "generated" / "lesr_torchrl.html")
    names = [n for n in lesr_torchrl.__all__ if not n.startswith("__")]
    missing = [n for n in names if f'<span class="pre">{n}</span>' not in page]
    assert not missing, f"the package root's page does not show {missing}"


def test_howto_pages_exist(html):
    for name in HOWTO:
        assert (html / "howto" / f"{name}.html").exists(), name
    index = _text(html / "howto" / "index.html")
    for name in HOWTO:
        assert f'href="{name}.html"' in index, name
    assert "examples/test_my_pair.py" in _text(html / "howto" / "testing-your-pair.html")


def _first_python_block(text: str, after: str) -> str:
    start = text.index(after)
    return re.search(r"```python\n(.*?)```", text[start:], re.S).group(1)


def test_the_how_to_shows_the_readme_snippet_as_tested():
    readme = _first_python_block(_text(ROOT / "README.md"), "In your own TorchRL script")
    howto = _first_python_block(_text(DOCS / "howto" / "own-script.md"), "# Your own")
    assert howto == readme


def test_the_own_script_page_runs_as_written(monkeypatch):
    """The page's python blocks, in order, paragraph by paragraph: every env they build
    passes torchrl's spec check and carries the joint state (and the step counter the
    page adds)."""
    from torchrl.envs.utils import check_env_specs

    text = _text(DOCS / "howto" / "own-script.md")
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    assert len(blocks) >= 2
    monkeypatch.chdir(ROOT)
    scope: dict = {}
    envs = []
    for i, block in enumerate(blocks):
        for part in block.split("\n\n"):
            exec(compile(part, f"own-script.md block {i}", "exec"), scope)
            if "env" in scope and (not envs or scope["env"] is not envs[-1]):
                envs.append(scope["env"])
    assert len(envs) == 4
    for env in envs:
        check_env_specs(env)
        assert env.rollout(3)[scope["policy_in"]].shape[-1] == 18
    assert all("step_count" in env.rollout(3).keys() for env in envs[1:])


def test_a_module_that_cannot_be_imported_fails_the_build(tmp_path):
    """The reference never drops a module without a word: conf.py raises, naming it."""
    (tmp_path / "zz_broken.py").write_text("import a_package_that_is_not_installed\n")
    script = (
        "import runpy, sys, lesr_torchrl\n"
        f"lesr_torchrl.__path__.insert(0, {str(tmp_path)!r})\n"
        f"runpy.run_path({str(DOCS / 'conf.py')!r})\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert proc.returncode != 0
    assert "cannot import lesr_torchrl.zz_broken" in proc.stderr

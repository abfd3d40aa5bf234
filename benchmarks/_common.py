"""Helpers shared by the benchmark scripts: the common command line (``--quick``,
``--json``), JSON output and markdown tables."""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
from collections.abc import Sequence
from pathlib import Path
from typing import Any

__all__ = ["at_least", "fmt", "given", "markdown_table", "median", "parser", "write_json"]


def parser(description: str) -> argparse.ArgumentParser:
    """An argument parser with the options every benchmark has.

    Args:
        description: what the benchmark measures (shown by ``--help``).

    Examples:
        >>> args = parser("demo").parse_args(["--quick"])
        >>> args.quick, args.json
        (True, None)
    """
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--quick", action="store_true", help="a short run (a few minutes)")
    p.add_argument("--json", metavar="PATH", default=None, help="write the figures as JSON")
    return p


def given(value: Any, default: Any) -> Any:
    """A flag's value, or ``default`` when it was not given (0 is a value).

    Examples:
        >>> given(None, 5), given(0, 5)
        (5, 0)
    """
    return default if value is None else value


def at_least(p: argparse.ArgumentParser, checks: Sequence[tuple[str, float, float]]) -> None:
    """``p.error`` (one line, exit 2) for the first ``(flag, value, lowest)`` below its
    lowest allowed value."""
    for flag, value, low in checks:
        if value < low:
            p.error(f"{flag} must be >= {low}, got {value}")


def write_json(path: str | os.PathLike | None, data: dict[str, Any]) -> None:
    """Write ``data`` as indented JSON to ``path`` (nothing when ``path`` is None).

    Args:
        path: target file; its folder is created.
        data: JSON-serialisable figures (nan and inf are written as such).

    Examples:
        >>> import tempfile, os
        >>> p = os.path.join(tempfile.mkdtemp(), "x.json")
        >>> write_json(p, {"a": 1}); open(p).read()
        '{\\n  "a": 1\\n}\\n'
    """
    if path is None:
        return
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=2) + "\n")


def median(values: Sequence[float]) -> float:
    """Median, nan for an empty sequence.

    Examples:
        >>> median([3.0, 1.0, 2.0])
        2.0
    """
    return statistics.median(values) if values else math.nan


def fmt(value: float, digits: int = 3) -> str:
    """A number with ``digits`` significant digits (``"nan"`` kept).

    Examples:
        >>> fmt(123.456), fmt(0.012345)
        ('123', '0.0123')
    """
    if value != value:
        return "nan"
    return f"{value:.{digits}g}"


def markdown_table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A GitHub markdown table.

    Args:
        headers: column titles.
        rows: cells (converted with ``str``).

    Examples:
        >>> print(markdown_table(["a", "b"], [[1, 2]]))
        | a | b |
        |---|---|
        | 1 | 2 |
    """
    lines = ["| " + " | ".join(map(str, headers)) + " |"]
    lines.append("|" + "|".join("---" for _ in headers) + "|")
    lines += ["| " + " | ".join(map(str, r)) + " |" for r in rows]
    return "\n".join(lines)

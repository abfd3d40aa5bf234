"""Compare two run directories file by file, timing fields aside.

For a refactor that must not change what a run writes: run the same search before and
after (``lesr run --preset smoke --llm offline --out A``, then ``--out B``) and compare::

    python scripts/compare_runs.py A B

JSON and JSONL files are compared as values with their key order, without the fields
that measure time (wall time, timestamps, call timings and the per-call limit derived
from them) and with each directory's own path replaced; the lines of a JSONL file are
compared as a set, since concurrent trainings end in either order. Other text files are
compared as text (paths replaced); PNG plots are skipped. Exit 0 when nothing differs.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

# Fields that measure time, not results.
TIMING = {
    "argv",
    "call_limit_s",
    "created",
    "intrinsic_reward_us",
    "latency_s",
    "max_call_s",
    "out",
    "pid",
    "revise_state_us",
    "sps",
    "time",
    "timestamp",
    "wall_time_s",
}


def _scrub(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _scrub(v) for k, v in value.items() if k not in TIMING}
    if isinstance(value, list):
        return [_scrub(v) for v in value]
    return value


def _values(path: Path, root: Path) -> list[str]:
    text = path.read_text(encoding="utf-8").replace(str(root), "<run>")
    lines = text.splitlines() if path.suffix == ".jsonl" else [text]
    out = [json.dumps(_scrub(json.loads(line))) for line in lines if line.strip()]
    return sorted(out) if path.suffix == ".jsonl" else out


def compare(a: Path, b: Path) -> list[str]:
    """The relative paths that differ (or exist on one side only)."""
    files_a = {p.relative_to(a) for p in a.rglob("*") if p.is_file()}
    files_b = {p.relative_to(b) for p in b.rglob("*") if p.is_file()}
    differ = sorted(str(p) + " (one side only)" for p in files_a ^ files_b)
    for rel in sorted(files_a & files_b):
        if rel.suffix == ".png":
            continue
        if rel.suffix in (".json", ".jsonl"):
            same = _values(a / rel, a) == _values(b / rel, b)
        else:
            text_a = (a / rel).read_text(encoding="utf-8").replace(str(a), "<run>")
            same = text_a == (b / rel).read_text(encoding="utf-8").replace(str(b), "<run>")
        if not same:
            differ.append(str(rel))
    return differ


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 2 or not all(Path(p).is_dir() for p in args):
        print("usage: python scripts/compare_runs.py RUN_DIR_A RUN_DIR_B", file=sys.stderr)
        return 2
    a, b = (Path(p).resolve() for p in args)
    differ = compare(a, b)
    for rel in differ:
        print(f"differs: {rel}")
    n = sum(1 for p in a.rglob("*") if p.is_file())
    print(f"{n} files in {a.name}; {len(differ)} differ (timing fields, paths and PNGs aside)")
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())

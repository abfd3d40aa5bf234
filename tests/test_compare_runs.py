"""scripts/compare_runs.py: two runs that differ only in timing compare equal; a changed
score, a changed key order or a file on one side only does not."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("compare_runs", ROOT / "scripts" / "compare_runs.py")
compare_runs = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(compare_runs)


def _run(root: Path, *, score: float, wall: float, order=("score", "steps")) -> Path:
    d = root / "iter_0" / "cand_0"
    d.mkdir(parents=True)
    values = {"score": score, "steps": 600, "wall_time_s": wall, "out": str(root)}
    (d / "result.json").write_text(json.dumps({k: values[k] for k in (*order, "wall_time_s")}))
    events = [{"time": f"t{wall}", "event": "train_end", "key": k} for k in ("a", "b")]
    lines = [json.dumps(e) for e in (events if wall < 5 else events[::-1])]
    (root / "events.jsonl").write_text("\n".join(lines) + "\n")
    (root / "report.md").write_text(f"# run in {root}\n")
    return root


def test_runs_differing_in_timing_only_compare_equal(tmp_path):
    a = _run(tmp_path / "a", score=1.5, wall=3.0)
    b = _run(tmp_path / "b", score=1.5, wall=9.0)  # other times, events in another order
    assert compare_runs.compare(a, b) == []
    assert compare_runs.main([str(a), str(b)]) == 0


def test_a_changed_value_order_or_file_is_found(tmp_path):
    a = _run(tmp_path / "a", score=1.5, wall=3.0)
    assert compare_runs.compare(a, _run(tmp_path / "b", score=1.25, wall=3.0)) == [
        "iter_0/cand_0/result.json"
    ]
    c = _run(tmp_path / "c", score=1.5, wall=3.0, order=("steps", "score"))
    assert compare_runs.compare(a, c) == ["iter_0/cand_0/result.json"]
    (c / "extra.md").write_text("x")
    assert "extra.md (one side only)" in compare_runs.compare(a, c)
    assert compare_runs.main([str(a), str(tmp_path / "missing")]) == 2

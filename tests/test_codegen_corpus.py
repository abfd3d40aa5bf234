"""Every answer of the corpus (``tests/corpus``) gets its expected verdict and reason."""

from __future__ import annotations

import re
import time
from pathlib import Path

import numpy as np
import pytest

from lesr_torchrl.codegen import check_answer, load_pair, source_states
from lesr_torchrl.tasks import get_task, list_tasks

__all__: list[str] = []

CORPUS = Path(__file__).parent / "corpus"
_HEADER = re.compile(
    r'^<!-- corpus: task=(?P<task>\S+) stage=(?P<stage>\S+) reason="(?P<reason>[^"]*)"'
    r'(?: batched=(?P<batched>true|false))?(?: warning="(?P<warning>[^"]*)")? -->\n'
)
FILES = sorted(CORPUS.glob("*.md"))
FILES = [p for p in FILES if p.name != "README.md"]


def _load(path: Path) -> tuple[dict, str]:
    text = path.read_text()
    m = _HEADER.match(text)
    assert m, f"{path.name}: missing or malformed corpus header"
    return m.groupdict(), text[m.end() :]


def test_corpus_size_and_coverage():
    expects = [_load(p)[0] for p in FILES]
    assert len(FILES) >= 40
    good_tasks = {e["task"] for e in expects if e["stage"] == "ok"}
    assert {t.id for t in list_tasks()} <= good_tasks
    stages = {e["stage"] for e in expects}
    assert {"extract", "static", "validate", "timeout", "memory", "crash", "ok"} <= stages


@pytest.mark.parametrize("path", FILES, ids=[p.stem for p in FILES])
def test_corpus_answer(path):
    expect, answer = _load(path)
    t0 = time.monotonic()
    verdict = check_answer(answer, expect["task"], timeout_s=3.0, memory_mb=256)
    elapsed = time.monotonic() - t0
    assert elapsed < 3.0 + 2.0  # the limit holds, plus process start and teardown
    assert verdict.answer == answer
    assert verdict.stage == expect["stage"], verdict.reason
    assert verdict.accepted == (expect["stage"] == "ok")
    assert expect["reason"] in verdict.reason, verdict.reason
    if not verdict.accepted:
        assert verdict.checked is None and verdict.reason
        return
    task = get_task(expect["task"])
    checked = verdict.checked
    assert checked.task_id == task.id and checked.source_dim == task.source_dim
    # The recorded dims agree with running the loaded pair on a real state.
    revise_state, intrinsic_reward = load_pair(checked)
    s = source_states(task, 4)[3]
    out = revise_state(s)
    assert out.shape == (checked.feature_dim,)
    assert checked.n_features == checked.feature_dim - task.source_dim >= 1
    np.testing.assert_allclose(out[: task.source_dim], s, rtol=1e-5, atol=1e-6)
    assert isinstance(intrinsic_reward(out), float)
    assert 0 < checked.revise_state_us < 2000 and 0 < checked.intrinsic_reward_us < 2000
    if expect["batched"] is not None:
        assert checked.batched == (expect["batched"] == "true")
    if expect["warning"]:
        assert any(expect["warning"] in w for w in checked.warnings), checked.warnings

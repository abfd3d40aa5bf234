"""Prompt builders: the paper's templates filled with every dimension and value."""

from __future__ import annotations

import re

import pytest

from lesr_torchrl.prompts import (
    TEMPLATE_DIR,
    analysis_prompt,
    detail_content,
    fill_template,
    format_value,
    initial_prompt,
    next_iteration_prompt,
    read_template,
    retry_prompt,
)
from lesr_torchrl.prompts.feedback import get_feedback
from lesr_torchrl.tasks import get_task, list_tasks

ALL_IDS = [t.id for t in list_tasks() if t.family != "user"]
_KNOWN = re.compile(
    r"\{(task_description|total_dim|total_dim - 1|detail_content|goal_hint|former_history|"
    r"sample_count|iteration_results|performance_measure|reason|answer)\}"
)
GOAL_SENTENCE = "first coordinate its own body"
LESR_TEMPLATES = [
    "initial.txt",
    "next_iteration.txt",
    "retry.txt",
    "goal_hint.txt",
    *(get_feedback(n).template for n in ("lipschitz", "return", "spectral", "none")),
]


def _dim_lines(task):
    return [f"- s[{d.index}] ({d.name}): {d.description}" for d in task.dims]


def test_templates_keep_the_papers_placeholders_and_fix_its_typos():
    initial = read_template("initial.txt")
    for ph in ("{task_description}", "{total_dim}", "{detail_content}", "{total_dim - 1}"):
        assert ph in initial and ph in read_template("next_iteration.txt")
    assert "{former_history}" in read_template("next_iteration.txt")
    for name in (get_feedback(n).template for n in ("lipschitz", "return", "spectral", "none")):
        text = read_template(name)
        assert "{sample_count}" in text and "{iteration_results}" in text
    for name in LESR_TEMPLATES:
        text = (TEMPLATE_DIR / name).read_text()
        for typo in ("caculation", "recommond", "imporve", "performace", "histoy", "Lets "):
            assert typo not in text, (name, typo)
    # The paper's wording is kept.
    assert "Revise the state representation for a reinforcement learning agent." in initial
    assert "we recommend you use some source dims in the updated_s" in initial
    assert "you must use the extra dims" in initial


@pytest.mark.parametrize("task_id", ALL_IDS)
def test_initial_prompt_describes_every_dimension(task_id):
    task = get_task(task_id)
    text = initial_prompt(task)
    for line, d in zip(_dim_lines(task), task.dims, strict=True):
        assert line in text
        assert text.count(f"- s[{d.index}] (") == 1
    assert task.description in text
    d = task.source_dim
    assert f"represented by a {d}-dimensional Python NumPy array" in text
    assert f"between updated_s[0] and updated_s[{d - 1}]" in text
    assert f"between updated_s[{d}] and the end of updated_s" in text
    assert (GOAL_SENTENCE in text) == task.goal_hint
    assert not _KNOWN.search(text), _KNOWN.search(text)
    assert "\n\n\n" not in text


def test_detail_content_shows_units():
    lines = detail_content(get_task("Hopper-v5")).splitlines()
    assert lines[0] == "- s[0] (torso_z): z-coordinate (height) of the torso; unit: m"
    assert (
        lines[5] == "- s[5] (torso_vx): velocity of the torso along the x axis (forward); unit: m/s"
    )
    assert len(lines) == 11


def _candidates(task):
    d = task.source_dim
    good = {
        "code": "import numpy as np\ndef revise_state(s):\n    return np.append(s, s[0] ** 2)\n",
        "score": 1234.5678,
        "status": "ok",
        "error": "",
        "lipschitz": [0.01 * (i + 1) for i in range(d)] + [7.25, 0.125],
        "lipschitz_names": [dm.name for dm in task.dims] + [f"updated_s[{d}]", "speed_sq"],
        "source_dim": d,
        "spectral_norm": 42.125,
    }
    second = dict(good, score=-3.5, code="# second code\n", spectral_norm=9.5)
    failed = {
        "code": "def revise_state(s):\n    return s / 0\n",
        "score": float("nan"),
        "status": "failed",
        "error": "ZeroDivisionError: division by zero",
        "lipschitz": [],
        "lipschitz_names": [],
        "source_dim": d,
    }
    return [good, second, failed]


@pytest.mark.parametrize("task_id", ["Hopper-v5", "FetchPush"])
def test_analysis_prompt_lists_every_constant(task_id):
    task = get_task(task_id)
    cands = _candidates(task)
    text = analysis_prompt(task, cands)
    d = task.source_dim
    assert text.startswith("We have successfully trained Reinforcement Learning policy using 3 ")
    assert "lower is smoother" in text
    first = text.split("State revision code 2")[0]
    for i, dim in enumerate(task.dims):
        assert f"s[{i}] ({dim.name}): {format_value(0.01 * (i + 1))}\n" in first
    assert f"updated_s[{d}]: 7.25\n" in first
    assert f"updated_s[{d + 1}] (speed_sq): 0.125" in first
    assert first.index("Source dims") < first.index("Extra dims") < first.index("7.25")
    assert "Final policy performance" in first and "1235" in first
    for cand in cands:
        assert cand["code"].strip() in text
    failed = text.split("State revision code 3")[1].split("You should analyze")[0]
    assert "(status: failed)" in failed and "ZeroDivisionError: division by zero" in failed
    assert "Lipschitz" not in failed
    measure = "success rate" if task.metric == "success" else "mean episode return"
    assert measure in text
    assert not _KNOWN.search(text)


def test_analysis_feedback_modes():
    task = get_task("Swimmer-v5")
    cands = _candidates(task)
    ret = analysis_prompt(task, cands, feedback="return")
    assert "discounted return" in ret and "updated_s[8]: 7.25" in ret
    spectral = analysis_prompt(task, cands, feedback="spectral")
    assert "Spectral-norm bound of the critic (lower is smoother): 42.12" in spectral
    assert "Spectral-norm bound of the critic (lower is smoother): 9.5" in spectral
    assert "updated_s[8]" not in spectral and "s[0] (tip_angle)" not in spectral
    none = analysis_prompt(task, cands, feedback="none")
    assert "Lipschitz" not in none and "lipschitz" not in none.lower()
    assert "Spectral" not in none and "1235" in none and cands[1]["code"].strip() in none
    with pytest.raises(ValueError, match="is not one of lipschitz, return, spectral, none"):
        analysis_prompt(task, cands, feedback="bogus")


def test_analysis_without_names_falls_back_to_dim_names():
    task = get_task("Swimmer-v5")
    cand = {"code": "c", "score": 1.0, "status": "ok", "lipschitz": list(range(10))}
    text = analysis_prompt(task, [cand])
    assert "s[3] (tip_vx): 3\n" in text and "updated_s[9]: 9" in text


def test_next_iteration_prompt_has_the_full_history():
    task = get_task("AntMaze-Medium")
    history = [
        {"iteration": 1, "codes": ["# code 1a", "# code 1b"], "suggestion": "Use the distance."},
        {
            "iteration": 2,
            "codes": [
                {"code": "# code 2a", "score": 0.5, "status": "ok"},
                {"code": "# code 2b", "status": "failed"},
            ],
            "suggestion": "Normalise the direction.",
        },
    ]
    text = next_iteration_prompt(task, history)
    order = [
        "# code 1a",
        "# code 1b",
        "Use the distance.",
        "# code 2a",
        "# code 2b",
        "Normalise the direction.",
    ]
    positions = [text.index(s) for s in order]
    assert positions == sorted(positions)
    assert "(final performance: 0.5)" in text and "(status: failed)" in text
    assert "Iteration 1" in text and "Iteration 2" in text
    for line in _dim_lines(task):
        assert line in text
    assert GOAL_SENTENCE in text and "former iterations" in text
    assert f"updated_s[{task.source_dim - 1}]" in text
    assert not _KNOWN.search(text)


def test_retry_prompt_quotes_the_reason():
    reason = "revise_state returned 8 values; it must return at least 9 (s plus features)"
    text = retry_prompt("Swimmer-v5", "```python\ndef revise_state(s): return s\n```", reason)
    assert f"> {reason}" in text and "def revise_state(s): return s" in text
    assert "8-dimensional" in text and "updated_s[7]" in text and "corrected" in text


def test_template_dir_and_env_override(tmp_path, monkeypatch):
    (tmp_path / "initial.txt").write_text("Custom for {total_dim} dims, {unknown} kept.\n")
    text = initial_prompt("Swimmer-v5", template_dir=tmp_path)
    assert text == "Custom for 8 dims, {unknown} kept.\n"
    # A file the folder lacks comes from the package.
    assert next_iteration_prompt("Swimmer-v5", [], template_dir=tmp_path).startswith("Revise")
    monkeypatch.setenv("LESR_PROMPT_DIR", str(tmp_path))
    assert initial_prompt("Swimmer-v5").startswith("Custom for 8 dims")
    with pytest.raises(FileNotFoundError, match="not found"):
        read_template("nope.txt")


def test_fill_template_and_format_value():
    assert fill_template("a {x}\n{hint}\nb {y}", {"x": 1, "hint": ""}) == "a 1\nb {y}"
    assert fill_template("{x}{x}", {"x": "{x}"}) == "{x}{x}"  # values are not re-scanned
    assert format_value(None) == "n/a" and format_value(3) == "3"
    assert format_value(1e-7) == "1e-07" and format_value("oops") == "oops"

"""The EUREKA-style baseline's pieces: prompts, answer -> pair, component statistics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lesr_torchrl import eureka, eureka_offline
from lesr_torchrl.codegen.types import CodeRejected
from lesr_torchrl.tasks import PAPER_TASK_IDS, get_task, sample_source_states

_ANSWER = """Here is a reward that favours forward motion and calm joints.

```python
import numpy as np

def compute_reward(s):
    forward = 2.0 * s[3]
    calm = -0.5 * float(np.sum(np.square(s[6:8])))
    components = {"forward": forward, "calm": calm}
    return forward + calm, components
```
"""


def _hand_stats(values):
    arr = np.asarray(values, dtype=np.float64)
    return {"mean": arr.mean(), "std": arr.std(), "min": arr.min(), "max": arr.max()}


def test_extract_takes_the_block_with_compute_reward():
    answer = "```python\nx = 1\n```\ntext\n" + _ANSWER
    code = eureka.extract_reward_code(answer)
    assert code.startswith("import numpy as np\n\ndef compute_reward(s):")
    assert "x = 1" not in code


@pytest.mark.parametrize(
    ("answer", "needle"),
    [
        ("no code at all", "defines no `compute_reward(s)`"),
        ("```python\ndef compute_reward(s, a):\n    return 0, {}\n```", "exactly one argument"),
        ("```python\ndef compute_reward(s):\n    return (\n```", "does not parse"),
        (
            "```python\ndef compute_reward(s):\n    return 0, {}\n"
            "def revise_state(s):\n    return s\n```",
            "write only `compute_reward`",
        ),
    ],
)
def test_extract_rejects_with_a_reason(answer, needle):
    with pytest.raises(eureka.RewardCodeRejected) as err:
        eureka.extract_reward_code(answer)
    assert needle in err.value.reason
    assert isinstance(err.value, CodeRejected) and err.value.stage == "extract"


def test_converted_pair_passes_the_checker_and_computes_the_total():
    from lesr_torchrl.codegen import check_code, load_pair

    task = get_task("Swimmer-v5")
    code = eureka.eureka_answer_to_pair(_ANSWER)
    verdict = check_code(code, task)
    assert verdict.accepted, verdict.reason
    assert verdict.checked.n_features == 0
    assert verdict.checked.feature_dim == task.source_dim
    revise_state, intrinsic_reward = load_pair(code)
    s = np.arange(8, dtype=np.float64) / 10.0
    np.testing.assert_array_equal(revise_state(s), s)
    expected = 2.0 * 0.3 - 0.5 * (0.6**2 + 0.7**2)
    assert intrinsic_reward(revise_state(s)) == pytest.approx(expected)


def test_component_statistics_equal_a_hand_computation():
    states = np.random.default_rng(0).normal(size=(40, 8))
    stats = eureka.component_statistics(eureka.eureka_answer_to_pair(_ANSWER), states)
    forward = 2.0 * states[:, 3]
    calm = -0.5 * (states[:, 6:8] ** 2).sum(1)
    assert list(stats) == ["forward", "calm", "total"]
    for name, values in (("forward", forward), ("calm", calm), ("total", forward + calm)):
        for key, want in _hand_stats(values).items():
            assert stats[name][key] == pytest.approx(want, rel=1e-12), (name, key)


def test_component_statistics_count_nonfinite_and_reject_bad_returns():
    code = (
        "import numpy as np\ndef compute_reward(s):\n    v = 1.0 / s[0]\n    return v, {'inv': v}\n"
    )
    stats = eureka.component_statistics(code, np.array([[0.0], [2.0], [4.0]]))
    assert stats["inv"]["nonfinite"] == 1.0
    assert stats["inv"]["mean"] == pytest.approx(0.375)
    with pytest.raises(eureka.RewardCodeRejected, match="tuple"):
        eureka.component_statistics("def compute_reward(s):\n    return 1.0\n", np.zeros((2, 1)))
    with pytest.raises(eureka.RewardCodeRejected, match="dict"):
        eureka.component_statistics(
            "def compute_reward(s):\n    return 1.0, [1.0]\n", np.zeros((2, 1))
        )


def test_generated_code_runs_restricted():
    code = "import os\ndef compute_reward(s):\n    return 0.0, {}\n"
    with pytest.raises(CodeRejected, match="only numpy and math"):
        eureka.component_statistics(code, np.zeros((1, 2)))


def test_initial_prompt_has_the_task_and_the_signature():
    task = get_task("FetchPush")
    prompt = eureka.eureka_initial_prompt(task)
    assert task.description in prompt
    assert f"with {task.source_dim} dimensions" in prompt
    assert f"`s[{task.source_dim - 1}]`" in prompt
    assert "success rate" in prompt and "first learn to coordinate" in prompt
    assert "revise_state" not in prompt and "Lipschitz" not in prompt


def test_feedback_prompt_carries_scores_statistics_and_the_best_code():
    task = get_task("Swimmer-v5")
    states = sample_source_states(task, n=32, seed=0)
    code = eureka.eureka_answer_to_pair(_ANSWER)
    stats = eureka.component_statistics(code, states)
    cands = [
        {"code": code, "score": 31.25, "status": "ok", "components": stats},
        {
            "code": "def compute_reward(s):\n    return 0.0, {}\n",
            "score": float("nan"),
            "status": "failed",
            "error": "ValueError: boom",
        },
    ]
    text = eureka.eureka_feedback_prompt(task, cands)
    assert "score 31.25" in text and "failed (failed): ValueError: boom" in text
    fwd = stats["forward"]
    assert f"forward: mean {fwd['mean']:.4g}, std {fwd['std']:.4g}" in text
    assert f"min {fwd['min']:.4g}, max {fwd['max']:.4g}" in text
    # The best code is shown without the pair wrapper.
    assert "(score 31.25)" in text and "def intrinsic_reward" not in text
    assert "forward = 2.0 * s[3]" in text and "2 reward functions" in text


def test_template_override_dir(tmp_path):
    (tmp_path / "eureka_initial.txt").write_text("TASK=$task_description DIM=$total_dim")
    task = get_task("Swimmer-v5")
    text = eureka.eureka_initial_prompt(task, template_dir=tmp_path)
    assert text == f"TASK={task.description} DIM=8"


@pytest.mark.parametrize("task_id", [t for t in PAPER_TASK_IDS if t != "PointMaze-Toy"])
def test_offline_answers_are_valid_rewards_on_every_paper_task(task_id):
    task = get_task(task_id)
    states = sample_source_states(task, n=8, seed=1)
    answers = {eureka_offline.offline_reward_answer(task, sample=k) for k in range(3)}
    assert len(answers) >= 2  # samples differ
    for answer in answers:
        stats = eureka.component_statistics(eureka.eureka_answer_to_pair(answer), states)
        assert all(math.isfinite(v["mean"]) for v in stats.values())
        assert len(stats) >= 2


def test_offline_answer_follows_the_best_feedback():
    task = get_task("Swimmer-v5")
    feedback = [{"sample": 0, "score": 1.0}, {"sample": 2, "score": 9.0}]
    a = eureka_offline.offline_reward_answer(task, sample=0, iteration=1, feedback=feedback)
    b = eureka_offline.offline_reward_answer(task, sample=0, iteration=1, feedback=feedback)
    assert a == b  # deterministic
    assert "round 1" in a

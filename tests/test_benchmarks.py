"""The paper-experiment scripts: every method switch changes what it should, the
consistency categorizer reads features right, the Lipschitz analysis builds its
datasets from real rollouts, and a tiny cell runs end to end (cached on rerun)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))
sys.path.insert(0, str(ROOT / "examples"))

import _paper  # noqa: E402
import ablations_appendix  # noqa: E402
import consistency  # noqa: E402
import lipschitz_analysis  # noqa: E402
import main_table  # noqa: E402

from lesr_torchrl.codegen import check_code  # noqa: E402
from lesr_torchrl.search import SearchConfig  # noqa: E402
from lesr_torchrl.tasks import get_task  # noqa: E402
from lesr_torchrl.transforms import make_env, policy_key  # noqa: E402

SWIMMER = get_task("Swimmer-v5")
PAIR = (ROOT / "examples" / "swimmer_pair.py").read_text()


@pytest.fixture(scope="module")
def checked():
    verdict = check_code(PAIR, SWIMMER)
    assert verdict.accepted, verdict.reason
    return verdict.checked


# ------------------------------------------------------------- method switches


def _config(overrides: dict) -> SearchConfig:
    return SearchConfig(**{"task": "Swimmer-v5", "samples": 6, "iterations": 3, **overrides})


def test_main_table_methods_set_the_paper_switches():
    cfgs = {label: _config(ov) for _, label, ov in main_table.METHODS}
    assert cfgs["eureka"].method == "eureka"
    assert cfgs["no_ir"].mode == "no_intrinsic"
    assert cfgs["no_sr"].mode == "no_state"
    assert cfgs["lesr"].mode == "lesr" and cfgs["lesr"].feedback == "lipschitz"
    # Iteration and sample counts: w/o FB is one iteration of 10 samples.
    assert cfgs["no_fb"].effective_counts() == (10, 1)
    assert cfgs["lesr"].effective_counts() == (6, 3)
    assert cfgs["eureka"].effective_counts() == (6, 3)  # same K and I as LESR


def test_appendix_searches_set_the_paper_switches():
    cfgs = {label: _config(ov) for _, label, ov in ablations_appendix._SEARCHES}
    assert cfgs["no_er"].mode == "intrinsic_only"
    assert cfgs["no_lc"].feedback == "none"
    assert cfgs["dr_k3"].feedback == "return" and cfgs["dr_k3"].effective_counts() == (3, 3)
    assert cfgs["sn_k3"].feedback == "spectral" and cfgs["sn_k3"].effective_counts() == (3, 3)
    assert cfgs["lesr_k3"].effective_counts() == (3, 3)
    assert dict(ablations_appendix._RETRAINS) == {
        "Directly Intrinsic": "intrinsic_only",
        "drop source": "drop_source",
    }


@pytest.mark.parametrize(
    ("mode", "key", "width"),
    [
        ("lesr", "joint_state", 18),
        ("no_intrinsic", "joint_state", 18),
        ("no_state", "source_state", 8),
        ("drop_source", "lesr_features", 10),
        ("intrinsic_only", "joint_state", 18),
    ],
)
def test_each_mode_feeds_the_networks_its_key(checked, mode, key, width):
    assert policy_key(mode) == key
    td = make_env(SWIMMER, checked, mode=mode, seed=0).rollout(3)
    assert td[key].shape == (3, width)


@pytest.mark.parametrize(
    ("mode", "ext", "intr"),
    [
        ("lesr", 1.0, SWIMMER.intrinsic_weight),
        ("no_intrinsic", 1.0, 0.0),  # w/o IR
        ("no_state", 1.0, SWIMMER.intrinsic_weight),  # w/o SR keeps the intrinsic reward
        ("intrinsic_only", 0.0, 1.0),  # Directly Intrinsic, w/o ER, EUREKA-style
    ],
)
def test_each_mode_trains_on_its_reward(checked, mode, ext, intr):
    nxt = make_env(SWIMMER, checked, mode=mode, seed=0).rollout(4)["next"]
    assert nxt["intrinsic_reward"].abs().sum() > 0  # always computed
    want = ext * nxt["extrinsic_reward"] + intr * nxt["intrinsic_reward"]
    torch.testing.assert_close(nxt["reward"], want)


def test_without_lc_the_analysis_prompt_has_no_constants():
    from lesr_torchrl.prompts import analysis_prompt

    cand = {
        "code": PAIR,
        "score": 12.0,
        "status": "ok",
        "error": "",
        "lipschitz": [0.123456] * 18,
        "lipschitz_names": [f"d{i}" for i in range(18)],
        "source_dim": 8,
    }
    with_lc = analysis_prompt(SWIMMER, [cand], feedback="lipschitz")
    without = analysis_prompt(SWIMMER, [cand], feedback="none")
    assert "Lipschitz" in with_lc and "0.1235" in with_lc
    assert "Lipschitz" not in without and "0.1235" not in without
    assert "12" in without  # the score stays


# ------------------------------------------------------------------ categorizer


@pytest.mark.parametrize(
    ("body", "want"),
    [
        # list built with append, then np.array
        (
            "    f = []\n    f.append(np.sin(s[0]))\n    f.append(s[1] - s[2])\n"
            "    return np.concatenate([s, np.array(f)])\n",
            ["c1: cosine or sine of the angles", "c2: relative angles between adjacent links"],
        ),
        # hstack of a velocity norm and a batched-style index
        (
            "    speed = np.linalg.norm(s[3:5])\n    return np.hstack((s, speed, s[..., 3] * 0.04))\n",
            ["c3: kinetic energy", "c4: distance moved"],
        ),
        # append with a list; sum of rotor speeds; arctan2
        (
            "    torque = np.sum(s[6:8])\n    heading = np.arctan2(s[4], s[3])\n"
            "    return np.append(s, [torque, heading])\n",
            ["arctan2 of forward_velocity+velocity", "c5: sum of torques"],
        ),
        # copy of the source first, then np.r_
        (
            "    x = np.asarray(s).copy()\n    e = 0.5 * (s[3] ** 2 + s[4] ** 2)\n"
            "    return np.r_[x, e, np.cos(s[1]) * s[3]]\n",
            ["c3: kinetic energy", "sin/cos of forward_velocity+angle"],
        ),
    ],
)
def test_categorizer_reads_dims_and_operations(body, want):
    code = "import numpy as np\n\ndef revise_state(s):\n" + body
    assert consistency.categorize(code, SWIMMER) == want


def test_categorizer_terms_and_generic_names():
    code = (
        "import numpy as np\n"
        "def revise_state(s):\n"
        "    d = np.sqrt((s[3] - s[25]) ** 2 + (s[4] - s[26]) ** 2)\n"
        "    return np.concatenate([s, [d, s[0] * s[1]]])\n"
    )
    terms = consistency.feature_terms(code, 31)
    assert terms[0]["dims"] == [3, 4, 25, 26]
    assert terms[0]["ops"] == ["sqrt/norm", "square", "difference", "sum"]
    assert terms[1] == {"dims": [0, 1], "ops": ["product"], "source": "s[0] * s[1]"}
    # FetchPush: s[3:6] is the object's position, s[25:28] the goal.
    cats = consistency.categorize(code, get_task("FetchPush"))
    assert cats == ["product of position", "sqrt/norm of goal+position"]


def test_categorizer_on_the_example_pair():
    assert consistency.categorize(PAIR, SWIMMER) == [
        "c1: cosine or sine of the angles",
        "c2: relative angles between adjacent links",
        "c3: kinetic energy",
    ]


# ---------------------------------------------------------- Lipschitz analysis


def test_lipschitz_datasets_from_a_rollout(checked):
    from torchrl.envs.utils import RandomPolicy

    from lesr_torchrl.codegen import load_pair
    from lesr_torchrl.monitor import dataset_lipschitz

    env = make_env(SWIMMER, checked, mode="lesr", seed=0)
    s, fs, r = lipschitz_analysis.build_datasets(env, RandomPolicy(env.action_spec), 2, 50)
    assert s.shape == (100, 8) and fs.shape == (100, 18) and r.shape == (100,)
    np.testing.assert_allclose(fs[:, :8], s)  # F(s) keeps the source state first
    revise_state, _ = load_pair(PAIR)
    np.testing.assert_allclose(fs[5], revise_state(s[5].astype(np.float64)), rtol=1e-5, atol=1e-6)
    l1, l2 = dataset_lipschitz(s, r), dataset_lipschitz(fs, r)
    assert 0 < l2 <= l1 + 1e-12


# ------------------------------------------------------------- a tiny real cell

_TINY = _paper.Budget(
    samples=1,
    iterations=2,
    n_small=200,
    n_final=200,
    seeds=(0,),
    train_overrides={"random_steps": 100, "eval_every": 100, "eval_episodes": 1},
    name="test",
)


def _args(out: Path) -> argparse.Namespace:
    return argparse.Namespace(
        out=out, executor="inline", ray_address=None, max_workers=1, llm="offline", reuse=[]
    )


@pytest.mark.timeout(500)
def test_eureka_cell_end_to_end_and_cached(tmp_path):
    args = _args(tmp_path)
    run = _paper.search_cell("Hopper-v5", "eureka", args, _TINY, method="eureka")
    run_dir = Path(run["run_dir"])
    assert len(run["candidates"]) == 2  # K x I
    assert run["final"]["method"] == "eureka"
    assert run["final"]["baseline"]["scores"] and run["final"]["best"]["scores"]
    # The best code is a reward-only pair: no extra features.
    assert "def compute_reward" in run["best_code"]
    assert run["best"]["n_features"] == 0
    # Iteration 1 was asked with the reward reflection: scores and component stats.
    feedback = (run_dir / "iter_0" / "feedback.md").read_text()
    assert "Reward function 1: score" in feedback and "component statistics" in feedback
    config = json.loads((run_dir / "iter_0" / "cand_0" / "result.json").read_text())["config"]
    assert config["mode"] == "intrinsic_only"
    # Rerunning reads the finished cell: no new LLM request, same figures.
    again = _paper.search_cell("Hopper-v5", "eureka", args, _TINY, method="eureka")
    assert again["n_requests"] == run["n_requests"] and again["final"] == run["final"]
    # The consistency script categorizes finished runs.
    figures = consistency.main(
        ["--task", "Hopper-v5", "--runs", str(run_dir), "--out", str(tmp_path)]
    )
    assert figures["runs"][0]["categories"] == []  # the identity revise_state adds nothing
    assert (tmp_path / "consistency.md").exists() and (tmp_path / "consistency.png").exists()


def test_cells_and_improvements_in_the_papers_form():
    assert _paper.cell_text(164.2, 7.63, "return") == "164.2±7.6"
    assert _paper.cell_text(0.912, 0.081, "success") == "0.91±0.08"
    assert _paper.improvement_text(_paper.improvement(164.2, 84.9, "return")) == "93%"
    assert _paper.improvement_text(_paper.improvement(0.91, 0.07, "success")) == "84%"
    assert _paper.mean_std([1.0, 3.0, float("nan")]) == (2.0, 1.0)


def test_toy_value_map_and_reward():
    import td3_lesr
    import toy_pointmaze

    from lesr_torchrl.codegen import load_pair

    task_id = toy_pointmaze.TASK
    # The toy's reward is the paper's -distance, not gymnasium-robotics' exp(-distance).
    assert get_task(task_id).reward.endswith(":pointmaze_negative_distance")
    verdict = check_code(toy_pointmaze.DISTANCE_PAIR, get_task(task_id))
    assert verdict.accepted and verdict.checked.n_features == 1
    env = make_env(task_id, verdict.checked, mode="no_intrinsic", seed=0)
    actor, qvalue, _ = td3_lesr.make_td3_agent(env, "joint_state", [16, 16], 0.1)
    revise_state, _ = load_pair(toy_pointmaze.DISTANCE_PAIR)
    xs, ys, values = toy_pointmaze.value_map(
        actor, qvalue, "joint_state", (3.5, 3.5), revise_state, cells=5
    )
    assert values.shape == (5, 5) and np.isfinite(values).all()
    assert xs[0] == -xs[-1] and ys[0] == -ys[-1] and xs[-1] > 3.5


def test_best_pairs_name_iteration_sample_and_shared_code():
    runs = {
        "LESR(Ours)": {"best": {"iteration": 0, "sample": 1, "score": 3.0}, "best_code": "a"},
        "LESR w/o LC": {"best": {"iteration": 0, "sample": 1, "score": 3.0}, "best_code": "a"},
        "LESR(SN)": {"best": {"iteration": 1, "sample": 0, "score": 4.0}, "best_code": "b"},
        "broken": {"best": {}, "best_code": None},
    }
    pairs = _paper.best_pairs(runs)
    assert pairs["LESR w/o LC"] == {
        "iteration": 0, "sample": 1, "search_score": 3.0, "same_code_as": "LESR(Ours)",
    }  # fmt: skip
    assert pairs["LESR(SN)"]["same_code_as"] is None and pairs["broken"]["iteration"] is None
    note = _paper.best_pairs_note({"Swimmer-v5": {"best_pairs": pairs}})
    assert "LESR w/o LC: iteration 0, sample 1 (the same code as LESR(Ours))" in note
    assert "LESR(SN): iteration 1, sample 0;" in note and "broken: none." in note

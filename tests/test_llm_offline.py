"""The offline proposer: valid answers for every task, diverse samples, and answers
that change with the Lipschitz feedback."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lesr_torchrl.codegen import (
    check_answer,
    extract_code,
    features_in_code,
    load_pair,
    source_states,
)
from lesr_torchrl.llm import PermanentLLMError, Request, make_llm
from lesr_torchrl.llm.offline import OFFLINE_MARKER, OfflineProposer
from lesr_torchrl.llm.offline_features import FEATURE_CATEGORIES, feature_catalogue
from lesr_torchrl.tasks import get_task, list_tasks

__all__: list[str] = []

pytestmark = pytest.mark.timeout(300)

TASK_IDS = [t.id for t in list_tasks()]
K = 6  # the paper's samples per iteration


def _req(task_id, *, iteration=0, sample=0, kind="propose", feedback=None, **extra):
    meta = {"task_id": task_id, "iteration": iteration, "sample": sample, "kind": kind}
    if feedback is not None:
        meta["feedback"] = feedback
    meta.update(extra)
    return Request(messages=({"role": "user", "content": f"prompt for {task_id}"},), meta=meta)


def _feedback(task, answers, worst, *, best=0, scores=None):
    """Candidates in the shape the search feeds back: feature ``worst`` gets the
    largest Lipschitz constant of every candidate that has it."""
    out = []
    for k, text in enumerate(answers):
        code = extract_code(text)
        feats = features_in_code(code)
        d = task.source_dim
        lip = [0.5] * d + [0.1 * (j + 1) for j in range(len(feats))]
        if worst in feats:
            lip[d + feats.index(worst)] = 50.0
        out.append(
            {
                "code": code,
                "score": (scores or [10.0 if k == best else 1.0] * len(answers))[k],
                "status": "ok",
                "error": "",
                "lipschitz": lip,
                "lipschitz_names": [x.name for x in task.dims]
                + [f"lesr_{j}" for j in range(len(feats))],
                "source_dim": d,
            }
        )
    return out


@pytest.mark.parametrize("task_id", TASK_IDS)
def test_answers_pass_the_checker_for_every_task(task_id):
    task = get_task(task_id)
    llm = OfflineProposer(seed=0)
    states = source_states(task, 64)
    first = [llm.complete(_req(task_id, sample=k)).text for k in range(2)]
    worst = features_in_code(extract_code(first[0]))[-1]
    second = llm.complete(_req(task_id, iteration=1, feedback=_feedback(task, first, worst))).text
    for text in [*first, second]:
        assert text.splitlines()[0] == OFFLINE_MARKER
        verdict = check_answer(text, task, states=states)
        assert verdict.accepted, (verdict.stage, verdict.reason)
        assert verdict.checked.batched  # same result on a 2-D batch
        assert verdict.checked.n_features == len(features_in_code(verdict.code)) >= 1
        assert verdict.warnings == ()


def test_values_match_hand_computation():
    # PointMaze-Toy: ball at (0, 0), goal at (3, 4): distance 5, direction (0.6, 0.8),
    # and the intrinsic reward is minus the distance.
    task = get_task("PointMaze-Toy")
    llm = OfflineProposer(seed=0)
    # Every feature of the catalogue at once.
    code = llm.code(task, list(feature_catalogue(task)), [("dist_ball_to_goal", -1.0)])
    names = features_in_code(code)
    assert len(names) == 5
    revise_state, intrinsic_reward = load_pair(code)
    s = np.array([0.0, 0.0, 3.0, 4.0])
    u = np.asarray(revise_state(s))
    got = dict(zip(names, u[4:], strict=True))
    np.testing.assert_array_equal(u[:4], s)
    assert got["dist_ball_to_goal"] == pytest.approx(5.0)
    assert got["dir_ball_to_goal_x"] == pytest.approx(0.6, abs=1e-6)
    assert got["dir_ball_to_goal_y"] == pytest.approx(0.8, abs=1e-6)
    assert got["offset_ball_to_goal_y"] == pytest.approx(4.0)
    assert intrinsic_reward(u) == pytest.approx(-5.0)

    # Swimmer: cos / sin of the tip angle, forward velocity reward.
    task = get_task("Swimmer-v5")
    code = extract_code(llm.complete(_req(task.id, sample=0)).text)
    names = features_in_code(code)
    revise_state, intrinsic_reward = load_pair(code)
    s = np.array([0.3, -0.2, 0.1, 1.5, 0.2, 0.0, 0.4, -0.4])
    got = dict(zip(names, np.asarray(revise_state(s))[8:], strict=True))
    assert got["cos_tip_angle"] == pytest.approx(math.cos(0.3))
    assert got["sin_tip_angle"] == pytest.approx(math.sin(0.3))
    assert got["forward_velocity"] == pytest.approx(1.5)
    assert intrinsic_reward(revise_state(s)) == pytest.approx(1.5)
    assert intrinsic_reward(revise_state(s * 1e3)) == 100.0  # clipped


def test_catalogue_is_inspectable():
    cat = feature_catalogue(get_task("Ant-v5"))
    assert {f.category for f in cat} <= set(FEATURE_CATEGORIES)
    by_name = {f.name: f for f in cat}
    assert by_name["forward_velocity"].role == "progress"
    assert by_name["torso_quat_upright"].expr == "(1.0 - 2.0 * (s[..., 2] ** 2 + s[..., 3] ** 2))"
    assert by_name["kinetic_energy"].category == "kinetic_energy"
    fetch = {f.name: f for f in feature_catalogue(get_task("FetchPush"))}
    assert fetch["dist_object_to_goal"].role == "final_goal_distance"
    assert fetch["dist_object_to_goal"].uses == (3, 4, 5, 25, 26, 27)
    walker = {f.name: f for f in feature_catalogue(get_task("Walker2d-SplitLegs"))}
    assert walker["lr_split_thigh"].role == "split"


def test_reward_follows_the_task_objective():
    llm = OfflineProposer()
    plans = {
        tid: llm.choose_features(get_task(tid))[1]
        for tid in (
            "Hopper-v5",
            "FetchPush",
            "Walker2d-Jump",
            "Walker2d-SplitLegs",
            "AdroitHandDoor",
        )
    }
    assert plans["Hopper-v5"] == [("forward_velocity", 1.0)]
    assert plans["FetchPush"] == [("dist_object_to_goal", -1.0), ("dist_grip_to_object", -0.5)]
    assert plans["Walker2d-Jump"] == [("torso_z_height", 2.0)]
    assert plans["Walker2d-SplitLegs"] == [("lr_split_thigh", 1.0)]
    assert plans["AdroitHandDoor"] == [("dist_palm_to_handle", -1.0)]


@pytest.mark.parametrize("task_id", TASK_IDS)
def test_k_samples_differ_and_work_on_one_state_and_a_batch(task_id):
    task = get_task(task_id)
    llm = OfflineProposer(seed=3)
    texts = [c.text for c in llm.complete_many([_req(task_id, sample=k) for k in range(K)])]
    assert len(set(texts)) == K
    states = np.random.default_rng(0).normal(size=(8, task.source_dim))
    for text in texts:
        revise_state, intrinsic_reward = load_pair(extract_code(text))
        batch = np.asarray(revise_state(states))
        rows = np.stack([np.asarray(revise_state(s)) for s in states])
        np.testing.assert_allclose(batch, rows, rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(batch[:, : task.source_dim], states)
        r = np.array([intrinsic_reward(u) for u in rows])
        assert np.isfinite(r).all() and np.abs(r).max() <= 100.0
        # The reward reads extra dims only: changing a source dim inside the
        # features' array does not matter once they are computed.
        u = rows[0].copy()
        u[: task.source_dim] += 1.0
        assert intrinsic_reward(u) == intrinsic_reward(rows[0])


def test_deterministic_and_seeded():
    reqs = [_req("Walker2d-v5", sample=k) for k in range(K)]
    a = [c.text for c in OfflineProposer(seed=1).complete_many(reqs)]
    b = [c.text for c in OfflineProposer(seed=1).complete_many(reqs)]
    c = [c.text for c in OfflineProposer(seed=2).complete_many(reqs)]
    assert a == b
    # The first sample is the seed-independent canonical mix; the others are drawn.
    assert extract_code(a[0]) == extract_code(c[0])
    assert [extract_code(t) for t in a[1:]] != [extract_code(t) for t in c[1:]]


def test_feedback_drops_the_worst_feature_and_keeps_the_best():
    task = get_task("Walker2d-v5")
    llm = OfflineProposer(seed=0)
    first = [c.text for c in llm.complete_many([_req(task.id, sample=k) for k in range(K)])]
    feats = [features_in_code(extract_code(t)) for t in first]
    # The worst constant goes to a feature several candidates share.
    worst = "cos_torso_angle"
    assert sum(worst in f for f in feats) >= 2
    best = next(k for k, f in enumerate(feats) if worst in f and len(f) > 3)
    feedback = _feedback(task, first, worst, best=best)

    second = [
        c.text
        for c in llm.complete_many(
            [_req(task.id, iteration=1, sample=k, feedback=feedback) for k in range(K)]
        )
    ]
    second_feats = [features_in_code(extract_code(t)) for t in second]
    assert all(worst not in f for f in second_feats)
    kept = [n for n in feats[best] if n != worst]
    assert all(set(kept) <= set(f) for f in second_feats)
    assert len(set(second)) == K
    # Without the feedback the same iteration's answers differ from these.
    plain = [llm.complete(_req(task.id, iteration=1, sample=k)).text for k in range(K)]
    assert plain != second
    assert f"candidate {best} scored best (10)" in second[0]
    assert f"{worst} (50)" in second[0]


def _second_round(llm, task, feedback):
    return [
        features_in_code(extract_code(c.text))
        for c in llm.complete_many(
            [_req(task.id, iteration=1, sample=k, feedback=feedback) for k in range(K)]
        )
    ]


def test_feedback_variants_lead_to_different_answers():
    """w/o LC, LESR(SN) and LESR see the same candidates through their own prompt's
    view (search.visible_feedback) and so answer differently."""
    from lesr_torchrl.search import visible_feedback

    task = get_task("Walker2d-v5")
    llm = OfflineProposer(seed=0)
    first = [c.text for c in llm.complete_many([_req(task.id, sample=k) for k in range(K)])]
    feats = [features_in_code(extract_code(t)) for t in first]
    worst = "cos_torso_angle"
    best = next(k for k, f in enumerate(feats) if worst in f and len(f) > 3)
    records = _feedback(task, first, worst, best=best)
    # critics: the best-scoring candidate is the roughest; candidate `smooth` (second
    # best score) is the smoothest of the better half
    smooth = next(k for k in range(K) if k != best)
    for k, rec in enumerate(records):
        rec["score"] = 10.0 if k == best else (8.0 if k == smooth else 1.0 + k * 0.1)
        rec["spectral_norm"] = 900.0 if k == best else (5.0 if k == smooth else 50.0 + k)

    lc = _second_round(llm, task, visible_feedback(records, "lipschitz"))
    assert all(worst not in f for f in lc)

    no_lc = _second_round(llm, task, visible_feedback(records, "none"))
    # no constants: nothing is dropped, the best candidate's features are all kept
    assert all(set(feats[best]) <= set(f) for f in no_lc)
    assert no_lc != lc

    sn = _second_round(llm, task, visible_feedback(records, "spectral"))
    # built on the smoothest critic of the better half, not on the best score
    assert all(set(feats[smooth]) <= set(f) for f in sn)
    only_roughest = [n for n in feats[best] if n not in feats[smooth]]
    gone = [n for n in only_roughest if all(n not in f for f in sn)]
    assert gone  # the roughest critic's own features are dropped (up to a third)
    assert sn != lc and sn != no_lc
    text = llm.complete(_req(task.id, iteration=1, feedback=visible_feedback(records, "spectral")))
    assert f"candidate {smooth} (8) had the smoothest critic" in text.text
    dropped_line = next(x for x in text.text.splitlines() if x.startswith("The roughest critic"))
    assert all(n in dropped_line for n in gone)
    analysis = llm.complete(
        _req(task.id, kind="analysis", feedback=visible_feedback(records, "spectral"))
    ).text
    assert "critic spectral-norm bound 900" in analysis and "Lipschitz" not in analysis


def test_feedback_banning_the_reward_feature_moves_the_reward():
    task = get_task("Hopper-v5")
    llm = OfflineProposer(seed=0)
    first = [llm.complete(_req(task.id, sample=k)).text for k in range(2)]
    feedback = _feedback(task, first, "forward_velocity")
    feats, reward = llm.choose_features(task, iteration=1, feedback=feedback)
    assert "forward_velocity" not in [f.name for f in feats]
    assert reward == [("forward_velocity_upright", 1.0)]


def test_analysis_is_derived_from_the_numbers():
    task = get_task("Swimmer-v5")
    llm = OfflineProposer(seed=0)
    first = [llm.complete(_req(task.id, sample=k)).text for k in range(3)]
    feedback = _feedback(task, first, "forward_velocity", best=2)
    feedback[1]["status"] = "failed"
    feedback[1]["error"] = "ValueError: training diverged at step 4000"
    text = llm.complete(_req(task.id, kind="analysis", feedback=feedback)).text
    assert text.splitlines()[0] == OFFLINE_MARKER
    assert "Candidate 2 performed best (10)" in text
    assert "forward_velocity (50)" in text
    assert "status failed" in text and "training diverged at step 4000" in text
    assert "```python" not in text


def test_retry_answers_properly():
    llm = OfflineProposer(seed=0)
    text = llm.complete(
        _req("Hopper-v5", kind="retry", sample=1, error="revise_state returned NaN")
    ).text
    assert "(revise_state returned NaN); here is a corrected one." in text
    assert check_answer(text, "Hopper-v5").accepted


def test_request_without_task_is_a_clear_error():
    with pytest.raises(
        PermanentLLMError, match=r"needs the task: build requests with a context naming task_id"
    ):
        OfflineProposer().complete(Request(messages=({"role": "user", "content": "hi"},)))
    # The task can also come with the proposer.
    llm = make_llm("offline", task=get_task("Hopper-v5"))
    assert (
        "def revise_state"
        in llm.complete(Request(messages=({"role": "user", "content": "hi"},))).text
    )
    assert llm.usage_totals()["total_tokens"] == 0 and llm.estimated_cost_usd() is None


@pytest.mark.parametrize("kind", ["propose", "analysis", "retry"])
def test_task_as_a_plain_dict_gets_the_same_answer(kind):
    # The search passes the task as ``task.to_dict()``: a plain value, as every meta entry.
    task = get_task("Swimmer-v5")
    llm = OfflineProposer(seed=2)
    answers = [llm.complete(_req("Swimmer-v5", iteration=0, sample=k)).text for k in range(3)]
    feedback = _feedback(task, answers, features_in_code(extract_code(answers[0]))[0])
    texts = []
    for value in (task, task.to_dict()):
        request = _req(None, iteration=1, sample=3, kind=kind, feedback=feedback, task=value)
        texts.append(OfflineProposer(seed=2).complete(request).text)
    assert texts[0] == texts[1]
    assert texts[0].startswith(OFFLINE_MARKER)


def test_old_offline_paths_still_import():
    from lesr_torchrl import codegen, llm
    from lesr_torchrl.llm import offline

    assert offline.features_in_code is codegen.features_in_code
    assert offline.feature_catalogue is llm.feature_catalogue

"""Task registry: every paper task builds, resets and steps; its source state matches
the real env's physics; success rules, custom rewards and user tasks work."""

from __future__ import annotations

import json
import textwrap

import numpy as np
import pytest

from lesr_torchrl.tasks import (
    DIM_KINDS,
    PAPER_TASK_IDS,
    StateDim,
    SuccessRule,
    Task,
    flatten_source_state,
    get_task,
    list_tasks,
    load_task_file,
    make_gym_env,
    register_task,
    registry,
    sample_source_states,
)
from lesr_torchrl.tasks import custom_rewards as cr

EXPECTED_IDS = (
    "HalfCheetah-v5",
    "Hopper-v5",
    "Walker2d-v5",
    "Ant-v5",
    "Swimmer-v5",
    "AntMaze-Open",
    "AntMaze-Medium",
    "AntMaze-Large",
    "FetchPush",
    "AdroitHandDoor",
    "AdroitHandHammer",
    "PointMaze-Toy",
)
EXPECTED_DIMS = {
    "HalfCheetah-v5": (17, 6),
    "Hopper-v5": (11, 3),
    "Walker2d-v5": (17, 6),
    "Ant-v5": (27, 8),
    "Swimmer-v5": (8, 2),
    "AntMaze-Open": (31, 8),
    "AntMaze-Medium": (31, 8),
    "AntMaze-Large": (31, 8),
    "FetchPush": (28, 4),
    "AdroitHandDoor": (39, 28),
    "AdroitHandHammer": (46, 26),
    "PointMaze-Toy": (4, 2),
    "Walker2d-Jump": (17, 6),
    "Walker2d-SplitLegs": (17, 6),
}
ALL_IDS = tuple(EXPECTED_DIMS)


@pytest.fixture
def scratch_ids():
    """Ids registered by a test, removed afterwards so tests stay independent."""
    ids: list[str] = []
    yield ids
    for task_id in ids:
        registry._REGISTRY.pop(task_id, None)


# ----- registry contents ----------------------------------------------------------


def test_paper_tasks_registered_in_order():
    assert PAPER_TASK_IDS == EXPECTED_IDS
    ids = [t.id for t in list_tasks()]
    assert ids[: len(EXPECTED_IDS)] == list(EXPECTED_IDS)
    assert {"Walker2d-Jump", "Walker2d-SplitLegs"} <= set(ids)


@pytest.mark.parametrize("task_id", ALL_IDS)
def test_dims_are_described_once_each(task_id):
    task = get_task(task_id)
    assert (task.source_dim, task.action_dim) == EXPECTED_DIMS[task_id]
    assert [d.index for d in task.dims] == list(range(task.source_dim))
    assert len({d.name for d in task.dims}) == task.source_dim
    for d in task.dims:
        assert d.description.strip() and d.kinds
        assert set(d.kinds) <= set(DIM_KINDS), d
    assert task.description.strip()


def test_metric_weight_and_rules_follow_the_paper():
    for task in list_tasks():
        if task.family in ("mujoco", "custom"):
            assert task.metric == "return" and task.success is None
            assert task.intrinsic_weight == 0.02 and not task.goal_hint
        else:
            assert task.metric == "success" and task.intrinsic_weight == 0.2 and task.goal_hint
            assert task.success.terminate
    assert get_task("FetchPush").success == SuccessRule("abs_reward_below", 0.05)
    assert get_task("AdroitHandDoor").success == SuccessRule("abs_reward_above", 18.0)
    assert get_task("AdroitHandHammer").success == SuccessRule("abs_reward_above", 22.5)
    for size in ("Open", "Medium", "Large"):
        task = get_task(f"AntMaze-{size}")
        assert task.success == SuccessRule("info", info_key="success")
        assert task.env_kwargs["continuing_task"] is False
        assert task.env_kwargs["reset_target"] is False
        assert "Dense" in task.env_id
    assert get_task("Ant-v5").env_kwargs == {"include_cfrc_ext_in_observation": False}


def test_kind_tags_are_consistent_with_units():
    """The offline proposer trusts the tags: check them against the units."""
    for task in list_tasks():
        for d in task.dims:
            if d.unit == "rad":
                assert "angle" in d.kinds, (task.id, d.name)
            if d.unit in ("rad/s", "rad/step"):
                assert "angular_velocity" in d.kinds, (task.id, d.name)
            if d.unit in ("m/s", "m/step"):
                assert "velocity" in d.kinds, (task.id, d.name)
            if "angle" in d.kinds:
                assert d.unit == "rad", (task.id, d.name)
            if "quaternion" in d.kinds:
                assert len(task.groups()[d.group]) == 4
        forward = task.dims_with("forward_velocity")
        if task.family == "robotics":
            assert forward == () and task.pairs(), task.id
        else:
            assert len(forward) == 1 and not task.dims_with("goal"), task.id


def test_groups_and_pairs():
    push = get_task("FetchPush")
    assert push.groups()["goal_pos"] == (25, 26, 27)
    assert push.pairs() == [((0, 1, 2), (3, 4, 5)), ((3, 4, 5), (25, 26, 27))]
    assert get_task("PointMaze-Toy").pairs() == [((0, 1), (2, 3))]
    assert get_task("AntMaze-Large").pairs() == [((27, 28), (29, 30))]
    assert get_task("Ant-v5").groups()["torso_quat"] == (1, 2, 3, 4)
    assert get_task("AdroitHandDoor").pairs() == [((29, 30, 31), (32, 33, 34))]
    for task in list_tasks():
        for pos, goal in task.pairs():
            assert len(pos) == len(goal)


def test_unknown_task_lists_known_ids():
    with pytest.raises(KeyError, match="Swimmer-v5"):
        get_task("NoSuchTask-v0")


@pytest.mark.parametrize("task_id", ALL_IDS)
def test_to_dict_round_trip(task_id):
    task = get_task(task_id)
    data = json.loads(json.dumps(task.to_dict()))
    assert Task.from_dict(data) == task


# ----- real envs --------------------------------------------------------------------


def _manual_source(task, obs):
    """Brute-force reference of flatten_source_state."""
    if not isinstance(obs, dict):
        return np.asarray(obs, dtype=np.float64).ravel()
    parts = task.obs_parts or (("observation", None), ("desired_goal", None))
    out = []
    for key, idx in parts:
        values = list(np.asarray(obs[key], dtype=np.float64).ravel())
        out += values if idx is None else [values[i] for i in idx]
    return np.array(out)


@pytest.mark.parametrize("task_id", ALL_IDS)
def test_env_constructs_resets_steps(task_id):
    import gymnasium as gym

    task = get_task(task_id)
    env = make_gym_env(task, seed=0)
    try:
        assert env.action_space.shape == (task.action_dim,)
        assert env.spec.max_episode_steps == task.max_episode_steps
        # The recorded limit is the env's own registered default.
        assert gym.spec(task.env_id).max_episode_steps == task.max_episode_steps
        obs, _ = env.reset(seed=0)
        s = flatten_source_state(task, obs)
        assert s.shape == (task.source_dim,) and s.dtype == np.float64
        np.testing.assert_array_equal(s, _manual_source(task, obs))
        for _ in range(3):
            obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
            s = flatten_source_state(task, obs)
            assert s.shape == (task.source_dim,) and np.all(np.isfinite(s))
            np.testing.assert_array_equal(s, _manual_source(task, obs))
            assert np.isfinite(reward)
            if task.success is None:
                assert not info.get("success", False)
            else:
                assert isinstance(info["success"], bool)
        _check_physics(task, env.unwrapped, s, obs)
    finally:
        env.close()


def _check_physics(task, raw, s, obs):
    """The described meaning of key dims against the simulator's own data."""
    qpos, qvel = raw.data.qpos, raw.data.qvel
    if task.env_id in ("Hopper-v5", "Walker2d-v5", "HalfCheetah-v5"):
        assert s[0] == pytest.approx(qpos[1])  # height (rootz)
        assert s[1] == pytest.approx(qpos[2])  # pitch (rooty)
        fwd = task.dims_with("forward_velocity")[0]
        assert s[fwd] == pytest.approx(qvel[0])  # x velocity
        assert task.dims[fwd].name.endswith(("vx", "x_velocity"))
    elif task.id == "Ant-v5":
        assert s[0] == pytest.approx(qpos[2])
        np.testing.assert_allclose(s[1:5], qpos[3:7])  # quaternion w, x, y, z
        np.testing.assert_allclose(s[13:16], qvel[0:3])
    elif task.id == "Swimmer-v5":
        np.testing.assert_allclose(s[:3], qpos[2:5])
        np.testing.assert_allclose(s[3:], qvel)
    elif task.id.startswith("AntMaze"):
        np.testing.assert_allclose(s[27:29], obs["achieved_goal"])
        np.testing.assert_allclose(s[29:31], obs["desired_goal"])
        np.testing.assert_allclose(s[27:29], raw.ant_env.data.qpos[:2])
        assert s[0] == pytest.approx(raw.ant_env.data.qpos[2])
    elif task.id == "FetchPush":
        np.testing.assert_allclose(s[3:6], obs["achieved_goal"])
        np.testing.assert_allclose(s[6:9], s[3:6] - s[0:3])
        np.testing.assert_allclose(s[25:28], obs["desired_goal"])
    elif task.id == "PointMaze-Toy":
        np.testing.assert_allclose(s[0:2], raw.point_env.data.qpos[:2])
        np.testing.assert_allclose(s[2:4], raw.goal)
    elif task.id == "AdroitHandDoor":
        assert s[28] == pytest.approx(qpos[raw.door_hinge_addrs])
        np.testing.assert_allclose(s[35:38], s[29:32] - s[32:35])
        assert s[38] in (-1.0, 1.0)
    elif task.id == "AdroitHandHammer":
        np.testing.assert_allclose(s[36:39], raw.data.xpos[raw.obj_body_id])
        np.testing.assert_allclose(s[33:36], raw.data.site_xpos[raw.S_grasp_site_id])


def test_pointmaze_toy_goes_bottom_left_to_top_right():
    env = make_gym_env("PointMaze-Toy", seed=1)
    try:
        s = flatten_source_state("PointMaze-Toy", env.reset(seed=1)[0])
    finally:
        env.close()
    # 10 x 10 map of 1 m cells: start cell centre (-3.5, -3.5), goal (3.5, 3.5), +-0.25 m noise.
    np.testing.assert_allclose(s[:2], [-3.5, -3.5], atol=0.25 + 1e-9)
    np.testing.assert_allclose(s[2:], [3.5, 3.5], atol=0.25 + 1e-9)


def test_flatten_rejects_wrong_sizes():
    with pytest.raises(ValueError, match="include_cfrc_ext_in_observation=False"):
        flatten_source_state("Ant-v5", np.zeros(105))
    with pytest.raises(ValueError, match="describes 8"):
        flatten_source_state("Swimmer-v5", np.zeros(9))
    with pytest.raises(ValueError, match="keys"):
        flatten_source_state("FetchPush", {"observation": np.zeros(25)})
    # A batch of dict observations keeps its leading dimension.
    batch = {"observation": np.ones((5, 4)), "desired_goal": np.zeros((5, 2))}
    assert flatten_source_state("PointMaze-Toy", batch).shape == (5, 4)


def test_sample_source_states_is_deterministic_and_crosses_episodes():
    a = sample_source_states("FetchPush", n=60, seed=3)  # episodes last 50 steps
    b = sample_source_states("FetchPush", n=60, seed=3)
    c = sample_source_states("FetchPush", n=60, seed=4)
    assert a.shape == (60, 28)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    # The goal is fixed within an episode and redrawn at the reset after step 50.
    np.testing.assert_array_equal(a[0, 25:], a[49, 25:])
    assert not np.array_equal(a[0, 25:], a[55, 25:])
    s = sample_source_states("Hopper-v5", n=16, seed=0)
    assert s.shape == (16, 11) and len(np.unique(s[:, 0])) > 1


# ----- success rules ----------------------------------------------------------------


def test_success_rule_hand_values():
    below = SuccessRule("abs_reward_below", 0.05)
    assert below.is_success(-0.049, {}) and below.is_success(0.0, {})
    assert not below.is_success(-0.05, {}) and not below.is_success(-0.3, {})
    above = SuccessRule("abs_reward_above", 0.9 * 20)
    assert above.is_success(18.01, {}) and above.is_success(-18.01, {})
    assert not above.is_success(18.0, {}) and not above.is_success(10.0, {})
    info = SuccessRule("info", info_key="success")
    assert info.is_success(-5.0, {"success": True})
    assert not info.is_success(0.0, {"success": False}) and not info.is_success(0.0, {})


def test_success_wrapper_on_real_fetchpush():
    env = make_gym_env("FetchPush", seed=0)
    try:
        obs, _ = env.reset(seed=0)
        zero = np.zeros(4)
        obs, reward, terminated, truncated, info = env.step(zero)
        dist = np.linalg.norm(obs["achieved_goal"] - obs["desired_goal"])
        assert reward == pytest.approx(-dist)
        assert dist > 0.05 and info["success"] is False and not terminated
        # Put the goal on the block: |r| < 0.05, success, the episode ends.
        env.unwrapped.goal = obs["achieved_goal"].copy()
        obs, reward, terminated, truncated, info = env.step(zero)
        assert abs(reward) < 0.05
        assert info["success"] is True and terminated is True
    finally:
        env.close()


def test_success_without_termination():
    from lesr_torchrl.tasks.wrappers import SuccessRuleWrapper

    env = make_gym_env("FetchPush", seed=0)
    inner = env.env  # below the success wrapper: the raw reward and termination
    env = SuccessRuleWrapper(inner, SuccessRule("abs_reward_below", 0.05, terminate=False))
    try:
        obs, _ = env.reset(seed=0)
        env.unwrapped.goal = obs["achieved_goal"].copy()
        _, _, terminated, _, info = env.step(np.zeros(4))
        assert info["success"] is True and terminated is False
    finally:
        env.close()


# ----- custom Walker tasks ----------------------------------------------------------


def _walker_state(z=1.25, thigh_r=0.0, thigh_l=0.0, vx=0.0):
    s = np.zeros(17)
    s[0], s[2], s[5], s[8] = z, thigh_r, thigh_l, vx
    return s


def test_walker_jump_reward_by_hand():
    a = np.array([0.5, -0.5, 0.0, 0.0, 1.0, 0.0])  # |a|^2 = 1.5
    s = _walker_state(z=1.45, vx=-0.4)
    # 1 + 10 * 0.2 - 0.5 * 0.4 - 1e-3 * 1.5
    assert cr.walker_jump_reward(None, a, s, 0.0, {}) == pytest.approx(2.7985)
    # Below standing height earns no height bonus.
    low = _walker_state(z=1.0, vx=0.0)
    assert cr.walker_jump_reward(None, np.zeros(6), low, 0.0, {}) == pytest.approx(1.0)


def test_walker_split_reward_by_hand():
    a = np.full(6, 0.1)  # |a|^2 = 0.06
    s = _walker_state(thigh_r=-0.2, thigh_l=-1.0, vx=0.2)
    # 1 + 2 * 0.8 - 0.5 * 0.2 - 1e-3 * 0.06
    assert cr.walker_split_legs_reward(None, a, s, 0.0, {}) == pytest.approx(2.49994)
    wide = _walker_state(thigh_r=0.0, thigh_l=-2.5)  # spread capped at 1.5 rad
    assert cr.walker_split_legs_reward(None, np.zeros(6), wide, 0.0, {}) == pytest.approx(4.0)


@pytest.mark.parametrize(
    "task_id, fn",
    [("Walker2d-Jump", cr.walker_jump_reward), ("Walker2d-SplitLegs", cr.walker_split_legs_reward)],
)
def test_custom_reward_applied_by_make_gym_env(task_id, fn):
    import gymnasium as gym

    env = make_gym_env(task_id, seed=0)
    plain = gym.make("Walker2d-v5")
    try:
        obs, _ = env.reset(seed=5)
        obs_plain, _ = plain.reset(seed=5)
        np.testing.assert_array_equal(obs, obs_plain)
        rng = np.random.default_rng(0)
        for _ in range(3):
            a = rng.uniform(-1, 1, 6)
            nxt, r, *_, info = env.step(a)
            nxt_plain, r_plain, *_ = plain.step(a)
            np.testing.assert_array_equal(nxt, nxt_plain)
            assert info["env_reward"] == pytest.approx(r_plain)
            assert r == pytest.approx(fn(obs, a, nxt, r_plain, info))
            assert r != pytest.approx(r_plain)
            obs = nxt
    finally:
        env.close()
        plain.close()
    assert fn.__name__ in get_task(task_id).reward
    assert "Reward per step" in get_task(task_id).description


# ----- user tasks -------------------------------------------------------------------

_USER_TOML = textwrap.dedent(
    """
    [[task]]
    id = "UserPendulum"
    env_id = "Pendulum-v1"
    description = "Swing the pendulum up and keep it upright."
    action_dim = 1
    max_episode_steps = 200
    reward = "user_pendulum_rewards:upright"

    [[task.dims]]
    name = "cos_theta"
    description = "cosine of the pendulum angle, 1 when upright"
    unit = ""
    kinds = ["angle"]

    [[task.dims]]
    name = "sin_theta"
    description = "sine of the pendulum angle"
    unit = ""
    kinds = ["angle"]

    [[task.dims]]
    name = "theta_dot"
    description = "angular velocity of the pendulum"
    unit = "rad/s"
    kinds = ["angular_velocity"]

    [[task]]
    id = "UserPointMaze"
    env_id = "PointMaze_UMazeDense-v3"
    description = "Reach the goal in a U maze."
    action_dim = 2
    metric = "success"
    family = "robotics"
    intrinsic_weight = 0.2
    goal_hint = true
    obs_parts = [["observation", [0, 1]], ["desired_goal"]]
    success = { kind = "info", info_key = "success" }
    env_kwargs = { continuing_task = false }

    [[task.dims]]
    name = "x"
    description = "ball x"
    unit = "m"
    kinds = ["position"]
    group = "ball"
    pairs_with = "goal"

    [[task.dims]]
    name = "y"
    description = "ball y"
    unit = "m"
    kinds = ["position"]
    group = "ball"
    pairs_with = "goal"

    [[task.dims]]
    name = "gx"
    description = "goal x"
    unit = "m"
    kinds = ["goal", "position"]
    group = "goal"

    [[task.dims]]
    name = "gy"
    description = "goal y"
    unit = "m"
    kinds = ["goal", "position"]
    group = "goal"
    """
)


def test_user_task_file_runs_through_everything(tmp_path, monkeypatch, scratch_ids):
    from lesr_torchrl.prompts import analysis_prompt, initial_prompt

    (tmp_path / "user_pendulum_rewards.py").write_text(
        "def upright(obs, action, next_obs, reward, info):\n    return float(next_obs[0])\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    path = tmp_path / "user.toml"
    path.write_text(_USER_TOML)
    pend, maze = load_task_file(path)
    scratch_ids += [pend.id, maze.id]
    assert get_task("UserPendulum") is pend and pend.source_dim == 3
    assert maze.obs_parts == (("observation", (0, 1)), ("desired_goal", None))
    assert maze.pairs() == [((0, 1), (2, 3))]

    env = make_gym_env("UserPendulum", seed=0)
    try:
        obs, _ = env.reset(seed=0)
        s = flatten_source_state(pend, obs)
        np.testing.assert_array_equal(s, obs)
        nxt, r, *_ = env.step(np.array([0.5]))
        assert r == pytest.approx(float(nxt[0]))  # the user's replacement reward
    finally:
        env.close()
    assert env.spec.max_episode_steps == 200
    states = sample_source_states("UserPointMaze", n=5, seed=0)
    assert states.shape == (5, 4)
    np.testing.assert_allclose(states[:, 2:], np.repeat(states[:1, 2:], 5, axis=0))

    prompt = initial_prompt("UserPendulum")
    for d in pend.dims:
        assert f"s[{d.index}] ({d.name}): {d.description}" in prompt
    assert "3-dimensional" in prompt and "first coordinate" not in prompt
    assert "first coordinate its own body" in initial_prompt("UserPointMaze")
    cand = {
        "code": "x = 1",
        "score": -150.0,
        "status": "ok",
        "lipschitz": [1, 2, 3, 4],
        "source_dim": 3,
    }
    text = analysis_prompt("UserPendulum", [cand])
    assert "s[2] (theta_dot): 3" in text and "updated_s[3]: 4" in text


def test_user_task_in_python_and_json(tmp_path, scratch_ids):
    dims = (
        StateDim(0, "cos", "cos of the angle", "", ("angle",)),
        StateDim(1, "sin", "sin of the angle", "", ("angle",)),
        StateDim(2, "w", "angular velocity", "rad/s", ("angular_velocity",)),
    )
    task = Task(
        id="PyPendulum", env_id="Pendulum-v1", description="Swing up.", dims=dims, action_dim=1
    )
    register_task(task)
    scratch_ids.append("PyPendulum")
    assert get_task("PyPendulum") is task
    register_task(task)  # the same task again is harmless
    other = Task(
        id="PyPendulum", env_id="Pendulum-v1", description="Other.", dims=dims, action_dim=1
    )
    with pytest.raises(ValueError, match="overwrite=True"):
        register_task(other)
    register_task(other, overwrite=True)
    assert get_task("PyPendulum").description == "Other."
    assert sample_source_states("PyPendulum", n=4, seed=1).shape == (4, 3)

    path = tmp_path / "tasks.json"
    data = task.to_dict()
    data["id"] = "JsonPendulum"
    path.write_text(json.dumps({"tasks": [data]}))
    (loaded,) = load_task_file(path)
    scratch_ids.append("JsonPendulum")
    assert loaded.dims == dims and loaded.env_id == "Pendulum-v1"


def test_bad_user_tasks_are_refused_with_a_reason(tmp_path):
    base = get_task("Swimmer-v5").to_dict()
    bad_kind = dict(base, id="BadKind")
    bad_kind["dims"] = [dict(base["dims"][0], kinds=["speed"])] + base["dims"][1:]
    with pytest.raises(ValueError, match="unknown kinds"):
        Task.from_dict(bad_kind)
    bad_index = dict(base, id="BadIndex")
    bad_index["dims"] = [dict(d, index=i + 1) for i, d in enumerate(base["dims"])]
    with pytest.raises(ValueError, match="source-state order"):
        Task.from_dict(bad_index)
    with pytest.raises(ValueError, match="lacks"):
        Task.from_dict({"id": "X"})
    with pytest.raises(ValueError, match="at least one index"):
        Task.from_dict(dict(base, id="EmptyPart", obs_parts=[["observation", []]]))
    with pytest.raises(ValueError, match="unknown fields"):
        Task.from_dict(dict(base, id="Extra", colour="red"))
    broken = tmp_path / "t.yaml"
    broken.write_text("id: x")
    with pytest.raises(ValueError, match=".toml or .json"):
        load_task_file(broken)
    pairs = dict(base, id="BadPair")
    pairs["dims"] = [dict(d) for d in base["dims"]]
    pairs["dims"][0].update(group="a", pairs_with="nowhere")
    with pytest.raises(ValueError, match="unknown group"):
        register_task(Task.from_dict(pairs))
    assert "BadPair" not in [t.id for t in list_tasks()]


def test_task_ids_match_without_case_and_unknown_ones_get_suggestions():
    assert get_task("swimmer-v5").id == "Swimmer-v5"
    assert get_task("ANTMAZE-OPEN").id == "AntMaze-Open"
    with pytest.raises(KeyError) as err:
        get_task("Swimer-v5")
    assert "unknown task 'Swimer-v5'; did you mean 'Swimmer-v5'? known tasks:" in str(err.value)
    with pytest.raises(KeyError, match="did you mean 'Hopper-v5'"):
        get_task("hoper")
    with pytest.raises(KeyError, match=r"unknown task 'xyz'; known tasks: HalfCheetah-v5"):
        get_task("xyz")

"""EpisodeBatch and play_episodes: the evaluation's episodes played side by side are the
episodes one env plays one after another (same start states, same returns)."""

from __future__ import annotations

import functools

import pytest
import torch

from lesr_torchrl.codegen import check_code
from lesr_torchrl.tasks import get_task
from lesr_torchrl.transforms import make_base_env, make_env, make_eval_env
from lesr_torchrl.transforms.episodes import (
    EpisodeBatch,
    play_episodes,
    play_episodes_sequential,
)

PAIR = """
import numpy as np
def revise_state(s):
    return np.concatenate([s, [np.tanh(s[0]), s[1] * s[2]]])
def intrinsic_reward(updated_s):
    return float(np.tanh(updated_s[-2]))
"""


class _ElementwisePolicy:
    """A deterministic policy whose action for a state does not depend on the batch it
    is computed in (no matmul), so batched and sequential play must agree exactly."""

    def __init__(self, key: str, action_dim: int, scale: float):
        self.key, self.action_dim, self.scale = key, action_dim, scale

    def __call__(self, td):
        s = td.get(self.key)
        reps = -(-self.action_dim // s.shape[-1])
        a = torch.sin(3.0 * s.repeat_interleave(reps, -1)[..., : self.action_dim] + 0.5)
        td.set("action", self.scale * a)
        return td


def _both(task_id: str, code_src: str | None, episodes: int, width: int, seed: int = 7):
    task = get_task(task_id)
    code = check_code(code_src, task).checked if code_src else None
    mode = "lesr" if code is not None else "baseline"
    single = make_env(task, code, mode=mode)
    batch = make_eval_env(task, code, mode=mode, episodes=width)
    scale = float(single.action_spec.space.high.max())
    policy = _ElementwisePolicy("joint_state", single.action_spec.shape[-1], scale)
    success = task.metric == "success"
    seq = play_episodes_sequential(single, policy, episodes, success, seed=seed)
    bat = play_episodes(batch, policy, episodes, success, seed=seed)
    return seq, bat


@pytest.mark.parametrize(
    ("task_id", "code", "episodes", "width"),
    [
        ("Hopper-v5", None, 7, 3),  # early terminations of different lengths, 3 batches
        ("Hopper-v5", PAIR, 4, 4),  # a pair: features and intrinsic reward on a batch
        ("PointMaze-Toy", None, 3, 2),  # dict observation, success, goal sampling
        ("FetchPush", None, 3, 3),  # robotics: object and goal sampled at reset
    ],
)
def test_batched_episodes_equal_sequential_ones(task_id, code, episodes, width):
    seq, bat = _both(task_id, code, episodes, width)
    assert bat == seq
    assert len({round(e, 6) for e, _, _ in seq}) > 1  # the episodes differ
    if code is not None:
        assert all(i != 0.0 for _, i, _ in bat)


def test_finished_sub_envs_hold_still():
    """A sub-env whose episode ended is not stepped again: its output stays as it was."""
    task = get_task("Hopper-v5")
    batch = EpisodeBatch(functools.partial(make_base_env, task), 2)
    batch.set_seed(0)
    td = batch.reset()
    td.set("action", torch.ones(2, 3))  # falls within a few dozen steps
    for _ in range(400):
        td = batch.step(td)
        if td["next", "done"].all():
            break
        td = td.get("next").clone().set("action", td["action"])
    assert td["next", "done"].all()
    held = td["next", "observation"].clone()
    td2 = batch.step(td.get("next").clone().set("action", -torch.ones(2, 3)))
    assert torch.equal(td2["next", "observation"], held)
    assert td2["next", "done"].all()


def test_sub_env_i_starts_the_ith_sequential_episode():
    task = get_task("Swimmer-v5")
    single = make_base_env(task)
    single.set_seed(11)
    starts = [single.reset()["observation"] for _ in range(4)]
    batch = EpisodeBatch(functools.partial(make_base_env, task), 4)
    batch.set_seed(11)
    assert torch.equal(batch.reset()["observation"], torch.stack(starts))
    batch.advance()
    more = [single.reset()["observation"] for _ in range(4)]
    assert torch.equal(batch.reset()["observation"], torch.stack(more))


def test_trained_actor_gives_the_same_scores_up_to_rounding():
    """With an MLP actor the batched matmul may differ from single-row ones in the last
    bit; over short episodes the returns agree to float32 precision."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from lesr_torchrl.objectives import make_td3

    task = get_task("Hopper-v5")
    single = make_env(task, None, mode="baseline")
    batch = make_eval_env(task, None, mode="baseline", episodes=3)
    torch.manual_seed(0)
    actor = make_td3(single.observation_spec["joint_state"].shape[-1], single.action_spec,
                     obs_key="joint_state", hidden=(16,)).actor  # fmt: skip
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        seq = play_episodes_sequential(single, actor, 3, False, seed=2)
        bat = play_episodes(batch, actor, 3, False, seed=2)
    assert [e for e, _, _ in bat] == pytest.approx([e for e, _, _ in seq], rel=1e-4)


def test_bad_arguments():
    with pytest.raises(ValueError, match="n >= 1"):
        EpisodeBatch(functools.partial(make_base_env, "Swimmer-v5"), 0)
    with pytest.raises(TypeError, match="EpisodeBatch"):
        play_episodes(make_env("Swimmer-v5", mode="baseline"), lambda td: td, 1, False, seed=0)

"""The fence around torchrl / tensordict internals: ``fused`` resolved one way for the
chain and the env (``resolve_fused``)."""

from __future__ import annotations

import logging

import pytest
from torchrl.envs import Compose, TransformedEnv

from lesr_torchrl.tasks import get_task
from lesr_torchrl.transforms import LesrCompose, LesrTransform, lesr_transforms, make_env

__all__: list[str] = []


def _untested(monkeypatch) -> None:
    """An installed torchrl / tensordict other than the tested ones, warned about anew."""
    from lesr_torchrl import _versions
    from lesr_torchrl.transforms import _internals

    monkeypatch.setattr(_versions, "versions", lambda: ("0.99.0", "0.99.0"))
    monkeypatch.setattr(_versions, "internals_tested", lambda: False)
    monkeypatch.setattr(_internals, "_warned", [])


def _is_fused(chain: Compose) -> bool:
    if isinstance(chain, LesrCompose):
        assert [type(t) for t in chain] == [LesrTransform]
        return True
    names = [type(t).__name__ for t in chain]
    assert names == [
        "SourceState",
        "StateRepresentation",
        "CatTensors",
        "IntrinsicReward",
        "RewardSum",
    ]
    return False


@pytest.mark.parametrize("fused", [None, True, False])
def test_lesr_transforms_resolves_fused_as_make_env_on_the_tested_versions(fused):
    task = get_task("Swimmer-v5")
    chain = lesr_transforms(task, None, mode="baseline", fused=fused)
    env = make_env(task, mode="baseline", fused=fused)
    assert _is_fused(chain) is (fused is not False)
    assert _is_fused(env.transform) is _is_fused(chain)
    assert type(chain) is type(env.transform)


def test_lesr_transforms_defaults_to_the_fused_chain_on_the_tested_versions():
    chain = lesr_transforms(get_task("Swimmer-v5"), None, mode="baseline")
    assert _is_fused(chain)
    env = TransformedEnv(make_env("Swimmer-v5", mode="baseline", fused=False).base_env, chain)
    assert env.rollout(3)["next", "joint_state"].shape == (3, 8)


def test_lesr_transforms_on_an_untested_torchrl_takes_the_stock_chain(monkeypatch, caplog):
    _untested(monkeypatch)
    task = get_task("Swimmer-v5")
    with caplog.at_level(logging.WARNING, logger="lesr_torchrl.transforms._internals"):
        chain = lesr_transforms(task, None, mode="baseline")  # None: stock, said once
        env = make_env(task, mode="baseline", fused=None)
    assert not _is_fused(chain) and not _is_fused(env.transform)
    assert type(chain) is type(env.transform)
    assert caplog.text.count("are not the tested torchrl 0.14 and tensordict 0.14") == 1
    assert "uses torchrl's stock transforms (fused=False)" in caplog.text
    assert not _is_fused(lesr_transforms(task, None, mode="baseline", fused=False))
    env = TransformedEnv(env.base_env, chain)
    assert env.rollout(3)["next", "joint_state"].shape == (3, 8)


def test_lesr_transforms_fused_true_on_an_untested_torchrl_fails_as_make_env(monkeypatch):
    _untested(monkeypatch)
    task = get_task("Swimmer-v5")
    with pytest.raises(RuntimeError) as chain_error:
        lesr_transforms(task, None, mode="baseline", fused=True)
    with pytest.raises(RuntimeError) as env_error:
        make_env(task, mode="baseline", fused=True)
    assert str(chain_error.value) == str(env_error.value)
    assert str(chain_error.value) == (
        "the fused LESR chain was written for torchrl 0.14 and tensordict 0.14, not the "
        "installed torchrl 0.99.0 / tensordict 0.99.0: pass fused=False (torchrl's stock "
        "transforms) or install the tested versions (constraints.txt)"
    )


def test_the_chain_config_resolves_fused_as_lesr_transforms(monkeypatch):
    pytest.importorskip("hydra")
    from lesr_torchrl.configs import LesrTransformConfig, make_lesr_transforms

    assert LesrTransformConfig(task="Swimmer-v5").fused is None
    assert _is_fused(make_lesr_transforms("Swimmer-v5", mode="baseline"))
    _untested(monkeypatch)
    assert not _is_fused(make_lesr_transforms("Swimmer-v5", mode="baseline"))

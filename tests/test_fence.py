"""The fence around torchrl / tensordict internals: ``fused`` resolved one way for the
chain and the env (``resolve_fused``); no private torchrl / tensordict name read
outside the ``_internals`` modules (a scan of the package's source); each accessor
there returns the object it names, and the stock path on another version."""

from __future__ import annotations

import ast
import functools
import importlib
import logging
import re
from pathlib import Path

import pytest
import torch
from torchrl.envs import Compose, TransformedEnv

import lesr_torchrl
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


# -- no private torchrl / tensordict name outside the _internals modules -----------------

PACKAGE = Path(lesr_torchrl.__file__).resolve().parent
# The modules allowed to read private torchrl / tensordict names, each through the
# version check (``_versions.internals_tested``).
INTERNALS = ("transforms/_internals.py", "objectives/_internals.py")
LIBRARIES = ("torchrl", "tensordict")
# Private names of our own or of the standard library that torchrl / tensordict happen to
# use too, read where the receiver is known not to be a torchrl / tensordict object.
NOT_LIBRARY = {
    ("transforms/_base_env.py", "gym_env._fn"): "tasks.wrappers.ReplaceReward's own",
    ("commands/run.py", "parser._actions"): "argparse.ArgumentParser's",
}


def _private(name: str) -> bool:
    return name.startswith("_") and not name.endswith("__")


@functools.cache
def library_private_names() -> frozenset[str]:
    """Every private name the installed torchrl and tensordict define or read as an
    attribute (methods, functions, class and instance attributes, ``__dict__`` keys),
    read from their source text; torch's own ``nn.Module`` names left out (the brief
    of this fence is torchrl's and tensordict's internals)."""
    pattern = re.compile(
        r"""(?:\bdef\s+|\bclass\s+|\.|__dict__\[\s*["']|^[ \t]+)(_[A-Za-z0-9]\w*)"""
        r"""(?:["']\s*\])?\s*(?:[:(]|=(?!=)|[-+*/|&]=)|\.(_[A-Za-z0-9]\w*)\b""",
        re.M,
    )
    names: set[str] = set()
    for library in LIBRARIES:
        root = Path(importlib.import_module(library).__file__).parent
        for path in root.rglob("*.py"):
            text = path.read_text(encoding="utf-8", errors="replace")
            for defined, read in pattern.findall(text):
                names.add(defined or read)
    module = torch.nn.Module()
    torch_names = set(dir(torch.nn.Module)) | set(vars(module))
    return frozenset(n for n in names if _private(n) and n not in torch_names)


def _classes(trees: dict[str, ast.Module]) -> dict[str, tuple[set[str], list[str]]]:
    """Each class of the package: the names it owns (defines in its body, or assigns on
    ``self`` / ``cls`` in its methods) and the names of its bases."""
    out: dict[str, tuple[set[str], list[str]]] = {}
    for tree in trees.values():
        for cls in ast.walk(tree):
            if not isinstance(cls, ast.ClassDef):
                continue
            owned: set[str] = set()
            for node in cls.body:
                if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
                    owned.add(node.name)
                elif isinstance(node, ast.Assign | ast.AnnAssign):
                    targets = node.targets if isinstance(node, ast.Assign) else [node.target]
                    owned.update(t.id for t in targets if isinstance(t, ast.Name))
            for node in ast.walk(cls):
                if isinstance(node, ast.Assign | ast.AnnAssign | ast.AugAssign):
                    targets = node.targets if isinstance(node, ast.Assign) else [node.target]
                    for target in targets:
                        name = _self_name(target)
                        if name is not None:
                            owned.add(name)
            bases = [ast.unparse(b).rsplit(".", 1)[-1] for b in cls.bases]
            prior = out.get(cls.name)
            if prior is not None:  # two classes of one name: own what either owns
                owned |= prior[0]
                bases += prior[1]
            out[cls.name] = (owned, bases)
    return out


def _self_name(target: ast.AST) -> str | None:
    """``x`` of a ``self.x`` / ``cls.x`` / ``self.__dict__["x"]`` target."""
    if isinstance(target, ast.Attribute) and _is_self(target.value):
        return target.attr
    if (
        isinstance(target, ast.Subscript)
        and isinstance(target.value, ast.Attribute)
        and target.value.attr == "__dict__"
        and _is_self(target.value.value)
        and isinstance(target.slice, ast.Constant)
        and isinstance(target.slice.value, str)
    ):
        return target.slice.value
    return None


def _is_self(node: ast.AST) -> bool:
    return isinstance(node, ast.Name) and node.id in ("self", "cls")


def _owned(cls: str, classes: dict, seen: frozenset[str] = frozenset()) -> set[str]:
    """What ``cls`` owns with the classes of the package it derives from."""
    if cls not in classes or cls in seen:
        return set()
    owned, bases = classes[cls]
    out = set(owned)
    for base in bases:
        out |= _owned(base, classes, seen | {cls})
    return out


class _Reads(ast.NodeVisitor):
    """The private names of torchrl / tensordict one module reads or calls."""

    def __init__(self, rel: str, classes: dict, library: frozenset[str]):
        self.rel, self.classes, self.library = rel, classes, library
        self.cls: list[str] = []
        self.func: list[str] = []
        self.modules: set[str] = set()  # local names bound to torchrl / tensordict modules
        self.other_modules: set[str] = set()  # ... to other modules (os, torch, argparse)
        self.found: list[str] = []

    def _report(self, node: ast.AST, what: str) -> None:
        self.found.append(f"{self.rel}:{node.lineno}: {what}")

    def visit_ClassDef(self, node: ast.ClassDef) -> None:
        self.cls.append(node.name)
        self.generic_visit(node)
        self.cls.pop()

    def visit_FunctionDef(self, node) -> None:
        self.func.append(node.name)
        self.generic_visit(node)
        self.func.pop()

    visit_AsyncFunctionDef = visit_FunctionDef

    def visit_Import(self, node: ast.Import) -> None:
        for alias in node.names:
            bound = (alias.asname or alias.name).split(".")[0]
            if alias.name.split(".")[0] in LIBRARIES:
                self.modules.add(bound)
                if any(_private(part) for part in alias.name.split(".")):
                    self._report(node, f"import {alias.name}")
            else:
                self.other_modules.add(bound)

    def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
        module = node.module or ""
        if module.split(".")[0] not in LIBRARIES:
            return
        for alias in node.names:
            if any(_private(part) for part in module.split(".")) or _private(alias.name):
                self._report(node, f"from {module} import {alias.name}")

    def _receiver(self, node: ast.AST, receiver: ast.AST, name: str, shown: str) -> None:
        if not _private(name):
            return
        if (
            isinstance(receiver, ast.Call)
            and isinstance(receiver.func, ast.Name)
            and receiver.func.id == "super"
        ):
            # An override calling the parent's method of the same name.
            if not self.func or self.func[-1] != name:
                self._report(node, shown)
            return
        root = receiver
        while isinstance(root, ast.Attribute):
            root = root.value  # torchrl.envs._x: the module torchrl
        if isinstance(root, ast.Name) and root.id in self.modules:
            self._report(node, shown)
            return
        if isinstance(root, ast.Name) and root.id in self.other_modules:
            return  # torch's or the standard library's, not torchrl's
        if (self.rel, shown) in NOT_LIBRARY:
            return
        if _is_self(receiver) and self.cls and name in _owned(self.cls[-1], self.classes):
            return
        if name in self.library:
            self._report(node, shown)

    def visit_Attribute(self, node: ast.Attribute) -> None:
        self._receiver(node, node.value, node.attr, ast.unparse(node))
        self.generic_visit(node)

    def visit_Call(self, node: ast.Call) -> None:
        func = node.func
        key = node.args[1] if len(node.args) > 1 else None
        if isinstance(func, ast.Name) and func.id in ("getattr", "hasattr", "setattr", "delattr"):
            target = node.args[0] if node.args else None
        elif (
            isinstance(func, ast.Attribute)
            and func.attr in ("get", "pop", "setdefault")
            and isinstance(func.value, ast.Attribute)
            and func.value.attr == "__dict__"
        ):
            target, key = func.value.value, node.args[0] if node.args else None
        else:
            target = None
        if target is not None and isinstance(key, ast.Constant) and isinstance(key.value, str):
            self._receiver(node, target, key.value, ast.unparse(node))
        self.generic_visit(node)

    def visit_Subscript(self, node: ast.Subscript) -> None:
        if (
            isinstance(node.value, ast.Attribute)
            and node.value.attr == "__dict__"
            and isinstance(node.slice, ast.Constant)
            and isinstance(node.slice.value, str)
        ):
            self._receiver(node, node.value.value, node.slice.value, ast.unparse(node))
        self.generic_visit(node)


def private_reads(sources: dict[str, str]) -> list[str]:
    """``"path:line: expression"`` of each read or call of a private torchrl / tensordict
    name in ``sources`` (``{path relative to the package: text}``) outside
    :data:`INTERNALS`: an attribute, a ``getattr``-family or ``__dict__`` access, a
    private module or name imported. Allowed: a name the enclosing class of the
    package owns (``self._x`` it assigns or defines, its overrides included) and an
    override calling the parent's method of its own name (``super()._add_noise`` in
    ``_add_noise``)."""
    trees = {rel: ast.parse(text, filename=rel) for rel, text in sources.items()}
    classes = _classes(trees)
    library = library_private_names()
    found: list[str] = []
    for rel, tree in trees.items():
        if rel in INTERNALS:
            continue
        reads = _Reads(rel, classes, library)
        reads.visit(tree)
        found += reads.found
    return found


def _package_sources() -> dict[str, str]:
    return {
        path.relative_to(PACKAGE).as_posix(): path.read_text(encoding="utf-8")
        for path in sorted(PACKAGE.rglob("*.py"))
    }


def test_no_private_torchrl_name_is_read_outside_the_internals_modules():
    assert private_reads(_package_sources()) == []


def _with(rel: str, extra: str) -> dict[str, str]:
    sources = _package_sources()
    sources[rel] = sources[rel] + extra
    return sources


def test_the_scan_finds_a_soft_update_target_read_in_an_objective():
    found = private_reads(
        _with(
            "objectives/td3.py", "\n\ndef _peek(parts):\n    return parts.target_updater._targets\n"
        )
    )
    assert len(found) == 1 and found[0].startswith("objectives/td3.py:")
    assert found[0].endswith(": parts.target_updater._targets")
    # The same read inside the SoftUpdate subclass, on self: not a name it owns.
    method = (
        "\n\nclass MySoftUpdate(ForeachSoftUpdate):\n"
        "    def targets(self):\n        return self._targets\n"
    )
    assert [f.rsplit(": ", 1)[1] for f in private_reads(_with("objectives/td3.py", method))] == [
        "self._targets"
    ]


@pytest.mark.parametrize(
    ("extra", "shown"),
    [
        ("\n\ndef _f(td):\n    return td._get_str('x', None)\n", "td._get_str"),
        (
            "\n\ndef _f(env):\n    return getattr(env, '_envs', None)\n",
            "getattr(env, '_envs', None)",
        ),
        (
            "\n\ndef _f(t):\n    return t.__dict__.get('_container')\n",
            "t.__dict__.get('_container')",
        ),
        ("\n\ndef _f(t):\n    return t.__dict__['_container']\n", "t.__dict__['_container']"),
        ("\n\nfrom torchrl.envs.utils import _update_during_reset\n", "_update_during_reset"),
        ("\n\nimport torchrl\n_SPEC = torchrl.envs._anything\n", "torchrl.envs._anything"),
        (
            "\n\nclass _C(Compose):\n    def step(self, td, nxt):\n"
            "        return super()._step(td, nxt)\n",
            "super()._step",
        ),
    ],
)
def test_the_scan_finds_each_kind_of_private_read(extra, shown):
    found = private_reads(_with("transforms/chain.py", extra))
    assert len(found) == 1 and found[0].startswith("transforms/chain.py:")
    assert found[0].endswith(shown)


def test_the_scan_allows_overrides_own_names_and_the_internals_modules():
    own = (
        "\n\nclass _Own(Compose):\n"
        "    _cache = None\n"
        "    def __init__(self):\n        super().__init__()\n        self._step_count = 0\n"
        "    def _step(self, td, nxt):\n"
        "        self._step_count += 1\n"
        "        return super()._step(td, nxt)\n"
        "    def count(self):\n        return self._step_count, self._cache\n"
    )
    assert private_reads(_with("transforms/chain.py", own)) == []
    peek = "\n\ndef _peek(updater):\n    return updater._targets\n"
    assert private_reads(_with("objectives/_internals.py", peek)) == []
    assert private_reads(_with("transforms/_internals.py", peek)) == []


# -- each accessor returns the object it names ---------------------------------------


def test_container_of_is_the_env_holding_the_transform(monkeypatch):
    from torchrl.envs import StepCounter

    from lesr_torchrl.transforms import make_base_env
    from lesr_torchrl.transforms._internals import container_of

    task = get_task("Swimmer-v5")
    chain = lesr_transforms(task, None, mode="baseline")
    (inner,) = list(chain)
    assert container_of(chain) is None and container_of(StepCounter()) is None
    env = TransformedEnv(make_base_env(task), chain)
    assert container_of(chain) is env and container_of(inner) is env
    assert container_of(chain) is chain.container
    _untested(monkeypatch)  # the public property alone
    assert container_of(chain) is env and container_of(inner) is env
    assert container_of(lesr_transforms(task, None, mode="baseline")) is None


def test_gym_env_of_is_the_gymnasium_env_the_wrapper_steps():
    import gymnasium as gym
    from torchrl.envs import GymWrapper
    from torchrl.testing.mocking_classes import ContinuousActionVecMockEnv

    from lesr_torchrl.tasks import make_gym_env
    from lesr_torchrl.transforms import make_base_env
    from lesr_torchrl.transforms._internals import gym_env_of

    raw = make_gym_env(get_task("Swimmer-v5"))
    assert gym_env_of(GymWrapper(raw)) is raw
    base = make_base_env("Walker2d-Jump")
    assert isinstance(gym_env_of(base), gym.Env) and gym_env_of(base) is base._env
    wrappers, inner = [], gym_env_of(base)
    while inner is not None:
        wrappers.append(type(inner).__name__)
        inner = getattr(inner, "env", None)
    assert "ReplaceReward" in wrappers  # the task's own reward, which the chain checks
    assert gym_env_of(ContinuousActionVecMockEnv()) is None


def test_sub_envs_are_the_serial_env_s_own():
    import functools

    from torchrl.envs import SerialEnv

    from lesr_torchrl.transforms import make_base_env
    from lesr_torchrl.transforms._internals import sub_envs

    env = SerialEnv(2, functools.partial(make_base_env, "Swimmer-v5"))
    env.reset()
    assert sub_envs(env) is env._envs
    assert len(sub_envs(env)) == 2 and sub_envs(env)[0] is not sub_envs(env)[1]
    assert all(type(e).__name__ == "LeanGymWrapper" for e in sub_envs(env))
    env.close()
    # What nonfinite_counts and function_callers walk: the chain of each sub-env.
    from lesr_torchrl.transforms import nonfinite_counts

    chained = SerialEnv(2, functools.partial(make_env, "Swimmer-v5", mode="baseline"))
    chained.reset()
    assert [type(e).__name__ for e in sub_envs(chained)] == ["LesrEnv", "LesrEnv"]
    assert nonfinite_counts(chained) == {}
    chained.close()


def test_step_chain_is_compose_s_step(monkeypatch):
    from tensordict import TensorDict
    from torchrl.envs import RewardScaling, RewardSum

    from lesr_torchrl.transforms._internals import step_chain

    def step(run):
        compose = Compose(RewardScaling(loc=1.0, scale=2.0), RewardSum())
        td = TensorDict({"episode_reward": torch.tensor([3.0])}, batch_size=[])
        nxt = TensorDict({"reward": torch.tensor([0.5]), "done": torch.tensor([False])})
        return run(compose, td, nxt)

    ours, stock = step(step_chain), step(Compose._step)
    assert ours["reward"].item() == stock["reward"].item() == 2.0  # 1 + 2 * 0.5
    assert ours["episode_reward"].item() == stock["episode_reward"].item() == 5.0
    calls = []
    monkeypatch.setattr(Compose, "_step", lambda *a: calls.append(a) or a[2])
    _untested(monkeypatch)
    step(step_chain)
    assert len(calls) == 1  # the stock Compose._step on another version


def test_flat_rebuild_compose_finds_the_parent_torchrl_cannot(monkeypatch):
    from torchrl.envs import RewardSum

    from lesr_torchrl.transforms import make_base_env
    from lesr_torchrl.transforms._internals import FlatRebuildCompose, rebuild_parent

    task = get_task("Swimmer-v5")
    stock = lesr_transforms(task, None, mode="baseline", fused=False)
    assert isinstance(stock, FlatRebuildCompose)
    assert isinstance(lesr_transforms(task, None, mode="baseline"), FlatRebuildCompose)
    env = TransformedEnv(make_base_env(task), Compose(Compose(stock)))
    reward_sum = list(stock)[-1]
    assert isinstance(reward_sum, RewardSum)
    parent = reward_sum.parent
    names = [type(t).__name__ for t in parent.transform]
    assert names == ["SourceState", "StateRepresentation", "CatTensors", "IntrinsicReward"]
    out, transform = rebuild_parent(stock, reward_sum)
    assert [type(t).__name__ for t in transform] == names
    assert env.rollout(2)["next", "episode_extrinsic_reward"].shape == (2, 1)
    calls = []
    monkeypatch.setattr(Compose, "_rebuild_up_to", lambda self, t: calls.append(t) or (None, None))
    _untested(monkeypatch)
    stock._rebuild_up_to(reward_sum)
    assert calls == [reward_sum]  # torchrl's own rebuild on another version


def _td3():
    from torchrl.data import Bounded

    from lesr_torchrl.objectives.td3 import make_td3

    return make_td3(3, Bounded(-1.0, 1.0, shape=(2,)), obs_key="obs", hidden=(8,))


def test_soft_update_pairs_are_the_loss_parameters_and_their_targets(monkeypatch):
    from lesr_torchrl.objectives._internals import soft_update_pairs

    parts = _td3()
    sources, targets = soft_update_pairs(parts.target_updater)
    expected = []
    for name in ("actor_network_params", "qvalue_network_params"):
        params, target = getattr(parts.loss, name), getattr(parts.loss, "target_" + name)
        for key in params.keys(True, True):
            if params.get(key).requires_grad:  # the tanh head's bounds are buffers
                expected.append((params.get(key), target.get(key)))
    assert len(sources) == len(targets) == len(expected) == 8
    got = [(s.data_ptr(), t.data_ptr(), s.shape) for s, t in zip(sources, targets, strict=True)]
    assert got == [(p.data_ptr(), q.data_ptr(), p.shape) for p, q in expected]
    assert all(s.data_ptr() != t.data_ptr() for s, t in zip(sources, targets, strict=True))
    _untested(monkeypatch)
    assert soft_update_pairs(parts.target_updater) is None


def test_foreach_soft_update_on_an_untested_torchrl_is_the_stock_step(monkeypatch):
    from torchrl.objectives import SoftUpdate

    def updated(updater_of) -> list[torch.Tensor]:
        """The actor's first target weight moved by one step, its sources 1 away."""
        torch.manual_seed(0)
        parts = _td3()
        updater = updater_of(parts)  # a SoftUpdate copies the sources to the targets
        key = ("module", "0", "0", "weight")
        before = parts.loss.target_actor_network_params.get(key).clone()
        with torch.no_grad():
            parts.loss.actor_network_params.get(key).add_(1.0)
        updater.step()
        return parts.loss.target_actor_network_params.get(key) - before

    ours = updated(lambda parts: parts.target_updater)
    stock = updated(lambda parts: SoftUpdate(parts.loss, tau=0.005))
    _untested(monkeypatch)
    fallback = updated(lambda parts: parts.target_updater)
    torch.testing.assert_close(ours, torch.full_like(ours, 0.005))  # tau * (1 - 0)
    torch.testing.assert_close(ours, stock)
    assert torch.equal(stock, fallback)


def test_storage_tensordict_is_the_buffer_s_preallocated_storage(monkeypatch):
    from tensordict import TensorDict
    from torchrl.data import LazyTensorStorage, ReplayBuffer

    from lesr_torchrl.objectives._internals import storage_tensordict
    from lesr_torchrl.objectives.parts import DirectSampler

    rb = ReplayBuffer(storage=LazyTensorStorage(10))
    assert storage_tensordict(rb.storage) is None  # nothing written yet
    rb.extend(TensorDict(obs=torch.arange(3.0).unsqueeze(-1), batch_size=[3]))
    data = storage_tensordict(rb.storage)
    assert data is rb.storage._storage and data.batch_size == (10,)
    assert data["obs"][:3, 0].tolist() == [0.0, 1.0, 2.0]
    _untested(monkeypatch)
    assert storage_tensordict(rb.storage) is None
    with pytest.raises(RuntimeError, match="sample with rb.sample"):
        DirectSampler(rb, 2, "obs")()

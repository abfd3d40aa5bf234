"""The algorithm registry: name -> :class:`Algorithm` (its builder, defaults, options).

Light (no torch at import): :class:`~lesr_torchrl.train_config.TrainConfig` reads the
names and defaults from here to validate a config, and the CLI its ``--algo`` choices.
An algorithm's builder is called only when a training starts.

Examples:
    >>> "td3" in algorithm_names()
    True
    >>> try:
    ...     get_algorithm("ddgp")
    ... except ValueError as err:
    ...     print(str(err)[:50])
    unknown algo 'ddgp'; use one of: crossq, ddpg, ppo
"""

from __future__ import annotations

import dataclasses
import importlib
import os
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from lesr_torchrl._typecheck import fits, hint_name

__all__ = [
    "PLUGINS_ENV",
    "Algorithm",
    "algorithm_names",
    "get_algorithm",
    "load_plugins",
    "register_algorithm",
]

# Modules (comma-separated) imported before an unknown name is refused, so that an
# algorithm or backend registered by a user module is known in every process (worker
# processes inherit the environment). ``lesr --plugin MODULE`` adds to it.
PLUGINS_ENV = "LESR_PLUGINS"

Build = Callable[..., Any]
"""``build(obs_dim, action_spec, *, obs_key, config, options) -> Learner``: ``config`` is
the resolved :class:`~lesr_torchrl.train_config.TrainConfig`, ``options`` an instance of
the algorithm's options dataclass (``None`` when it has none)."""


@dataclass(frozen=True)
class Algorithm:
    """One registered algorithm.

    Attributes:
        name: the ``--algo`` value.
        build: see :data:`Build`.
        options: a dataclass of the algorithm's own hyperparameters, each with its
            default; a field named like a :class:`TrainConfig` field (``policy_noise``)
            takes that field's value, any other is set with
            ``TrainConfig.algo_options``.
        batch_size: default minibatch (on-policy: transitions per update).
        hidden: default hidden layer sizes.
        lr: default Adam learning rate.
        random_steps: default uniform-random steps before learning.
        on_policy: learns from each collected batch (no replay buffer).
        precisions: the ``TrainConfig.precision`` values its learner implements
            (``"fp32"``; ``"bf16-mixed"`` where its loss keeps the reductions and targets
            in float32 under autocast, see :class:`~lesr_torchrl.objectives.Learner`).
    """

    name: str
    build: Build
    options: type | None = None
    batch_size: int = 256
    hidden: tuple[int, ...] = (256, 256)
    lr: float = 3e-4
    random_steps: int = 25_000
    on_policy: bool = False
    precisions: tuple[str, ...] = ("fp32",)

    def option_names(self) -> list[str]:
        return [] if self.options is None else [f.name for f in dataclasses.fields(self.options)]

    def check_options(self, given: Mapping[str, Any]) -> None:
        """Refuse an unknown option or a value of the wrong type, in one line.

        Raises:
            ValueError: naming the option and the accepted ones.
        """
        if not given:
            return
        hints = typing.get_type_hints(self.options) if self.options is not None else {}
        accepted = ", ".join(f"{k} ({hint_name(v)})" for k, v in hints.items()) or "none"
        for key, value in given.items():
            if key not in hints:
                raise ValueError(
                    f"algo {self.name!r} has no option {key!r}; its options: {accepted}"
                )
            if not fits(value, hints[key]):
                raise ValueError(
                    f"algo {self.name!r} option {key}={value!r}: must be "
                    f"{hint_name(hints[key])}; its options: {accepted}"
                )

    def options_for(self, config: Any) -> Any:
        """The options instance of ``config`` (a TrainConfig): its ``algo_options``
        over its same-named fields over the options' defaults."""
        if self.options is None:
            return None
        given = dict(getattr(config, "algo_options", None) or {})
        self.check_options(given)
        values = {}
        for f in dataclasses.fields(self.options):
            if f.name in given:
                value = given[f.name]
                values[f.name] = tuple(value) if isinstance(value, list) else value
            elif hasattr(config, f.name) and f.name in _config_fields(config):
                values[f.name] = getattr(config, f.name)
        return self.options(**values)


_REGISTRY: dict[str, Algorithm] = {}


def register_algorithm(
    name: str, build: Build, *, overwrite: bool = False, **spec: Any
) -> Algorithm:
    """Make ``name`` a training algorithm: ``TrainConfig(algo=name)``, ``--algo name``.

    Args:
        name: the algorithm's name.
        build: ``build(obs_dim, action_spec, *, obs_key, config, options) -> Learner``
            (:class:`~lesr_torchrl.objectives.Learner`: the interface the training
            loop drives).
        overwrite: replace an algorithm of that name.
        **spec: the other fields of :class:`Algorithm` (``options``, ``batch_size``,
            ``hidden``, ``lr``, ``random_steps``, ``on_policy``, ``precisions``).

    Returns:
        The registered :class:`Algorithm`.

    Raises:
        ValueError: ``name`` is taken (without ``overwrite``) or not a plain name.

    Examples:
        >>> from lesr_torchrl.algorithms import td3
        >>> alg = register_algorithm("td3_copy", td3.build, options=td3.TD3Options)
        >>> "td3_copy" in algorithm_names()
        True
        >>> _ = _REGISTRY.pop("td3_copy")
    """
    if not isinstance(name, str) or not name.isidentifier():
        raise ValueError(f"algorithm name {name!r}: use a plain name such as 'my_td3'")
    if name in _REGISTRY and not overwrite:
        raise ValueError(f"algorithm {name!r} is registered already; pass overwrite=True")
    unknown = set(spec) - {f.name for f in dataclasses.fields(Algorithm)} - {"name", "build"}
    if unknown:
        raise ValueError(f"register_algorithm: unknown field(s) {sorted(unknown)}")
    if "hidden" in spec:
        spec["hidden"] = tuple(spec["hidden"])
    if "precisions" in spec:
        from lesr_torchrl.choices import PRECISIONS

        spec["precisions"] = tuple(spec["precisions"])
        wrong = [p for p in spec["precisions"] if p not in PRECISIONS]
        if wrong or "fp32" not in spec["precisions"]:
            raise ValueError(
                f"register_algorithm: precisions {list(spec['precisions'])} must include "
                f"'fp32' and be among {', '.join(PRECISIONS)}"
            )
    alg = Algorithm(name=name, build=build, **spec)
    _REGISTRY[name] = alg
    return alg


def algorithm_names() -> tuple[str, ...]:
    """The registered names, sorted (plugins of :data:`PLUGINS_ENV` loaded first)."""
    load_plugins()
    return tuple(sorted(_REGISTRY))


def get_algorithm(name: str) -> Algorithm:
    """The registered algorithm ``name``.

    Raises:
        ValueError: no such algorithm, naming the registered ones.
    """
    if name not in _REGISTRY:
        load_plugins()
    if name not in _REGISTRY:
        raise ValueError(f"unknown algo {name!r}; use one of: {', '.join(sorted(_REGISTRY))}")
    return _REGISTRY[name]


_loaded: set[str] = set()


def load_plugins(modules: str | None = None) -> None:
    """Import the user modules named in ``modules`` (default: ``$LESR_PLUGINS``,
    comma-separated), once each; they register algorithms and backends.

    Raises:
        ValueError: a module cannot be imported (naming it and the error).
    """
    text = os.environ.get(PLUGINS_ENV, "") if modules is None else modules
    for module in (m.strip() for m in text.split(",")):
        if not module or module in _loaded:
            continue
        _loaded.add(module)
        try:
            importlib.import_module(module)
        except ImportError as err:
            _loaded.discard(module)
            raise ValueError(
                f"plugin {module!r} ({PLUGINS_ENV} / --plugin) cannot be imported: {err}"
            ) from None


def _config_fields(config: Any) -> set[str]:
    return (
        {f.name for f in dataclasses.fields(config)} if dataclasses.is_dataclass(config) else set()
    )

"""The flags of `lesr run` and `lesr train` come from SearchConfig and TrainConfig: a
new field is a new flag (its default and docstring help included), with no CLI edit."""

from __future__ import annotations

import argparse
import dataclasses
import importlib
from typing import Literal

import pytest

from lesr_torchrl.cli import build_parser
from lesr_torchrl.commands import run as run_command
from lesr_torchrl.commands import train as train_command
from lesr_torchrl.commands._flags import add_config_flags, config_kwargs, field_docs
from lesr_torchrl.search import PRESETS, SearchConfig
from lesr_torchrl.train import TrainConfig

__all__: list[str] = []


def _command(name: str) -> argparse.ArgumentParser:
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices[name]


def _flags(parser: argparse.ArgumentParser) -> dict[str, argparse.Action]:
    return {a.dest: a for a in parser._actions if a.option_strings}


def _generated(parser: argparse.ArgumentParser) -> dict[str, argparse.Action]:
    """The flags of the config's argument group (the command's own are outside it)."""
    (group,) = [g for g in parser._action_groups if "Config)" in (g.title or "")]
    return {a.dest: a for a in group._group_actions}


@dataclasses.dataclass
class _Extended(SearchConfig):
    """SearchConfig and one more field.

    Args:
        patience_rounds: rounds without a better pair before the search stops
            early (``0``: never).
    """

    patience_rounds: int = 7


@pytest.mark.parametrize(
    "command, cls, excluded",
    [
        ("run", SearchConfig, run_command._EXCLUDED),
        ("train", TrainConfig, train_command._EXCLUDED),
    ],
)
def test_every_field_is_a_flag_or_excluded(command, cls, excluded):
    flags = _generated(_command(command))
    fields = {f.name for f in dataclasses.fields(cls)}
    assert set(excluded) <= fields, "an exclusion names no field"
    assert not set(excluded) & set(flags), "an excluded field has a flag"
    assert set(flags) == fields - set(excluded)
    docs = field_docs(cls)
    for name in fields - set(excluded):
        text = flags[name].help
        assert "(default: " in text and not text.startswith(" ("), (name, text)
        assert name not in docs or docs[name].split(";")[0].rstrip(".")[:20] in text, name


def test_help_lists_every_field_with_default_and_docstring_text():
    text = " ".join(_command("train").format_help().split())
    assert "--eval-every INT" in text and "env steps between evaluations" in text
    assert "(default: 5000)" in text and "--lr-decay, --no-lr-decay" in text
    assert "(default: no limit)" in text  # time_limit_s=None, from its docstring
    run_help = " ".join(_command("run").format_help().split())
    assert "--max-workers INT, --workers INT" in run_help
    assert "concurrent local workers (default: the number of cores)" in run_help
    assert "--samples INT, -K INT" in run_help and "(default: the preset's)" in run_help


def test_a_new_search_field_is_a_flag_of_lesr_run(monkeypatch):
    import lesr_torchrl.search

    monkeypatch.setattr(lesr_torchrl.search, "SearchConfig", _Extended)
    parser = build_parser()
    help_text = " ".join(_command("run").format_help().split())
    assert "--patience-rounds INT" in help_text
    assert "rounds without a better pair before the search stops early (0: never)" in help_text
    assert "(default: 7)" in help_text
    args = parser.parse_args(["run", "--preset", "smoke", "--patience-rounds", "3", "-K", "5"])
    config = run_command.config_from_args(args)
    assert isinstance(config, _Extended)
    assert (config.patience_rounds, config.samples, config.iterations) == (3, 5, 2)
    untouched = run_command.config_from_args(build_parser().parse_args(["run"]))
    assert untouched.patience_rounds == 7


def test_a_new_train_field_is_a_flag_of_lesr_train(monkeypatch):
    @dataclasses.dataclass
    class Extended(TrainConfig):
        """TrainConfig and one more field.

        Args:
            warmup: optimiser warm-up, ``"linear"`` or ``"none"``.
        """

        warmup: Literal["linear", "none"] = "none"

    # The module, not the package's ``train`` function of the same name.
    monkeypatch.setattr(importlib.import_module("lesr_torchrl.train"), "TrainConfig", Extended)
    parser = build_parser()
    action = _flags(_command("train"))["warmup"]
    assert action.choices == ("linear", "none")
    assert action.help == 'optimiser warm-up, "linear" or "none" (default: none)'
    args = parser.parse_args(["train", "--task", "Swimmer-v5", "--warmup", "linear"])
    config = Extended(**config_kwargs(args, Extended, exclude=train_command._EXCLUDED))
    assert config.warmup == "linear" and config.algo == "td3"


def test_every_old_spelling_still_works():
    args = build_parser().parse_args(
        ["run", "-K", "3", "-I", "1", "--workers", "2", "--max-retries", "0",
         "--candidate-timeout", "90", "--heartbeat-timeout", "60", "--train-set",
         "eval_every=500", "--train-set", "score_last=2", "--task-file", "a.toml",
         "--task-file", "b.toml", "--n-small", "8e5", "--no-feedback"]
    )  # fmt: skip
    config = run_command.config_from_args(args)
    assert (config.samples, config.iterations, config.max_workers) == (3, 1, 2)
    assert (config.max_retries_per_slot, config.candidate_timeout_s) == (0, 90.0)
    assert config.heartbeat_timeout_s == 60.0 and config.n_small == 800_000
    quick = PRESETS["quick"]["train_overrides"]  # merged under the flags, as before
    assert config.train_overrides == {**quick, "eval_every": 500, "score_last": 2}
    assert config.task_files == ("a.toml", "b.toml") and config.no_feedback is True


def test_generator_types():
    @dataclasses.dataclass
    class Demo:
        """Demo.

        Args:
            flag: a switch.
            pick: one of two.
            sizes: layer sizes; ``None``: the algorithm's.
            options: keywords, 100% free.
            rate: a rate.
            no_cache: skip the cache.
        """

        flag: bool = True
        pick: Literal["a", "b"] = "a"
        sizes: tuple[int, ...] | None = None
        options: dict = dataclasses.field(default_factory=dict)
        rate: float = 0.5
        no_cache: bool = False

    parser = argparse.ArgumentParser()
    add_config_flags(parser, Demo)
    flags = _flags(parser)
    assert flags["sizes"].help == "layer sizes (default: the algorithm's)"
    assert flags["options"].help == "keywords, 100%% free (default: none)"
    assert "100% free" in parser.format_help()
    assert config_kwargs(parser.parse_args([]), Demo) == {}
    given = parser.parse_args(
        ["--no-flag", "--pick", "b", "--sizes", "1", "2", "--options", "k=[1]", "--options",
         "name=x", "--rate", "1e-3"]
    )  # fmt: skip
    assert Demo(**config_kwargs(given, Demo)) == Demo(
        flag=False, pick="b", sizes=(1, 2), options={"k": [1], "name": "x"}, rate=1e-3
    )
    # A field named no_x: its own flag --no-x turns it on, --no-no-x off.
    assert parser.parse_args(["--no-cache"]).no_cache is True
    assert parser.parse_args(["--no-no-cache"]).no_cache is False
    with pytest.raises(ValueError, match=r"^--options 'novalue' must be KEY=VALUE$"):
        config_kwargs(parser.parse_args(["--options", "novalue"]), Demo)
    for argv in (["--pick", "c"], ["--sizes", "1.5"], ["--rate", "x"]):
        with pytest.raises(SystemExit):
            parser.parse_args(argv)


def test_bad_values_are_one_line_errors(capsys):
    parser = build_parser()
    for argv, words in (
        (["run", "--n-small", "2.5"], "argument --n-small: invalid int value: '2.5'"),
        (["run", "--mode", "bogus"], "argument --mode: invalid choice: 'bogus'"),
        (["train", "--task", "Swimmer-v5", "--steps", "abc"], "invalid int value: 'abc'"),
    ):
        with pytest.raises(SystemExit) as exit_info:
            parser.parse_args(argv)
        err = capsys.readouterr().err
        assert exit_info.value.code == 2 and words in err.splitlines()[-1], err
        assert "Traceback" not in err

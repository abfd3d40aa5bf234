"""Command-line flags generated from a config dataclass, so each option is declared once.

Each field becomes ``--field-name``: its type from the annotation (``bool`` a
``--x/--no-x`` pair, ``X | None`` an optional ``X``, a tuple or list of ``X`` one or
more values, ``Literal`` its choices, a dict repeatable ``KEY=VALUE`` pairs), its help
from the class docstring's ``Args:`` section, with the field's default. Every flag
defaults to ``None`` (not given), so :func:`config_kwargs` passes on only what was
typed and the config (or a preset under it) supplies the rest.

Examples:
    >>> import argparse, dataclasses
    >>> @dataclasses.dataclass
    ... class Demo:
    ...     '''A demo.
    ...
    ...     Args:
    ...         n_small: steps per candidate (``paper``: 8e5).
    ...         seeds: seeds to train.
    ...         limit_s: wall-clock limit; ``None``: no limit.
    ...     '''
    ...
    ...     n_small: int = 800_000
    ...     seeds: tuple[int, ...] = (0, 1)
    ...     limit_s: float | None = None
    >>> parser = argparse.ArgumentParser()
    >>> add_config_flags(parser, Demo)
    >>> args = parser.parse_args(["--n-small", "2e3", "--seeds", "3", "4"])
    >>> Demo(**config_kwargs(args, Demo))
    Demo(n_small=2000, seeds=(3, 4), limit_s=None)
    >>> [a.help for a in parser._actions if a.dest == "limit_s"]
    ['wall-clock limit (default: no limit)']
"""

from __future__ import annotations

import argparse
import dataclasses
import inspect
import json
import re
import types
import typing
from collections.abc import Collection, Mapping
from typing import Any

__all__ = ["add_config_flags", "config_kwargs", "field_docs", "llm_option_pairs", "plain"]


def add_config_flags(
    parser: argparse.ArgumentParser | argparse._ArgumentGroup,
    cls: type,
    *,
    exclude: Collection[str] = (),
    aliases: Mapping[str, tuple[str, ...]] | None = None,
    choices: Mapping[str, Collection[Any]] | None = None,
    shown: Mapping[str, str] | None = None,
    helps: Mapping[str, str] | None = None,
) -> None:
    """Add one flag per field of the dataclass ``cls`` to ``parser``.

    Args:
        parser: a parser or an argument group.
        cls: the config dataclass; its ``Args:`` docstring section gives the help.
        exclude: fields that get no flag (internal, or owned by the command).
        aliases: more spellings of a field's flag (``{"samples": ("-K",)}``).
        choices: allowed values of fields whose annotation does not say them.
        shown: the default to print instead of the field's (``"the preset's"``).
        helps: help of fields the docstring does not document.
    """
    aliases, choices, shown = aliases or {}, choices or {}, shown or {}
    hints = typing.get_type_hints(cls)
    docs = {**(helps or {}), **field_docs(cls)}
    for f in dataclasses.fields(cls):
        if f.name in exclude:
            continue
        kwargs = _kind(hints[f.name])
        if f.name in choices:
            kwargs.update(choices=tuple(choices[f.name]), metavar=None)
        text, default = docs.get(f.name, ""), _default(f)
        if f.name in shown:
            default = shown[f.name]
        elif default is None:
            text, default = _none_meaning(text, docs.get("", "none"))
        elif default is dataclasses.MISSING:
            kwargs["required"] = True
        note = "required" if kwargs.get("required") else f"default: {_shown(default)}"
        help_text = f"{text.rstrip('.')} ({note})"
        flag = "--" + f.name.replace("_", "-")
        parser.add_argument(
            flag,
            *aliases.get(f.name, ()),
            dest=f.name,
            default=None,
            help=help_text.replace("%", "%%"),
            **kwargs,
        )


def config_kwargs(
    args: argparse.Namespace, cls: type, *, exclude: Collection[str] = ()
) -> dict[str, Any]:
    """The fields of ``cls`` given on the command line, as keywords of ``cls``.

    Raises:
        ValueError: a ``KEY=VALUE`` flag was given without ``=``.
    """
    hints = typing.get_type_hints(cls)
    out = {}
    for f in dataclasses.fields(cls):
        value = getattr(args, f.name, None)
        if f.name in exclude or value is None:
            continue
        origin = typing.get_origin(_optional(hints[f.name])) or _optional(hints[f.name])
        if origin is dict:
            value = dict(_pair(flag, item) for flag, item in value)
        elif origin is tuple:
            value = tuple(value)
        out[f.name] = value
    return out


def field_docs(cls: type) -> dict[str, str]:
    """``field -> help`` from the ``Args:`` sections of ``cls`` and its bases, as plain
    text; ``""`` maps to what the class says ``None`` means, when it says so."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        doc = inspect.cleandoc(klass.__dict__.get("__doc__") or "")
        head, _, args = doc.partition("\nArgs:\n")
        if not args:
            continue
        if m := re.search(r"``None`` means (.+?)(?: \(|\.\s|\.$)", head, flags=re.S):
            docs[""] = plain(m.group(1)).strip('"')
        name, indent = None, None
        for line in args.splitlines():
            stripped = line.lstrip()
            depth = len(line) - len(stripped)
            if indent is None and stripped:
                indent = depth
            m = re.match(r"(\w+): (.*)", stripped)
            if m and depth == indent:
                name = m.group(1)
                docs[name] = m.group(2).strip()
            elif name and stripped and depth > indent:
                docs[name] += " " + stripped
            elif stripped:
                break  # the next section (Examples:)
    return {k: plain(v) for k, v in docs.items()}


def plain(text: str) -> str:
    """RST inline markup as plain text: ``x`` -> x, :class:`~a.B` -> B.

    Examples:
        >>> plain("``None``: :func:`~lesr_torchrl.search.training_limit_s`")
        'None: training_limit_s'
    """
    text = re.sub(r":\w+:`~?([^`]*?)`", lambda m: m.group(1).rsplit(".", 1)[-1], text)
    return text.replace("``", "")


class _Pairs(argparse.Action):
    """``KEY=VALUE``, repeatable. Kept as typed, with the flag it came with, so that a
    malformed pair becomes the command's own one-line error (see :func:`config_kwargs`)."""

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        typed = getattr(namespace, self.dest, None) or []
        setattr(namespace, self.dest, [*typed, (option_string, values)])


class _Switch(argparse.BooleanOptionalAction):
    """``--x`` / ``--no-x``. argparse's own reads any ``--no-`` as off, which would turn
    a field named ``no_feedback`` off with its own flag ``--no-feedback``."""

    def __init__(self, option_strings, dest, **kwargs) -> None:
        self.positive = tuple(option_strings)
        super().__init__(option_strings, dest, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        setattr(namespace, self.dest, option_string in self.positive)


def llm_option_pairs(items: list[str]) -> dict[str, Any]:
    """``--llm-option KEY=VALUE`` values as a dict (VALUE read as JSON, else text).

    Examples:
        >>> llm_option_pairs(["temperature=0.5", "model=m"])
        {'temperature': 0.5, 'model': 'm'}

    Raises:
        ValueError: an item without ``=``.
    """
    return dict(_pair("--llm-option", item) for item in items)


def _pair(flag: str, item: str) -> tuple[str, Any]:
    key, sep, value = item.partition("=")
    if not sep:
        raise ValueError(f"{flag} {item!r} must be KEY=VALUE")
    try:
        return key.strip(), json.loads(value.strip())
    except ValueError:
        return key.strip(), value.strip()


def _int(text: str) -> int:
    """An integer, also written as ``8e5`` (the paper's notation for step counts)."""
    try:
        return int(text)
    except ValueError:
        pass
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not value.is_integer():
        raise argparse.ArgumentTypeError(f"invalid int value: {text!r}")
    return int(value)


def _optional(hint: Any) -> Any:
    """``X`` of ``X | None``; any other hint as it is."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        rest = [a for a in typing.get_args(hint) if a is not type(None)]
        if len(rest) == 1:
            return rest[0]
    return hint


def _kind(hint: Any) -> dict[str, Any]:
    """argparse keywords for a field annotated ``hint``."""
    hint = _optional(hint)
    origin, params = typing.get_origin(hint), typing.get_args(hint)
    if origin is typing.Literal:
        return {"choices": params, "type": type(params[0])}
    if origin in (tuple, list):
        return {**_kind(params[0] if params else str), "nargs": "+", "action": "extend"}
    if hint is dict or origin is dict:
        return {"action": _Pairs, "metavar": "KEY=VALUE"}
    if hint is bool:
        return {"action": _Switch}
    if hint is int:
        return {"type": _int, "metavar": "INT"}
    if hint is float:
        return {"type": float, "metavar": "FLOAT"}
    return {"type": str, "metavar": "TEXT"}


def _default(f: dataclasses.Field) -> Any:
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return f.default


def _none_meaning(text: str, fallback: str) -> tuple[str, str]:
    """``text`` without its clause on ``None`` (``"...; None: no limit."``), and what
    that clause says ``None`` means (``fallback`` when it has none)."""
    m = re.search(r"(\(|; |\. |^)None(?::| is)? ", text)
    if not m:
        return text, fallback
    i, depth = m.end(), 0
    while i < len(text):
        c = text[i]
        if c == ")" and depth == 0 or depth == 0 and c == ";":
            break
        if c == "." and depth == 0 and text[i + 1 : i + 2] in ("", " "):
            break
        depth += (c == "(") - (c == ")")
        i += 1
    meaning = text[m.end() : i].strip()
    end = i + 1 if m.group(1) == "(" else i  # the clause's own closing parenthesis
    head, tail = text[: m.start()].rstrip(), text[end:].lstrip()
    return (head + ("" if tail[:1] in ("", ".", ";", ",") else " ") + tail).strip(), meaning


def _shown(value: Any) -> str:
    if isinstance(value, str):
        return value
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, tuple | list):
        return " ".join(map(str, value)) if value else "none"
    if isinstance(value, dict):
        return " ".join(f"{k}={v}" for k, v in value.items()) if value else "none"
    return str(value)

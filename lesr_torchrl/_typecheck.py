"""Whether a plain value fits a type hint, and the hint in words: the one check of the
options an algorithm (``TrainConfig.algo_options``) or an LLM backend
(``--llm-option``) is given. Light.

Examples:
    >>> fits(3, int), fits(3, float), fits(True, int), fits([1, 2], tuple[int, ...])
    (True, True, False, True)
    >>> hint_name(tuple[int, ...])
    'list of int'
"""

from __future__ import annotations

import types
import typing
from typing import Any

__all__ = ["fits", "hint_name"]


def _union_args(hint: Any) -> tuple[Any, ...] | None:
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        return typing.get_args(hint)
    return None


def hint_name(hint: Any) -> str:
    """``hint`` in words (``int``, ``list of int``, ``'fast' | 'stock'``)."""
    union = _union_args(hint)
    if union is not None:
        return " | ".join(hint_name(a) for a in union)
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is typing.Literal:
        return " | ".join(repr(a) for a in args)
    if origin in (tuple, list):
        return f"list of {hint_name(args[0]) if args else 'values'}"
    if hint is type(None):
        return "None"
    if hint is Any:
        return "any"
    return getattr(hint, "__name__", str(hint))


def fits(value: Any, hint: Any) -> bool:
    """Whether ``value`` (as JSON or a command line gives it) is of type ``hint``; an
    int fits a float, a list a tuple; hints it cannot judge accept anything."""
    union = _union_args(hint)
    if union is not None:
        return any(fits(value, a) for a in union)
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is typing.Literal:
        return value in args
    if origin in (tuple, list):
        inner = args[0] if args else Any
        return isinstance(value, list | tuple) and all(fits(v, inner) for v in value)
    if hint is type(None):
        return value is None
    if hint is bool:
        return isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if hint is float:
        return isinstance(value, int | float) and not isinstance(value, bool)
    if hint is str:
        return isinstance(value, str)
    if isinstance(hint, type) and origin is None:
        return isinstance(value, hint)
    return True

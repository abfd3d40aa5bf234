"""Generated code: extract it from an LLM answer, check it statically, validate it
isolated on real states, load it restricted, and explain every rejection.

Importing this package is light: the plain values (:class:`CheckedCode`,
:class:`Verdict`, :class:`CodeRejected`) load at once, the checker (numpy,
RestrictedPython) on first use.

Examples:
    >>> from lesr_torchrl.codegen import check_answer
    >>> v = check_answer("no code here", "Swimmer-v5")
    >>> v.accepted, v.stage
    (False, 'extract')
"""

from __future__ import annotations

from lesr_torchrl._lazy import lazy_getattr
from lesr_torchrl.codegen.types import CheckedCode, CodeRejected, Verdict

__all__ = [
    "CheckedCode",
    "CodeRejected",
    "Verdict",
    "check_answer",
    "check_code",
    "extract_code",
    "features_in_code",
    "load_pair",
    "source_states",
    "static_check",
]

_LAZY = {
    "check_answer": "lesr_torchrl.codegen.check",
    "check_code": "lesr_torchrl.codegen.check",
    "source_states": "lesr_torchrl.codegen.check",
    "extract_code": "lesr_torchrl.codegen.extract",
    "features_in_code": "lesr_torchrl.codegen.features",
    "static_check": "lesr_torchrl.codegen.static",
    "load_pair": "lesr_torchrl.codegen.sandbox",
}


__getattr__ = lazy_getattr(__name__, _LAZY, globals())


def __dir__() -> list[str]:
    return sorted(__all__)

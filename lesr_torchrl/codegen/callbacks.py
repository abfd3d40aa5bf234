"""Routes by which numpy's C code would call Python or write to a stream, closed.

numpy's floating-point error handling can print to the process's stderr
(``np.errstate(all="print")``), call ``.write`` on an object (``"log"``) or call any
Python callable (``"call"``, ``np.errstate(call=f)``), from C, past the attribute guard
and on every later call; an object-dtype array makes every ufunc call a Python method
of each element (``np.sqrt`` calls ``x.sqrt()``). The static check refuses the
spellings it can see (:func:`callback_problem`); the numpy proxy's ``np.errstate`` is
:func:`errstate`, which takes the computing modes only, whatever the spelling; and
``np.seterr``, ``np.seterrcall``, ``np.frompyfunc`` and ``np.object_`` are not in the
allowlist at all. Light module (numpy imported inside).
"""

from __future__ import annotations

import ast
from collections.abc import Callable
from typing import Any

__all__ = ["ERROR_MODES", "callback_problem", "errstate"]

ERROR_MODES = ("ignore", "warn", "raise")  # what np.errstate may ask for
_ERROR_KINDS = ("all", "divide", "over", "under", "invalid")
_MODES_WHY = (
    "np.errstate may only use the modes 'ignore', 'warn' and 'raise' (for all, divide, "
    "over, under, invalid): 'print', 'log' and call= make numpy's C code write to the "
    "terminal or call Python on every later error"
)
_OBJECT_WHY = (
    "object-dtype arrays are not allowed: numpy then calls Python methods of each "
    "element from C; use float arrays (dtype=float)"
)


def errstate(**modes: Any) -> Any:
    """``np.errstate`` for generated code: the modes ``ignore``, ``warn``, ``raise`` only.

    Raises:
        TypeError: another keyword (``call=``).
        ValueError: another mode (``"print"``, ``"log"``, ``"call"``, a non-string).

    Examples:
        >>> import numpy as np
        >>> with errstate(divide="ignore"):
        ...     float(np.float64(1.0) / 0.0)
        inf
    """
    import numpy as np

    for kind, mode in modes.items():
        if kind not in _ERROR_KINDS:
            raise TypeError(f"np.errstate({kind}=...) is not available: {_MODES_WHY}")
        if mode is not None and not (type(mode) is str and mode in ERROR_MODES):
            raise ValueError(f"np.errstate({kind}={mode!r:.40}) is not available: {_MODES_WHY}")
    return np.errstate(**modes)


def callback_problem(call: ast.Call, is_numpy: Callable[[ast.AST], bool]) -> str | None:
    """Why ``call`` would let numpy's C code call Python or print, if it would.

    Args:
        call: a call in the generated code.
        is_numpy: whether an expression names the numpy module.

    Returns:
        The reason, or ``None``.

    Examples:
        >>> call = ast.parse("np.errstate(all='print')").body[0].value
        >>> callback_problem(call, lambda n: isinstance(n, ast.Name) and n.id == "np")[:12]
        'np.errstate '
    """
    func = call.func
    if isinstance(func, ast.Attribute) and func.attr == "errstate" and is_numpy(func.value):
        for kw in call.keywords:
            if kw.arg is not None and kw.arg not in _ERROR_KINDS:
                return _MODES_WHY
            value = kw.value
            if isinstance(value, ast.Constant) and value.value not in (*ERROR_MODES, None):
                return _MODES_WHY
        if call.args:
            return _MODES_WHY
    for node in [*call.args, *(kw.value for kw in call.keywords)]:
        if (
            isinstance(node, ast.Constant)
            and isinstance(node.value, str)
            and _is_object(node.value)
        ):
            return _OBJECT_WHY
    return None


def _is_object(spelling: str) -> bool:
    import warnings

    import numpy as np

    if len(spelling) > 16:
        return False
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # numpy deprecates some spellings ("a")
            return np.dtype(spelling).kind == "O"
    except (TypeError, ValueError, SyntaxError):
        return False

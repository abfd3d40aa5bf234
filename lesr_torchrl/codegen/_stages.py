"""The checker's own stages in this process, each bounded and each failure a verdict.

Extraction and the static check run here, in the caller's process, on text an
attacker wrote. :func:`run_stage` runs one of them in a helper thread under a
wall-clock limit (the child's limit, so this process is never stalled longer than
the child may be), and turns whatever it raises into a
:class:`~lesr_torchrl.codegen.types.CodeRejected` naming the stage: a rejection
with a reason, never a traceback. A failure of the checker itself is logged with
its traceback; the reason says it is the checker's limit, not necessarily the
code's error. :class:`CheckerUnavailable` is the one exception that passes: the
checker cannot run at all (its worker process does not start), which is the
installation's problem and must not pass for a verdict on the candidate.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Any, TypeVar

from lesr_torchrl._inert import quoted
from lesr_torchrl.codegen.types import CodeRejected

__all__ = ["CheckerUnavailable", "internal_failure", "run_stage"]

_log = logging.getLogger("lesr_torchrl.codegen")
T = TypeVar("T")


class CheckerUnavailable(RuntimeError):
    """The checker cannot run here (its worker process fails to start)."""


def internal_failure(stage: str, err: BaseException) -> CodeRejected:
    """The rejection for an unexpected exception of the checker's own code, logged.

    Examples:
        >>> import logging; logging.disable(logging.CRITICAL)
        >>> internal_failure("static", KeyError("x")).reason.split(":")[0]
        'the code checker failed in its static stage on this code (KeyError'
        >>> logging.disable(logging.NOTSET)
    """
    _log.error("the code checker failed in its %s stage", stage, exc_info=err)
    return CodeRejected(
        f"the code checker failed in its {stage} stage on this code ({type(err).__name__}: "
        f"{quoted(str(err), 160)}); that is a limit of the checker rather than an error "
        "it found: write simpler, flatter code (short expressions, few helpers)",
        stage,
    )


def run_stage(stage: str, limit_s: float, fn: Callable[..., T], *args: Any, **kwargs: Any) -> T:
    """``fn(*args, **kwargs)`` under a wall-clock limit; every failure a rejection.

    Args:
        stage: the verdict's stage for a failure (``"extract"``, ``"static"``).
        limit_s: seconds the stage may take.
        fn: the stage.

    Returns:
        What ``fn`` returns.

    Raises:
        CodeRejected: what ``fn`` raised; a timeout (``stage="timeout"``); or, for
            any other exception, :func:`internal_failure`.

    Examples:
        >>> run_stage("static", 1.0, len, "abc")
        3
        >>> import time
        >>> try:
        ...     run_stage("static", 0.05, time.sleep, 1)
        ... except CodeRejected as err:
        ...     print(err.stage, err.reason.split(":")[0])
        timeout the static check did not finish within 0.05 s
    """
    box: dict[str, Any] = {}

    def target() -> None:
        try:
            box["value"] = fn(*args, **kwargs)
        except BaseException as err:  # reported to the caller's thread below
            box["error"] = err

    # A daemon thread: one past its limit is left to finish on its own (every walk
    # of the checker is linear in its bounded input) and never holds up an exit.
    thread = threading.Thread(target=target, name=f"lesr-check-{stage}", daemon=True)
    thread.start()
    thread.join(limit_s)
    if thread.is_alive():
        raise CodeRejected(
            f"the {stage} check did not finish within {limit_s:g} s: the code is too "
            "large or too convoluted to analyse; write short, plain numerical code",
            "timeout",
        )
    err = box.get("error")
    if err is None:
        return box["value"]
    if isinstance(err, (CodeRejected, CheckerUnavailable)):
        raise err
    if not isinstance(err, Exception):  # KeyboardInterrupt, SystemExit: not verdicts
        raise err
    raise internal_failure(stage, err) from None

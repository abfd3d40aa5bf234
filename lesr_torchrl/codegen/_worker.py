"""The child process that runs generated code: ``python -m lesr_torchrl.codegen._worker``.

It imports numpy and RestrictedPython only (no torch), reads one JSON request on
stdin (the code, the real source states, the limits), sets its own memory, CPU and
file-size limits, loads the code restricted and validates it
(:mod:`~lesr_torchrl.codegen._validate`). It writes JSON lines
on stdout: first the verdict of the required checks (``"phase": "main"``: real
states and edge states, with a digest of the outputs), flushed at once, then the
optional facts (``"phase": "extra"``: the batched flag). A child killed during the
optional phase therefore still yields a verdict. With ``"mode": "outputs"`` it only
computes the pair on the states and writes their digest (``"phase": "outputs"``):
the parent runs that under another hash seed and compares. The parent treats every
byte from here as untrusted data.
"""

from __future__ import annotations

import json
import os
import resource
import sys
from typing import Any

from lesr_torchrl._inert import quoted

__all__ = ["main", "outputs"]


def _set_limits(memory_mb: float, cpu_s: float) -> None:
    # Address space: the baseline (interpreter + numpy) plus what the code may use.
    base = 0
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmSize:"):
                    base = int(line.split()[1]) * 1024
    except OSError:
        base = 512 * 2**20
    limit = int(base + memory_mb * 2**20)
    cpu = max(1, int(cpu_s + 0.999))
    for which, value in (
        (resource.RLIMIT_AS, (limit, limit)),
        (resource.RLIMIT_CPU, (cpu, cpu + 1)),
        (resource.RLIMIT_FSIZE, (0, 0)),  # no file writes at all
        (resource.RLIMIT_CORE, (0, 0)),  # a crash leaves no core file
    ):
        try:
            resource.setrlimit(which, value)
        except (ValueError, OSError):  # a platform without this limit (RLIMIT_AS on macOS)
            continue


def outputs(request: dict[str, Any]) -> dict[str, Any]:
    """Compute the pair on the request's states only (the second-hash-seed run).

    Args:
        request: ``code``, ``states`` and ``source_dim``.

    The pair runs in another order than in the main worker (other states first, then
    the real ones shuffled), so a result that depends on the calls before it differs.

    Returns:
        ``{"phase": "outputs", "digest": ...}`` (the same digest
        :func:`~lesr_torchrl.codegen._validate.validate` reports for the same results),
        ``{"phase": "outputs", "layout": True}`` when the results differ between the
        memory layouts it ran the pair in, or ``{"phase": "outputs", "error": ...}``.
    """
    from lesr_torchrl.codegen._order import as_training_states, pair_outputs
    from lesr_torchrl.codegen._probes import digest
    from lesr_torchrl.codegen.sandbox import exec_module

    digests = []
    try:
        states = as_training_states(request["states"])
        for shift in range(_LAYOUTS):
            _shift_addresses(shift)
            ns = exec_module(request["code"])
            _PADDING.append(ns)  # alive: the next layout's objects go elsewhere
            f, g = ns["revise_state"], ns["intrinsic_reward"]
            digests.append(digest(pair_outputs(f, g, states, int(request["source_dim"]))))
    except BaseException as err:  # any failure here is a difference from the main run
        return {"phase": "outputs", "error": f"{type(err).__name__}: {quoted(str(err))}"}
    if len(set(digests)) > 1:  # the parent names the cause
        return {"phase": "outputs", "layout": True}
    return {"phase": "outputs", "digest": digests[0]}


_PADDING: list[Any] = []
# Memory layouts the second worker runs the pair in: its functions at other addresses
# each time (a set of two functions takes both orders within four shifts).
_LAYOUTS = 4


def _shift_addresses(shift: int) -> None:
    """Move where this process allocates the pair's next objects: ``shift`` (plus a
    per-process odd number of) function objects, dicts and small lists kept alive. A
    pair whose results depend on addresses (a set of its functions iterated, a
    function's ``repr``) computes something else in one of the layouts, as it would in
    a training process."""
    n = shift + (1 + 2 * (os.getpid() % 29) if not _PADDING else 0)
    for _ in range(n):
        _PADDING.append((lambda: None, {}, [0] * 3))


def main() -> int:
    """Entry point of the child process (stdin: one JSON request; stdout: JSON lines)."""
    out = sys.stdout

    def emit(obj: dict[str, Any]) -> None:
        out.write(json.dumps(obj) + "\n")
        out.flush()

    request = json.loads(sys.stdin.read())
    sys.stdin.close()
    import warnings

    import numpy as np

    # Every module the checks use is imported before the limits apply.
    from lesr_torchrl.codegen._calls import PhaseTimeout, Reject, record_unraisable
    from lesr_torchrl.codegen._validate import validate

    sys.unraisablehook = record_unraisable  # finalizers' errors are verdicts, not stderr

    np.seterr(all="ignore")  # NaN/inf are reported by the checks, not as warnings
    warnings.simplefilter("ignore")  # stderr is for the worker's own failures
    _set_limits(float(request["memory_mb"]), float(request["cpu_s"]))
    emit({"phase": "start"})  # from here on, a failure is the generated code's
    if request.get("mode") == "outputs":
        emit(outputs(request))
        out.flush()
        os._exit(0)
    try:
        validate(request, emit)
    except Reject as err:
        emit({"phase": "main", "ok": False, "stage": err.stage, "reason": err.reason})
    except PhaseTimeout:
        emit({"phase": "main", "ok": False, "stage": "timeout", "reason": "timed out"})
    except MemoryError:
        emit(
            {
                "phase": "main",
                "ok": False,
                "stage": "memory",
                "reason": "the code ran out of memory; build only small arrays",
            }
        )
    except BaseException as err:  # anything else is a failure of the code, reported as such
        emit(
            {
                "phase": "main",
                "ok": False,
                "stage": "validate",
                "reason": f"the code raised {type(err).__name__}: {quoted(str(err))}",
            }
        )
    out.flush()
    os._exit(0)  # skip interpreter teardown (and any finalizer the code left behind)


if __name__ == "__main__":
    sys.exit(main())

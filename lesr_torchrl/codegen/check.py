"""Check an LLM answer end to end: extract, static check, validate in a child process.

Generated code never runs in this process. :func:`check_code` sends the code and
real source states (a short random-policy rollout of the task's env, from
:func:`lesr_torchrl.tasks.sample_source_states`) to a fresh
``python -m lesr_torchrl.codegen._worker`` that imports numpy only, limits its own
address space (``memory_mb`` above its baseline), CPU time and file writes, and is
killed at ``timeout_s`` wall-clock seconds. The states are those training hands the
pair: float32 values (the env's observations as the transforms cast them) in float64
arrays, and ``intrinsic_reward`` gets the joint state with its features cast to
float32, as the transforms write it. What counts as a pass:

* ``revise_state(s)`` returns a 1-D array-like of floats, finite in float32, of the same
  length >= d on every state, whose first d entries equal ``s`` within
  ``rtol=PREFIX_RTOL, atol=PREFIX_ATOL`` (float32 precision: the transforms feed
  float32 observations);
* ``intrinsic_reward(updated_s)`` returns one finite number with
  ``|r| <= REWARD_BOUND`` on every state;
* both are pure: called again on the same states in reverse order (sets of
  strings iterated the other way round) they return identical results, called
  twice on the same state after freed memory was filled with two different bytes
  they return the same bits (no uninitialised memory), called after a few hundred
  other states and in a shuffled order they return the same bits, neither modifies its
  argument or a module-level value (those are read-only, and compared before and
  after), and a second worker under another ``PYTHONHASHSEED``, run at the same
  time and calling the states in another order, computes the same outputs (training
  processes do not pin the seed);
* each takes at most ``MAX_CALL_US`` microseconds per call on every state (the
  slowest state decides; a call over the limit is timed again, best of two, so one
  pause of a shared machine does not reject);
* on edge states (zeros, 10x the largest magnitudes, their negatives) neither hangs
  nor goes over the time limit.

Then, as facts rather than verdicts: whether a 2-D batch of states gives the same
rows (``batched``), and warnings for odd results on edge states (NaN, exceptions,
large rewards), which never reject.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from lesr_torchrl._inert import inert, inert_lines, quoted
from lesr_torchrl.codegen._stages import CheckerUnavailable, internal_failure, run_stage
from lesr_torchrl.codegen.types import CheckedCode, CodeRejected, Verdict

if TYPE_CHECKING:
    import numpy as np

    from lesr_torchrl.tasks.base import Task

__all__ = [
    "DEFAULT_MEMORY_MB",
    "DEFAULT_N_STATES",
    "DEFAULT_TIMEOUT_S",
    "MAX_CALL_US",
    "PREFIX_ATOL",
    "PREFIX_RTOL",
    "REWARD_BOUND",
    "check_answer",
    "check_code",
    "source_states",
]

DEFAULT_TIMEOUT_S = 10.0  # wall clock for load + checks; far more than a healthy answer needs
DEFAULT_MEMORY_MB = 512.0  # address space the generated code may add to the worker's
DEFAULT_N_STATES = 64  # states of the random rollout the checks run on
MAX_CALL_US = 2000.0  # the limit of every call, on every state: both run on every env step
REWARD_BOUND = 100.0  # |intrinsic_reward| limit on real states
PREFIX_RTOL = 1e-5  # revise_state(s)[:d] == s within float32 precision
PREFIX_ATOL = 1e-6
_PHASE_TIMEOUT_S = 1.0  # each optional phase (batched call, edge states)
_MAX_OUTPUT_BYTES = 1 << 20
# The checker's worker pins the hash seed (reproducible verdicts); the second worker
# runs under another one, as training processes (which do not pin it) may.
_HASH_SEEDS = ("0", "1")

_STATE_CACHE: dict[tuple[str, int, int], Any] = {}


def source_states(task: Task | str, n: int = DEFAULT_N_STATES, seed: int = 0) -> np.ndarray:
    """Real source states for validation, cached per ``(task, n, seed)`` in memory.

    Args:
        task: a :class:`~lesr_torchrl.tasks.base.Task` or a task id.
        n: number of states.
        seed: rollout seed.

    Returns:
        A float64 array ``[n, d]`` (a copy; the cache is not exposed).

    Examples:
        >>> source_states("Swimmer-v5", 8).shape
        (8, 8)
    """
    import numpy as np

    from lesr_torchrl.tasks import get_task, sample_source_states

    task = get_task(task) if isinstance(task, str) else task
    key = (task.id, int(n), int(seed))
    if key not in _STATE_CACHE:
        states = np.asarray(sample_source_states(task, n, seed), dtype=np.float64)
        _STATE_CACHE[key] = states
    return _STATE_CACHE[key].copy()


def _resolve(task: Task | str) -> Task:
    from lesr_torchrl.tasks import get_task

    return get_task(task) if isinstance(task, str) else task


def check_answer(
    answer: str,
    task: Task | str,
    *,
    timeout_s: float = DEFAULT_TIMEOUT_S,
    memory_mb: float = DEFAULT_MEMORY_MB,
    states: np.ndarray | None = None,
) -> Verdict:
    """Check a whole LLM answer: extract the module, check it, validate it isolated.

    Never raises for anything in the answer; the verdict says what happened.

    Args:
        answer: the LLM's full response text.
        task: a :class:`~lesr_torchrl.tasks.base.Task` or a task id.
        timeout_s: wall-clock limit of the child process.
        memory_mb: memory the generated code may allocate.
        states: source states ``[n, d]`` to validate on (default: a cached random
            rollout of the task, :func:`source_states`), rounded to float32 values as
            training feeds them.

    Returns:
        A :class:`Verdict`; ``verdict.answer`` keeps the full answer.

    Examples:
        >>> answer = '''Here are my functions:
        ... ```python
        ... import numpy as np
        ... def revise_state(s):
        ...     return np.concatenate([s, np.cos(s[:3])])
        ... def intrinsic_reward(updated_s):
        ...     return float(np.tanh(updated_s[3]))
        ... ```'''
        >>> v = check_answer(answer, "Swimmer-v5")
        >>> v.accepted, v.checked.n_features, v.checked.batched
        (True, 3, False)
    """
    from lesr_torchrl.codegen.extract import extract_code_lines

    try:
        code, line_map = run_stage("extract", timeout_s, extract_code_lines, answer)
    except CodeRejected as err:
        return Verdict(False, err.stage, err.reason, answer=answer)
    verdict = check_code(
        code, task, timeout_s=timeout_s, memory_mb=memory_mb, states=states, line_map=line_map
    )
    return Verdict(
        verdict.accepted,
        verdict.stage,
        verdict.reason,
        checked=verdict.checked,
        answer=answer,
        code=code,
        warnings=verdict.warnings,
    )


def check_code(
    code: str,
    task: Task | str,
    *,
    timeout_s: float = DEFAULT_TIMEOUT_S,
    memory_mb: float = DEFAULT_MEMORY_MB,
    states: np.ndarray | None = None,
    line_map: tuple[int, ...] | None = None,
) -> Verdict:
    """Check a module's source: static check here, validation in a child process.

    Args:
        code: the module defining ``revise_state`` and ``intrinsic_reward``.
        task: a :class:`~lesr_torchrl.tasks.base.Task` or a task id.
        timeout_s: wall-clock limit of the child process.
        memory_mb: memory the generated code may allocate.
        states: source states ``[n, d]`` (default: :func:`source_states`), rounded to
            float32 values as training feeds them.
        line_map: where each code line sits in the answer it was extracted from
            (reasons then name the answer's lines); ``None``: the code is the file.

    Returns:
        A :class:`Verdict`; when accepted, ``verdict.checked`` is the
        :class:`CheckedCode` the transforms take.

    Examples:
        >>> v = check_code("def revise_state(s):\\n    return s\\n", "Swimmer-v5")
        >>> v.accepted, v.stage
        (False, 'static')
    """
    import numpy as np

    from lesr_torchrl.codegen.static import static_check

    task = _resolve(task)  # an unknown task id is the caller's error: KeyError
    if states is not None:
        states = np.asarray(states, dtype=np.float64)
        if states.ndim != 2 or states.shape[1] != task.source_dim or len(states) == 0:
            raise ValueError(
                f"states have shape {states.shape}, but task {task.id!r} has "
                f"{task.source_dim} source dims; pass [n, {task.source_dim}] states, n >= 1"
            )
        if not np.isfinite(states).all():
            raise ValueError("states contain NaN or inf; pass real (finite) source states")
    try:
        # Under the child's limit: the parent's analysis of hostile text is bounded too.
        run_stage("static", timeout_s, static_check, code, line_map=line_map)
    except CodeRejected as err:
        return Verdict(False, err.stage, err.reason, code=code)
    if states is None:
        states = source_states(task)
    # The states as training hands them to the pair: float32 observations, in float64.
    with np.errstate(over="ignore"):
        states = states.astype(np.float32).astype(np.float64)
    if not np.isfinite(states).all():
        raise ValueError("states are beyond float32's range; pass real source states")
    try:
        return _validated(code, task, states, timeout_s, memory_mb, line_map)
    except CheckerUnavailable:
        raise
    except Exception as err:  # the checker's own failure: a rejection naming the stage
        failure = internal_failure("validate", err)
        return Verdict(False, failure.stage, failure.reason, code=code)


def _validated(
    code: str,
    task: Task,
    states: np.ndarray,
    timeout_s: float,
    memory_mb: float,
    line_map: tuple[int, ...] | None,
) -> Verdict:
    """The child processes' verdict on code that passed the static check."""
    d = task.source_dim
    request = {
        "code": code,
        "states": states.tolist(),
        "source_dim": d,
        "max_call_us": MAX_CALL_US,
        "reward_bound": REWARD_BOUND,
        "prefix_rtol": PREFIX_RTOL,
        "prefix_atol": PREFIX_ATOL,
        "phase_timeout_s": min(_PHASE_TIMEOUT_S, timeout_s / 4),
        "memory_mb": memory_mb,
        "cpu_s": timeout_s,
        "line_map": list(line_map or ()),
    }
    main, extra, failure, second = _run_workers(request, timeout_s, memory_mb)
    if failure is not None:
        stage, reason = failure
        return Verdict(False, stage, reason, code=code)
    assert main is not None
    if not main.get("ok"):
        return Verdict(
            False, str(main.get("stage", "validate")), str(main.get("reason")), code=code
        )
    if second is not None and second.get("layout"):
        return Verdict(
            False,
            "validate",
            "in a second process the same code gave different results in different memory "
            "layouts: the result depends on where its objects lie in memory (a set of "
            "functions iterated, a function's repr or id), which differs in every "
            "training process; use a list or tuple, and compute every value from the "
            "argument alone",
            code=code,
        )
    if second is None or second.get("digest") != main.get("digest"):
        got = "did not finish" if second is None else "gave different results"
        if second is not None and second.get("error"):
            got = f"raised {inert(second['error'], 240)}"
        return Verdict(
            False,
            "validate",
            f"in a second process with another hash seed (PYTHONHASHSEED), calling it "
            f"on the same states in another order, the same code {got}: the result "
            "depends on the iteration order of a set (or of dict/set hashing) of "
            "strings, e.g. list({'a', 'b'}), next(iter(a_set)), ''.join(a_set) or a loop "
            "over a set, or on the calls before it. Both differ between the checker and "
            "every training process; use a list or tuple, or sorted(the_set), and "
            "compute every value from the argument alone.",
            code=code,
        )
    feature_dim = int(main["feature_dim"])
    warnings = tuple(str(w) for w in main.get("warnings", ()))
    warnings += tuple(str(w) for w in (extra or {}).get("warnings", ()))
    if extra is None:
        warnings += ("the optional check (batched call) did not finish",)
    checked = CheckedCode(
        code=code,
        task_id=task.id,
        source_dim=d,
        feature_dim=feature_dim,
        n_features=feature_dim - d,
        batched=bool((extra or {}).get("batched", False)),
        revise_state_us=float(main["revise_state_us"]),
        intrinsic_reward_us=float(main["intrinsic_reward_us"]),
        warnings=warnings,
        max_call_s=max(float(main["revise_state_max_us"]), float(main["intrinsic_reward_max_us"]))
        / 1e6,
    )
    return Verdict(True, "ok", "", checked=checked, code=code, warnings=warnings)


def _worker_env(hash_seed: str = _HASH_SEEDS[0]) -> dict[str, str]:
    root = str(Path(__file__).resolve().parents[2])
    env = {
        "PATH": os.environ.get("PATH", "/usr/bin:/bin"),
        "PYTHONPATH": root,
        # One BLAS thread: less address space, no thread pool for the code to use.
        "OPENBLAS_NUM_THREADS": "1",
        "OMP_NUM_THREADS": "1",
        "MKL_NUM_THREADS": "1",
        "PYTHONDONTWRITEBYTECODE": "1",
        "PYTHONHASHSEED": hash_seed,
    }
    for key in ("LD_LIBRARY_PATH", "LANG", "LC_ALL", "TMPDIR"):
        if key in os.environ:
            env[key] = os.environ[key]
    return env


def _spawn(hash_seed: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "lesr_torchrl.codegen._worker"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=_worker_env(hash_seed),
        cwd="/",
        start_new_session=True,  # a hard kill reaches anything it might leave behind
    )


def _communicate(
    proc: subprocess.Popen, payload: bytes, timeout_s: float
) -> tuple[bytes, bytes, bool]:
    try:
        stdout, stderr = proc.communicate(payload, timeout=timeout_s)
        return stdout, stderr, False
    except subprocess.TimeoutExpired:
        _kill(proc)
        stdout, stderr = proc.communicate()
        return stdout, stderr, True


def _run_workers(
    request: dict[str, Any], timeout_s: float, memory_mb: float
) -> tuple[dict | None, dict | None, tuple[str, str] | None, dict | None]:
    """The full validation and, at the same time, the outputs under another hash seed.

    Returns:
        ``(main, extra, failure, second)``: the main worker's result lines (or the
        failure), and the second worker's ``outputs`` line (``None`` when it gave
        none, or when the main result makes it moot).
    """
    second_payload = json.dumps({**request, "mode": "outputs"}).encode()
    second_proc = _spawn(_HASH_SEEDS[1])
    result: list[tuple[bytes, bytes, bool]] = []
    thread = threading.Thread(
        target=lambda: result.append(_communicate(second_proc, second_payload, timeout_s)),
        daemon=True,
    )
    thread.start()
    try:
        main, extra, failure = _run_worker(request, timeout_s, memory_mb)
    except BaseException:
        _kill(second_proc)
        raise
    if failure is not None or main is None or not main.get("ok"):
        _kill(second_proc)  # the verdict is a rejection already
        thread.join()
        return main, extra, failure, None
    thread.join()
    stdout, stderr, timed_out = result[0] if result else (b"", b"", True)
    started, second = False, None
    for line in stdout[:_MAX_OUTPUT_BYTES].decode(errors="replace").splitlines():
        try:
            obj = json.loads(line)
        except ValueError:
            continue
        if isinstance(obj, dict) and obj.get("phase") == "start":
            started = True
        elif isinstance(obj, dict) and obj.get("phase") == "outputs" and second is None:
            second = obj
    if not started and not timed_out and (second_proc.returncode or 0) >= 0:
        # As for the main worker: dead before any generated code ran is an
        # installation problem, not a verdict on the candidate.
        raise CheckerUnavailable(
            "the code checker's second worker process failed to start (exit status "
            f"{second_proc.returncode}): "
            f"{inert_lines(stderr.decode(errors='replace').strip()[-2000:])}"
        )
    return main, extra, failure, second


def _run_worker(
    request: dict[str, Any], timeout_s: float, memory_mb: float
) -> tuple[dict | None, dict | None, tuple[str, str] | None]:
    payload = json.dumps(request).encode()
    start = time.monotonic()
    proc = _spawn(_HASH_SEEDS[0])
    stdout, stderr, timed_out = _communicate(proc, payload, timeout_s)
    elapsed = time.monotonic() - start
    started, main, extra = _parse(stdout[:_MAX_OUTPUT_BYTES])
    if main is not None:
        return main, extra, None
    rc = proc.returncode
    if not started and not timed_out and rc is not None and rc >= 0:
        # The worker died before running any generated code: an installation problem,
        # not the candidate's fault, so it must not pass for a rejection.
        raise CheckerUnavailable(
            f"the code checker's worker process failed to start (exit status {rc}): "
            f"{inert_lines(stderr.decode(errors='replace').strip()[-2000:])}\nCheck that "
            f"`{sys.executable} -m lesr_torchrl.codegen._worker` can import numpy and "
            "RestrictedPython."
        )
    if timed_out or rc in (-signal.SIGXCPU, -signal.SIGKILL):
        return (
            None,
            None,
            (
                "timeout",
                f"the code did not finish within {timeout_s:g} s (stopped after "
                f"{elapsed:.1f} s): an infinite loop or a far too slow computation, e.g. "
                "a `while` loop whose condition never changes or a huge Python loop. "
                "Each call must take at most a few milliseconds.",
            ),
        )
    tail = stderr.decode(errors="replace").strip().splitlines()[-1:] or [""]
    if rc is not None and rc < 0:
        name = signal.Signals(-rc).name
        return (
            None,
            None,
            (
                "crash",
                f"the process running the code crashed with signal {name}"
                f"{' (' + quoted(tail[0], 160) + ')' if tail[0] else ''}. This comes from very "
                "deep nesting (thousands of nested map/filter/zip/generator objects or "
                "deep recursion) or a huge allocation; write flat numpy code.",
            ),
        )
    if "MemoryError" in tail[0] or "memory" in tail[0].lower():
        return (
            None,
            None,
            (
                "memory",
                f"the code exceeded the memory limit of {memory_mb:g} MB ({quoted(tail[0], 160)}); "
                "build only small arrays from the state",
            ),
        )
    return (
        None,
        None,
        (
            "crash",
            f"the process running the code exited with status {rc} without a result"
            f"{' (' + quoted(tail[0], 160) + ')' if tail[0] else ''}; the functions must only "
            "compute and return.",
        ),
    )


def _kill(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        proc.kill()


def _parse(stdout: bytes) -> tuple[bool, dict | None, dict | None]:
    started = False
    main = extra = None
    for line in stdout.decode(errors="replace").splitlines():
        try:
            obj = json.loads(line)
        except ValueError:
            continue
        if not isinstance(obj, dict):
            continue
        if obj.get("phase") == "start":
            started = True
        elif obj.get("phase") == "main" and main is None:
            main = obj
        elif obj.get("phase") == "extra" and extra is None:
            extra = obj
    if main is not None and main.get("ok"):
        try:  # a malformed "ok" line counts as no result
            int(main["feature_dim"])
            float(main["revise_state_us"])
            float(main["intrinsic_reward_us"])
            float(main["revise_state_max_us"])
            float(main["intrinsic_reward_max_us"])
        except (KeyError, TypeError, ValueError):
            main = None
    return started, main, extra

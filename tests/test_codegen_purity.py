"""Pure by construction: each class of the hostile answers of issue 23 refused, and the
legitimate answers that resemble them accepted.

1. module-level values from a closed list of kinds (load time), and results that do
   not depend on the calls before; 2. nothing a call leaves runs outside a watched
   call; 3. the checker's states are the states training feeds; 4. outputs judged after
   training's cast; 5. numpy's C code calls no Python and writes to no stream.
"""

from __future__ import annotations

import gc
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from lesr_torchrl.codegen import CodeRejected, check_code, static_check
from lesr_torchrl.codegen._calls import (
    _UNRAISABLE,
    PhaseTimeout,
    Reject,
    finish_leftovers,
    record_unraisable,
)
from lesr_torchrl.codegen._order import joint_state, order_pass, pair_outputs
from lesr_torchrl.codegen.check import source_states
from lesr_torchrl.codegen.frozen import admit_module
from lesr_torchrl.codegen.policy import GENERATED_FILENAME
from lesr_torchrl.codegen.sandbox import exec_module, load_pair
from lesr_torchrl.transforms import CandidateFunctionError, CandidateTimeoutError
from lesr_torchrl.transforms._functions import FunctionCaller

__all__: list[str] = []

TASK = "Swimmer-v5"  # d = 8
D = 8
TAIL = (
    "\ndef revise_state(s):\n    return np.concatenate([s, [float(np.sum(s))]])\n\n"
    "def intrinsic_reward(updated_s):\n    return float(np.tanh(updated_s[-1]))\n"
)


def _module(prelude: str, tail: str = TAIL) -> str:
    return f"import numpy as np\n{prelude}\n{tail}"


def _load_reason(code: str) -> str:
    with pytest.raises(CodeRejected) as err:
        exec_module(code)
    assert err.value.stage == "load", err.value.reason
    assert "\n" not in err.value.reason
    return err.value.reason


def _generated(source: str) -> dict:
    """Host code compiled as if generated (what a route the rules missed would leave)."""
    ns: dict = {}
    exec(compile(source, GENERATED_FILENAME, "exec"), ns)
    return ns


# -- 1. module-level values: a closed list of kinds -----------------------------------

STATEFUL_VALUES = [
    ("_E = ValueError([])", "`_E` is a ValueError"),
    ("_V = {'n': [0]}.values()", "`_V` is a dict_values"),
    ("_I = {'n': [0]}.items()", "`_I` is a dict_items"),
    ("_F = np.zeros(1000).flat", "`_F` is a numpy.flatiter"),
    ("_S = {np.errstate(all='ignore'), np.errstate(all='ignore')}", "numpy.errstate"),
    ("_A = np.array([None, 0], dtype='O')", "dtype object"),
    ("_T = (1.0, ValueError([]))", "holds a ValueError (_T[1])"),
    ("_D = {'k': {'n': [0]}.values()}", "holds a dict_values"),
    ("_U = np.array(['a', 'b'])", "dtype <U1"),
    ("_R = range(3)", "is a range"),
    ("_Z = slice(0, 2)", "is a slice"),
]


@pytest.mark.parametrize(("prelude", "words"), STATEFUL_VALUES)
def test_module_values_outside_the_closed_list_are_refused_at_load(prelude, words):
    reason = _load_reason(_module(prelude))
    assert words in reason and "after loading, the module may hold only" in reason


@pytest.mark.parametrize(
    ("value", "words"),
    [
        ((x for x in range(3)), "`V` is a generator"),
        (map(float, [1, 2]), "`V` is a map"),
        ([iter([1])], "holds a list_iterator (V[0])"),
        ({"k": np.zeros(2).flat}, "holds a numpy.flatiter (V['k'])"),
        (np.zeros(2, dtype=[("a", float)]), "dtype [('a', '<f8')]"),
        (np.dtype("O"), "is a numpy.dtypes.ObjectDType"),
    ],
    ids=["generator", "map", "iterator", "flat", "structured", "object-dtype"],
)
def test_values_a_missed_route_would_leave_are_refused(value, words):
    # What the compiler's own rules refuse first, refused by the load-time rule too.
    with pytest.raises(CodeRejected) as err:
        admit_module({"V": value}, {})
    assert err.value.stage == "load" and words in err.value.reason, err.value.reason


def test_defaults_closures_and_function_attributes_follow_the_same_rule():
    # exec_module compiles with the loader's rules only (no static check): the runtime
    # rule is a boundary of its own.
    reason = _load_reason(_module("def _count(s, seen=[]):\n    return len(seen)\n"))
    assert "`_count` holds a list (_count's default for seen)" in reason
    reason = _load_reason(_module("def _k(s, *, box={'n': 0}):\n    return s\n"))
    assert "_k's default for box" in reason
    host = _generated(
        "def outer():\n    box = []\n    def f(s):\n        return box\n    return f\n"
    )
    fn = host["outer"]()
    with pytest.raises(CodeRejected, match="f's closed-over box"):
        admit_module({"f": fn}, {})
    plain = _generated("def g(s):\n    return s\n")["g"]
    plain.calls = [0]
    with pytest.raises(CodeRejected, match="g's attribute calls"):
        admit_module({"g": plain}, {})


def test_constant_defaults_stay_accepted():
    code = _module(
        "def _scaled(s, w=(1.0, -2.0), *, eps=1e-8, name='x'):\n"
        "    return float(np.dot(s[:2], w)) / (1.0 + eps)\n",
        "\ndef revise_state(s, k=3):\n    return np.concatenate([s, [_scaled(s)] * k])\n\n"
        "def intrinsic_reward(updated_s):\n    return float(np.tanh(updated_s[-1]))\n",
    )
    static_check(code)
    ns = exec_module(code)
    assert ns["_scaled"](np.ones(2)) == pytest.approx(-1.0)


def test_loader_names_cannot_be_rebound():
    reason = _load_reason("np = [0]\n" + TAIL.replace("np.", "math."))
    assert "rebinds `np`" in reason


def test_a_counter_through_an_exception_is_refused_end_to_end():
    code = _module(
        "_E = ValueError([])\n",
        "\ndef revise_state(s):\n    box = _E.args[0]\n    box.append(1)\n"
        "    return np.concatenate([s, [len(box) > 300]])\n\n"
        "def intrinsic_reward(updated_s):\n    return 0.0\n",
    )
    v = check_code(code, TASK)
    assert not v.accepted and v.stage == "load" and "`_E` is a ValueError" in v.reason


def test_constants_of_the_closed_list_load_read_only():
    code = _module(
        "import math\nfrom numpy import sqrt\nfrom typing import List\n"
        "TABLE = (1.0, 2.0, (3, 'x'), frozenset({1, 2}), None, b'k', 1j)\n"
        "W = np.arange(6.0).reshape(2, 3)\nPARTS = {'thigh': 2, 'leg': [3, 4]}\n"
        "IDX = [0, 1]\nSEEN = {1, 2}\nHALF = np.float32(0.5)\nDT = np.float32\n"
        "F = float\nERR = ValueError\nSQ = lambda x: x * x\nTAU = math.tau\n"
        "MASK = np.array([True, False])\nINTS = np.arange(3, dtype=np.uint8)\n"
        "KIND = np.dtype('float32')\n"
    )
    ns = exec_module(code)
    assert ns["W"].flags.writeable is False and ns["W"].base is None  # owns its data
    assert not ns["MASK"].flags.writeable and not ns["INTS"].flags.writeable
    for name in ("PARTS", "IDX", "SEEN"):
        assert type(ns[name]).__name__.startswith("read_only_")
    with pytest.raises(TypeError, match="read-only"):
        ns["PARTS"]["leg"].append(5)
    assert ns["sqrt"] is np.sqrt and ns["DT"] is np.float32


def test_a_local_array_filled_from_a_constant_table_is_accepted():
    # A false reject: `out[0] = TABLE[1]` was read as making `out` an alias of TABLE.
    code = _module(
        "TABLE = (1.0, 2.0)\nW = np.array([0.5, 0.25])\nPARTS = {'leg': [3, 4]}\n",
        "\ndef revise_state(s):\n    out = np.zeros(3)\n    out[0] = TABLE[1]\n"
        "    out[1] = W[0]\n    out[2] = PARTS['leg'][1]\n    return np.concatenate([s, out])\n\n"
        "def intrinsic_reward(updated_s):\n    return float(np.tanh(updated_s[-3]))\n",
    )
    v = check_code(code, TASK)
    assert v.accepted, v.reason


def test_a_numpy_function_that_warns_is_accepted():
    # A false reject: numpy's warning writes __warningregistry__ into the module.
    code = _module(
        "",
        "\ndef revise_state(s):\n    spread = np.nan_to_num(np.nanmean(s[:0]))\n"
        "    return np.concatenate([s, [spread, np.sum(s)]])\n\n"
        "def intrinsic_reward(updated_s):\n    return float(np.tanh(updated_s[-1]))\n",
    )
    v = check_code(code, TASK)
    assert v.accepted, v.reason


# -- 1b. results that do not depend on the calls before --------------------------------


def _states() -> np.ndarray:
    return source_states(TASK).astype(np.float32).astype(np.float64)


def _first(f, g, states):
    outs = [np.asarray(f(s.copy()), dtype=np.float64) for s in states]
    rewards = [float(g(joint_state(s, o, D))) for s, o in zip(states, outs, strict=True)]
    return [
        ("ok", o.tobytes() + np.float64(r).tobytes()) for o, r in zip(outs, rewards, strict=True)
    ]


def _counting(after: int):
    calls = [0]

    def f(s):
        calls[0] += 1
        return np.concatenate([s, [1.0 if calls[0] > after else 0.0]])

    return f


def test_a_result_that_changes_after_many_calls_is_rejected():
    states = _states()
    f, g = _counting(after=200), (lambda u: float(u[-1]))
    first = _first(f, g, states)  # 64 calls: the count is still below 200
    with pytest.raises(Reject) as err:
        order_pass(f, g, states, first, D, per_call_us=10.0, timeout=5.0)
    assert "how many times or in what order it was called" in err.value.reason
    assert "\n" not in err.value.reason


def test_a_result_that_depends_on_the_previous_state_is_rejected():
    states = _states()
    last = [np.zeros(D)]

    def f(s):
        out = np.concatenate([s, [float(np.sum(s - last[0]) > 0)]])
        last[0] = s.copy()
        return out

    g = lambda u: float(u[-1])  # noqa: E731
    with pytest.raises(Reject, match="in a shuffled order|after .* calls"):
        order_pass(f, g, states, _first(f, g, states), D, per_call_us=10.0, timeout=5.0)


def test_the_second_worker_calls_in_another_order_and_sees_a_counter():
    states = _states()
    f, g = _counting(after=40), (lambda u: float(u[-1]))
    main = _first(f, g, states)
    f2 = _counting(after=40)
    assert pair_outputs(f2, g, states, D) != main
    pure = lambda s: np.concatenate([s, np.cos(s[:2])])  # noqa: E731
    assert pair_outputs(pure, g, states, D) == _first(pure, g, states)


def test_a_pure_pair_passes_the_order_pass_even_when_it_raises_on_some_states():
    states = _states()

    def f(s):
        if s[0] > np.max(states[:, 0]) - 1e-9:
            raise ValueError("the largest tip angle")  # the same way every time
        return np.concatenate([s, [np.sum(s**2)]])

    g = lambda u: float(np.tanh(u[-1]))  # noqa: E731
    keep = states[states[:, 0] < np.max(states[:, 0])]
    order_pass(f, g, keep, _first(f, g, keep), D, per_call_us=10.0, timeout=5.0)


# -- 2. nothing a call leaves runs outside a watched call ---------------------------


GENERATORS = [
    "def _hold():\n    try:\n        yield 1\n    finally:\n        pass\n",
    "def _hold():\n    with np.errstate(all='raise'):\n        yield 1\n",
    "def _hold():\n    yield from [1, 2]\n",
    "_L = lambda: (yield)\n",
]


@pytest.mark.parametrize("prelude", GENERATORS)
def test_generators_are_refused_statically_and_by_the_compiler(prelude):
    code = _module(prelude)
    with pytest.raises(CodeRejected, match="yield"):
        static_check(code)
    with pytest.raises(CodeRejected, match="yield"):
        exec_module(code)


def test_generator_expressions_stay_accepted():
    code = _module(
        "",
        "\ndef revise_state(s):\n    sq = sum(x * x for x in s)\n"
        "    top = max((abs(x) for x in s), default=0.0)\n"
        "    return np.concatenate([s, [sq, top]])\n\n"
        "def intrinsic_reward(updated_s):\n    return float(np.tanh(updated_s[-1]))\n",
    )
    v = check_code(code, TASK)
    assert v.accepted, v.reason


_LEFTOVERS = """
class Raising:
    def __del__(self):
        raise ValueError("raised in a finalizer")
class Looping:
    def __del__(self):
        while True:
            pass
def leave(kind):
    a = kind()
    b = [a]
    b.append(b)
    a.ref = b
"""


def test_a_finalizer_error_is_the_call_s_failure_never_printed(capfd):
    host = _generated(_LEFTOVERS)

    def f(x):
        host["leave"](host["Raising"])
        return x

    caller = FunctionCaller(f, "revise_state", batched=False, out_dim=2, call_limit_s=1.0)
    with pytest.raises(CandidateFunctionError, match="raised in a finalizer"):
        for _ in range(64):
            caller(np.zeros(2))
    gc.collect()
    assert "Exception ignored" not in capfd.readouterr().err


def test_a_looping_finalizer_is_stopped_by_the_per_call_limit():
    host = _generated(_LEFTOVERS)

    def f(x):
        host["leave"](host["Looping"])
        return x

    caller = FunctionCaller(f, "revise_state", batched=False, out_dim=2, call_limit_s=0.2)
    t0 = time.monotonic()
    with pytest.raises(CandidateTimeoutError):
        for _ in range(64):
            caller(np.zeros(2))
    assert time.monotonic() - t0 < 10.0


def test_garbage_without_finalizers_and_foreign_unraisables_pass(capfd):
    def f(x):
        box: list = []
        box.append(box)  # a plain cycle: memory, no code
        return x

    caller = FunctionCaller(f, "revise_state", batched=False, out_dim=2, call_limit_s=1.0)
    for _ in range(64):
        caller(np.zeros(2))
    # An unraisable error that is not the candidate's reaches the previous hook.
    seen = []
    previous = sys.unraisablehook
    from lesr_torchrl import watchdog

    watchdog._GUARD._previous_hook, saved = seen.append, watchdog._GUARD._previous_hook
    try:

        class Foreign:
            def __del__(self):
                raise KeyError("not generated code")

        Foreign()
        assert seen and isinstance(seen[0].exc_value, KeyError)
    finally:
        watchdog._GUARD._previous_hook = saved
        assert sys.unraisablehook is previous


def test_the_checker_finalizes_what_the_calls_left_under_a_timer():
    host = _generated(_LEFTOVERS)
    previous = sys.unraisablehook
    sys.unraisablehook = record_unraisable
    try:
        # (A full collection of this test process's heap takes a while: 2 s each.)
        for kind, stage, words in (
            ("Raising", "validate", "raised ValueError: raised in a finalizer"),
            ("Looping", "timeout", "did not finish within"),
        ):
            _UNRAISABLE.clear()
            gc.collect()
            host["leave"](host[kind])
            with pytest.raises(Reject) as err:
                finish_leftovers(2.0)
            assert err.value.stage == stage and words in err.value.reason
            gc.collect()
        _UNRAISABLE.clear()
        finish_leftovers(2.0)  # nothing left: no rejection
    except PhaseTimeout:  # pragma: no cover - the timer must never escape
        pytest.fail("the timer escaped")
    finally:
        sys.unraisablehook = previous
        _UNRAISABLE.clear()


def test_lesr_train_refuses_a_pair_whose_finalizer_loops_at_once(tmp_path):
    pair = Path(__file__).parent / "pairs" / "finalizer.py"
    t0 = time.monotonic()
    proc = subprocess.run(
        [sys.executable, "-m", "lesr_torchrl.cli", "train", "--task", TASK, "--code", str(pair),
         "--steps", "600", "--out", str(tmp_path / "run"), "--no-progress"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 2 and "yield" in proc.stdout + proc.stderr
    assert "Exception ignored" not in proc.stderr and time.monotonic() - t0 < 60


# -- 3. the states training feeds ---------------------------------------------------


def test_the_checker_validates_on_float32_exact_states_and_joints():
    # A pair that tells the checker's states from training's fails there now: this one
    # raises unless it sees what training hands over, and is accepted.
    code = _module(
        "",
        "\ndef revise_state(s):\n    if not np.all(s == s.astype(np.float32)):\n"
        "        raise ValueError('not a training state')\n"
        "    return np.concatenate([s, [np.sum(s) / 3.0]])\n\n"
        "def intrinsic_reward(updated_s):\n"
        "    if not np.all(updated_s == updated_s.astype(np.float32)):\n"
        "        raise ValueError('not a training joint state')\n"
        "    return float(np.tanh(updated_s[-1]))\n",
    )
    v = check_code(code, TASK)
    assert v.accepted, v.reason


@pytest.mark.parametrize(
    ("then", "stage", "words"),
    [
        ("return np.concatenate([s, [np.inf]])", "validate", "must be finite on real states"),
        ("while True:\n            pass", "timeout", "did not finish"),
    ],
    ids=["inf-features", "loop"],
)
def test_a_pair_that_misbehaves_on_float32_exact_states_is_caught(then, stage, words):
    code = _module(
        "",
        "\ndef revise_state(s):\n    if np.all(s == s.astype(np.float32)):\n"
        f"        {then}\n    return np.concatenate([s, [1.0]])\n\n"
        "def intrinsic_reward(updated_s):\n    return 0.0\n",
    )
    v = check_code(code, TASK, timeout_s=4.0)
    assert not v.accepted and v.stage == stage and words in v.reason, v.reason


def test_joint_state_is_what_the_transform_writes():
    import torch

    from lesr_torchrl.transforms import StateRepresentation

    f, _ = load_pair(
        _module("", "\ndef revise_state(s):\n    return np.concatenate([s, [s[0] / 3.0, 1e-9]])\n"
                "\ndef intrinsic_reward(updated_s):\n    return 0.0\n")
    )  # fmt: skip
    rep = StateRepresentation(f, source_dim=D, n_features=2)
    s32 = _states()[:4].astype(np.float32)
    joint = rep._joint(torch.from_numpy(s32)).numpy().astype(np.float64)
    s = s32.astype(np.float64)
    expected = np.stack([joint_state(row, f(row), D) for row in s])
    assert np.array_equal(joint, expected)


# -- 4. outputs judged after training's cast ----------------------------------------

BAD_OUTPUTS = [
    ("return np.concatenate([s, [1e300]])", None, "inf as float32"),
    ("return np.concatenate([s, [np.float64(3.5e38)]])", None, "inf as float32"),
    (
        "return np.concatenate([s, np.full(1, 10, dtype='g') ** 400])",
        None,
        "finite in its own type",
    ),
    ("return np.concatenate([s, [np.timedelta64(5, 's')]])", None, "timedelta64"),
    ("return np.array([np.datetime64('2020-01-01')] * 9)", None, "datetime64"),
    ("return list(s) + [10 ** 400]", None, "too large for float64"),
    ("return np.array(list(s) + [None])", None, "NoneType"),
    (None, "return np.uint8(0) - np.uint8(1)", "unsigned integer"),
    (None, "return np.uint64(0) - np.uint64(1)", "|r| must be at most"),
    (None, "return np.full(1, 10, dtype='g') ** 400", "finite in its own type"),
]


@pytest.mark.parametrize(("feature", "reward", "words"), BAD_OUTPUTS)
def test_outputs_that_break_under_training_s_cast_are_rejected(feature, reward, words):
    f = feature or "return np.concatenate([s, [1.0]])"
    g = reward or "return 0.0"
    code = f"import numpy as np\n\ndef revise_state(s):\n    {f}\n\ndef intrinsic_reward(u):\n    {g}\n"
    v = check_code(code, TASK)
    assert not v.accepted and words in v.reason, v.reason
    assert "\n" not in v.reason


def test_outputs_of_other_real_dtypes_within_range_are_accepted():
    code = _module(
        "",
        "\ndef revise_state(s):\n    big = np.float64(3.0e38)\n"
        "    return np.concatenate([s.astype(np.float32), [big], np.arange(2, dtype=np.uint8), "
        "[s[0] > 0]])\n\n"
        "def intrinsic_reward(updated_s):\n    return np.uint8(3) - np.uint8(1)\n",
    )
    v = check_code(code, TASK)
    assert v.accepted, v.reason


# -- 5. numpy's C code calls no Python and writes to no stream -------------------


SIDE_CHANNELS = [
    "with np.errstate(all='print'):\n        x = s / 0.0",
    "with np.errstate(divide='log'):\n        x = s / 0.0",
    "with np.errstate(call=len, all='call'):\n        x = s / 0.0",
    "with np.errstate(under='print', divide='ignore'):\n        x = s",
    "x = s.astype('O')",
    "x = np.zeros(3, dtype='object')",
    "x = np.array(s, dtype='|O')",
]


@pytest.mark.parametrize("body", SIDE_CHANNELS)
def test_numpy_callbacks_are_refused_statically(body):
    code = _module(
        "", f"\ndef revise_state(s):\n    {body}\n    return s\n" + TAIL.split("\n\n")[1]
    )
    with pytest.raises(CodeRejected) as err:
        static_check(code)
    assert "np.errstate may only use" in err.value.reason or "object-dtype" in err.value.reason


@pytest.mark.parametrize(
    "name", ["seterr", "seterrcall", "frompyfunc", "object_", "geterrcall", "setbufsize"]
)
def test_numpy_callback_setters_are_not_available(name):
    with pytest.raises(CodeRejected, match=f"np.{name}"):
        static_check(_module("", f"\ndef revise_state(s):\n    x = np.{name}\n    return s\n"))


def test_a_mode_built_at_run_time_is_refused_when_called(capfd):
    code = _module(
        "",
        "\ndef revise_state(s):\n    mode = 'pr' + 'int'\n    with np.errstate(all=mode):\n"
        "        x = s / 0.0\n    return np.concatenate([s, [1.0]])\n\n"
        "def intrinsic_reward(updated_s):\n    return 0.0\n",
    )
    v = check_code(code, TASK)
    assert not v.accepted and "np.errstate(all='print') is not available" in v.reason
    f, _ = load_pair(code)
    with pytest.raises(ValueError, match="ignore', 'warn' and 'raise'"):
        f(np.ones(D))
    assert "FloatingPointError" not in capfd.readouterr().err


def test_computing_error_modes_and_float_dtypes_stay_accepted():
    code = _module(
        "",
        "\ndef revise_state(s):\n    with np.errstate(divide='ignore', invalid='ignore'):\n"
        "        r = np.where(s[1] != 0, s[0] / s[1], 0.0)\n"
        "    try:\n        with np.errstate(all='raise'):\n            q = float(np.log(abs(s[2]) + 1.0))\n"
        "    except FloatingPointError:\n        q = 0.0\n"
        "    w = np.zeros(2, dtype='float32')\n"
        "    return np.concatenate([s, [float(r), q], w.astype('float64')])\n\n"
        "def intrinsic_reward(updated_s):\n    return float(np.tanh(updated_s[-3]))\n",
    )
    v = check_code(code, TASK)
    assert v.accepted, v.reason


def test_numpy_calling_a_generated_function_still_goes_through_the_guard():
    # np.vectorize calls the function from numpy's code: it is still restricted code.
    code = _module(
        "",
        "\ndef _peek(x):\n    return x.tofile\n\ndef _sq(x):\n    return x * x\n\n"
        "def revise_state(s):\n    return np.concatenate([s, np.vectorize(_sq)(s[:2])])\n\n"
        "def intrinsic_reward(updated_s):\n    return float(np.vectorize(_peek)(updated_s[:1]))\n",
    )
    with pytest.raises(CodeRejected, match="tofile"):  # the name is refused outright
        static_check(code)
    ns = exec_module(code)  # and, past the static check, at run time by the guard
    assert ns["revise_state"](np.ones(3)).tolist() == [1.0, 1.0, 1.0, 1.0, 1.0]
    with pytest.raises(AttributeError, match="not available to generated code"):
        ns["intrinsic_reward"](np.ones(3))


# ---------------------------------------------------------- addresses in memory

_BY_ADDRESS = {
    "a set of functions iterated": """
def _a(x):
    return x
def _b(x):
    return x
def revise_state(s):
    first = 1.0 if [f for f in {_a, _b}][0] is _a else 0.0
    return np.concatenate([s, [first]])
def intrinsic_reward(s):
    return 0.0
""",
    "a function's repr": """
def _a(x):
    return x
def revise_state(s):
    v = float(int(repr(_a)[-3:-1], 16) % 7)
    return np.concatenate([s, [v]])
def intrinsic_reward(s):
    return 0.0
""",
}


@pytest.mark.parametrize("name", sorted(_BY_ADDRESS))
def test_results_that_depend_on_addresses_are_refused(name):
    # The second worker runs the pair in several memory layouts; a training process
    # lays its objects out otherwise again.
    for _ in range(3):  # every time, not by luck of the layout
        verdict = check_code("import numpy as np\n" + _BY_ADDRESS[name], TASK)
        assert not verdict.accepted and verdict.stage == "validate", name
        assert "where its objects lie in memory" in verdict.reason


def test_a_dict_of_functions_and_a_set_of_numbers_stay_accepted():
    code = """import numpy as np
def _a(x):
    return x
def _b(x):
    return -x
def revise_state(s):
    order = sorted({3, 1, 2})
    fns = {"a": _a, "b": _b}
    first = [name for name in fns][0]
    v = float(order[0]) + (1.0 if first == "a" else 0.0) + float(fns["b"](s[0]))
    return np.concatenate([s, [v]])
def intrinsic_reward(s):
    return float(s[0]) * 0.01
"""
    verdict = check_code(code, TASK)
    assert verdict.accepted, verdict.reason

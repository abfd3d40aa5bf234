"""The checker cannot be crashed or stalled by its input: deep expressions, long alias
chains, huge module-level values and its own failures all end in a verdict."""

from __future__ import annotations

import logging
import time
from pathlib import Path

import pytest

from lesr_torchrl.codegen import CodeRejected, check_answer, check_code, static_check
from lesr_torchrl.codegen import check as check_module
from lesr_torchrl.codegen._bounds import MAX_NESTING, nesting_depth, parse_bounded
from lesr_torchrl.codegen._stages import CheckerUnavailable, run_stage
from lesr_torchrl.codegen.extract import MAX_BLOCKS, MAX_DEFINITIONS, extract_code_lines
from lesr_torchrl.codegen.frozen import MAX_REFERENCES as MAX_FROZEN_REFERENCES
from lesr_torchrl.codegen.sandbox import exec_module

__all__: list[str] = []

ROOT = Path(__file__).resolve().parents[1]
TASK = "Swimmer-v5"
PAIR = (
    "import numpy as np\n"
    "def revise_state(s):\n    return np.concatenate([s, [s[0] ** 2]])\n"
    "def intrinsic_reward(updated_s):\n    return float(np.tanh(updated_s[-1]))\n"
)


def _fenced(code: str) -> str:
    return f"Here:\n```python\n{code}```\n"


DEEP = {
    "unary minus x5000": "X = " + "-" * 5000 + "1\n",
    "attribute chain x1500": "def f(a):\n    return a" + ".b" * 1500 + "\n",
    "1200-term sum in a module-level if": "if " + "+".join(["1"] * 1200) + ":\n    pass\n",
    "3000-term sum in a function": "def f(a):\n    return " + "+".join(["a"] * 3000) + "\n",
    "nested lists x300": "X = " + "[" * 300 + "]" * 300 + "\n",
    "nested calls x500": "def f(a):\n    return " + "abs(" * 500 + "a" + ")" * 500 + "\n",
    "nested subscripts x400": "def f(a):\n    return a" + "[0]" * 400 + "\n",
    "nested lambdas x150": "F = " + "lambda: " * 150 + "0\n",
    "nested ifs x120": "".join("    " * i + "if x:\n" for i in range(120))
    + "    " * 120
    + "pass\n",
    "huge int literal": "X = " + "9" * 6000 + "\n",
}


@pytest.mark.parametrize("name", list(DEEP))
def test_deep_or_huge_input_is_a_rejection_not_a_crash(name):
    code = DEEP[name] + PAIR
    with pytest.raises(CodeRejected) as err:
        static_check(code)
    assert err.value.stage == "static"
    assert any(
        word in err.value.reason
        for word in ("nested", "SyntaxError", "cannot be parsed", "module-level")
    ), err.value.reason
    v = check_answer(_fenced(code), TASK, timeout_s=5.0)
    assert not v.accepted and v.stage in ("static", "extract"), v.reason
    # Bare code goes through the line scanner, which may drop a line it takes for prose
    # (a module-level `if`); either way a verdict, and nothing deep accepted.
    v = check_answer(code, TASK, timeout_s=5.0)
    assert not v.accepted or DEEP[name].splitlines()[0] not in v.code


def test_near_misses_flat_however_long_accepted():
    # Parentheses and a chained comparison add no nesting; neither does a long list.
    code = (
        "X = " + "(" * 150 + "1.0" + ")" * 150 + "\n"
        "L = [" + ", ".join(["0.5"] * 3000) + "]\n"
        "def cmp(a):\n    return " + " < ".join(["a"] * 500) + "\n"
    ) + PAIR
    static_check(code)


def test_depth_limit_reason_names_the_line_and_says_what_to_do():
    code = PAIR + "X = 1\nY = " + "+".join(["1"] * 400) + "\n"
    with pytest.raises(CodeRejected) as err:
        static_check(code)
    assert err.value.reason.startswith("line 7: the code is nested more than 100 levels deep")
    assert "np.sum" in err.value.reason


def test_nesting_depth_is_iterative_and_stops_at_the_limit():
    import ast

    tree = ast.parse("x = " + "-" * 900 + "1")  # parses; a recursive walk would not
    depth, node = nesting_depth(tree, limit=50)
    assert depth == 51 and node.lineno == 1
    assert nesting_depth(ast.parse("x = 1"))[0] == 4


def test_near_misses_long_but_flat_code_accepted():
    # A 60-term sum, 40 nested calls, a 60-deep attribute-free expression: under the limit.
    body = "    t = " + " + ".join(f"s[{i % 8}]" for i in range(60)) + "\n"
    body += "    u = " + "abs(" * 40 + "t" + ")" * 40 + "\n"
    code = (
        "import numpy as np\n"
        f"def revise_state(s):\n{body}    return np.concatenate([s, [np.tanh(u)]])\n"
        "def intrinsic_reward(updated_s):\n    return float(updated_s[-1])\n"
    )
    v = check_code(code, TASK)
    assert v.accepted, v.reason


def _real_answers() -> list[str]:
    from lesr_torchrl.llm.base import Request
    from lesr_torchrl.llm.offline import OfflineProposer

    texts = [p.read_text() for p in (ROOT / "examples").glob("*_pair.py")]
    texts += [p.read_text() for p in (ROOT / "tests" / "corpus").glob("good_*.md")]
    llm = OfflineProposer(seed=0)
    for task in (
        "Swimmer-v5",
        "Hopper-v5",
        "Ant-v5",
        "FetchPush",
        "AntMaze-Medium",
        "AdroitHandDoor",
    ):
        for sample in range(3):
            req = Request(
                messages=({"role": "user", "content": "..."},),
                meta={"task_id": task, "iteration": 0, "sample": sample},
            )
            texts.append(llm.complete(req).text)
    return texts


def test_real_answers_stay_far_below_the_depth_limit():
    deepest = 0
    for text in _real_answers():
        code, _ = extract_code_lines(text)
        deepest = max(deepest, nesting_depth(parse_bounded(code))[0])
    assert 5 < deepest <= MAX_NESTING // 3, deepest


# -- stalls ------------------------------------------------------------------------


def _alias_chain(n: int, mutate: bool) -> str:
    lines = [f"    a{i} = a{i - 1}" for i in range(n, 1, -1)]  # reverse order: worst case
    lines.append("    a1 = _H")
    if mutate:
        lines.append(f"    a{n}.append(1.0)")
    return (
        "import numpy as np\n_H = [0.0]\ndef revise_state(s):\n"
        + "\n".join(lines)
        + "\n    return np.concatenate([s, [s[0]]])\n"
        "def intrinsic_reward(updated_s):\n    return float(np.tanh(updated_s[-1]))\n"
    )


def test_a_long_alias_chain_is_checked_in_linear_time():
    start = time.perf_counter()
    with pytest.raises(CodeRejected) as err:
        static_check(_alias_chain(3000, mutate=True))
    assert time.perf_counter() - start < 10.0  # was about 90 s
    assert "modifies the module-level variable `_H`" in err.value.reason
    static_check(_alias_chain(300, mutate=False))  # near miss: aliases that only read


def test_the_static_stage_has_a_time_limit(monkeypatch):
    import lesr_torchrl.codegen.static as static

    monkeypatch.setattr(static, "static_check", lambda code, line_map=None: time.sleep(5))
    start = time.perf_counter()
    v = check_code(PAIR, TASK, timeout_s=0.5)
    assert time.perf_counter() - start < 3.0
    assert not v.accepted and v.stage == "timeout"
    assert "static check did not finish within 0.5 s" in v.reason


@pytest.mark.parametrize(
    ("answer", "words"),
    [
        ("".join(f"```python\nx{i} = {i}\n```\n" for i in range(MAX_BLOCKS + 1)), "code blocks"),
        (
            _fenced("".join(f"x{i} = {i}\n" for i in range(MAX_DEFINITIONS + 1)) + PAIR),
            "module-level statements",
        ),
    ],
)
def test_answers_with_too_many_blocks_or_definitions_refused_quickly(answer, words):
    start = time.perf_counter()
    v = check_answer(answer, TASK)
    assert time.perf_counter() - start < 5.0
    assert not v.accepted and v.stage == "extract" and words in v.reason


def test_near_miss_many_helpers_across_blocks_accepted():
    helpers = "".join(f"```python\nK{i} = {i / 100}\n```\n" for i in range(60))
    code = PAIR.replace("s[0] ** 2", "s[0] ** 2 + K59")
    v = check_answer(helpers + _fenced(code), TASK)
    assert v.accepted, v.reason


# -- the freeze ----------------------------------------------------------------------


def test_a_tiny_nested_repetition_cannot_make_the_freeze_copy_billions():
    code = "X = [[[0] * 1000] * 1000] * 1000\n" + PAIR
    start = time.perf_counter()
    ns = exec_module(code)  # shared inner lists are frozen once
    assert time.perf_counter() - start < 5.0
    assert len(ns["X"]) == 1000 and ns["X"][0] is ns["X"][1]
    with pytest.raises(TypeError):
        ns["X"][0][0].append(1)


def test_the_freeze_refuses_past_its_reference_budget():
    # Distinct lists: no sharing to exploit, more references than the budget.
    rows = ", ".join(f"[{i}] * 4000" for i in range(MAX_FROZEN_REFERENCES // 4000 + 2))
    code = f"X = [{rows}]\n" + PAIR
    with pytest.raises(CodeRejected, match="references"):
        exec_module(code)
    v = check_code(code, TASK)
    assert not v.accepted and v.stage == "load" and "references" in v.reason


def test_near_miss_a_modest_constant_table_accepted():
    code = "W = [[0.5] * 8] * 8 + [[0.25] * 8]\n" + PAIR.replace("s[0] ** 2", "s[0] ** 2 + W[0][0]")
    v = check_code(code, TASK)
    assert v.accepted, v.reason


# -- the checker's own failures: a rejection naming the stage, logged -----------------


def _boom(*args, **kwargs):
    raise KeyError("internal \x1b[2J")


@pytest.mark.parametrize(
    ("stage", "target"),
    [
        ("extract", "lesr_torchrl.codegen.extract.extract_code_lines"),
        ("static", "lesr_torchrl.codegen.static.static_check"),
        ("validate", "lesr_torchrl.codegen.check._run_workers"),
    ],
)
def test_an_internal_failure_of_each_stage_is_a_rejection(monkeypatch, caplog, stage, target):
    monkeypatch.setattr(target, _boom)
    with caplog.at_level(logging.ERROR, logger="lesr_torchrl.codegen"):
        v = check_answer(_fenced(PAIR), TASK)
    assert not v.accepted and v.stage == stage
    assert v.reason.startswith(f"the code checker failed in its {stage} stage")
    assert "KeyError" in v.reason and "\x1b" not in v.reason
    assert any(stage in r.getMessage() and r.exc_info for r in caplog.records)


def test_an_unavailable_checker_is_still_an_error_not_a_verdict(monkeypatch):
    def unavailable(*args, **kwargs):
        raise CheckerUnavailable("the worker failed to start")

    monkeypatch.setattr(check_module, "_run_workers", unavailable)
    with pytest.raises(RuntimeError, match="failed to start"):
        check_code(PAIR, TASK)


def test_run_stage_passes_rejections_and_interrupts_through():
    def reject():
        raise CodeRejected("no", "static")

    with pytest.raises(CodeRejected, match="no"):
        run_stage("static", 1.0, reject)

    def interrupt():
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_stage("static", 1.0, interrupt)


# -- a refusal no try/except can hide (found by the fuzzer) --------------------------


@pytest.mark.parametrize("attr", ["tofile", "dump", "ctypes", "data", "base", "setflags"])
def test_an_attribute_no_object_grants_is_refused_statically(attr):
    body = f"    try:\n        s.{attr}\n    except Exception:\n        pass\n    return s\n"
    code = PAIR.replace("def revise_state(s):\n", "def revise_state(s):\n" + body, 1)
    with pytest.raises(CodeRejected) as err:
        static_check(code)
    assert f"attribute `{attr}` is not available on any object" in err.value.reason


def test_near_miss_granted_attributes_inside_try_accepted():
    body = "    try:\n        n = s.shape[0] + s.ndim\n    except Exception:\n        n = 0\n"
    code = PAIR.replace("def revise_state(s):\n", "def revise_state(s):\n" + body, 1)
    v = check_code(code, TASK)
    assert v.accepted, v.reason

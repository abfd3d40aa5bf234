"""Classes of answers the checker used to misjudge: each class, its near misses accepted."""

from __future__ import annotations

import argparse
import time

import numpy as np
import pytest

from lesr_torchrl.codegen import CodeRejected, check_answer, check_code, extract_code, static_check
from lesr_torchrl.codegen.convert import as_reward, as_vector
from lesr_torchrl.codegen.extract import MAX_ANSWER_CHARS, extract_code_lines
from lesr_torchrl.codegen.sandbox import exec_module, load_pair

__all__: list[str] = []

TASK = "Swimmer-v5"  # d = 8
REWARD = "def intrinsic_reward(updated_s):\n    return float(np.tanh(updated_s[-1]))\n"


def _module(body: str, prelude: str = "", reward: str = REWARD) -> str:
    return f"import numpy as np\n{prelude}\ndef revise_state(s):\n{body}\n{reward}"


def _indent(text: str) -> str:
    return "\n".join("    " + line for line in text.strip("\n").splitlines())


def _check(body: str, prelude: str = "", reward: str = REWARD, **kw):
    return check_code(_module(_indent(body), prelude, reward), TASK, **kw)


def _static_reason(code: str) -> str:
    with pytest.raises(CodeRejected) as err:
        static_check(code)
    return err.value.reason


# -- 1. module state mutated by any route ------------------------------------------

MUTATIONS = [
    # (prelude, body): each changes module state by a route the old rule missed
    ("_H = []", "h = _H\nh.append(float(s[0]))\nreturn np.concatenate([s, [len(h)]])"),
    ("_H = []", "h = _H\nh += [1.0]\nreturn np.concatenate([s, [len(h)]])"),
    ("_H = [[]]", "inner = _H[0]\ninner.append(1.0)\nreturn np.concatenate([s, [len(inner)]])"),
    ("_D = {}", "d = _D\nd.update(n=d.get('n', 0) + 1)\nreturn np.concatenate([s, [d['n']]])"),
    ("_D = {'n': 0}", "d = _D\nd['n'] += 1\nreturn np.concatenate([s, [d['n']]])"),
    ("_B = np.zeros(1)", "np.add(_B, 1.0, _B)\nreturn np.concatenate([s, _B])"),
    ("_B = np.zeros(1)", "b = _B\nnp.add(b, 1.0, out=b)\nreturn np.concatenate([s, b])"),
    ("_B = np.zeros(2)", "v = _B[:1]\nv += 1.0\nreturn np.concatenate([s, v])"),
    ("_S = set()", "seen = _S\nseen.add(float(s[0]))\nreturn np.concatenate([s, [len(seen)]])"),
    ("_T = ([],)", "_T[0].append(1.0)\nreturn np.concatenate([s, [len(_T[0])]])"),
]


@pytest.mark.parametrize(("prelude", "body"), MUTATIONS)
def test_module_state_mutation_rejected_by_any_route(prelude, body):
    v = _check(body, prelude)
    assert not v.accepted and v.stage in ("static", "validate"), v.reason
    assert "state" in v.reason or "read-only" in v.reason, v.reason


@pytest.mark.parametrize(
    "source",
    [
        "h = _H\nh.append(1)",  # an alias
        "for row in _M:\n    row.append(1)",  # a loop variable over a module list
        "np.add(s, 1.0, _B)",  # a positional out
        "np.multiply(s, 2.0, out=(_B,))",  # a tuple out
    ],
)
def test_static_rule_names_the_line_of_alias_writes(source):
    prelude = "_H = []\n_M = [[0.0]]\n_B = np.zeros(8)\n"
    reason = _static_reason(_module(_indent(source + "\nreturn s"), prelude))
    assert reason.startswith("line ") and "module-level variable" in reason


def test_module_level_values_are_read_only_after_load():
    ns = exec_module("import numpy as np\n_L = [1, [2]]\n_D = {'a': [1]}\n_A = np.ones(2)\n")
    with pytest.raises(TypeError, match="read-only"):
        ns["_L"].append(3)
    with pytest.raises(TypeError, match="read-only"):
        ns["_L"][1].append(3)
    with pytest.raises(TypeError, match="read-only"):
        ns["_D"]["a"].extend([2])
    with pytest.raises(ValueError, match="read-only"):
        ns["_A"][0] = 5.0
    # Reading stays ordinary: isinstance, +, copies that are writable.
    assert isinstance(ns["_L"], list) and ns["_L"] + [3] == [1, [2], 3]
    copy = list(ns["_L"])
    copy.append(4)
    assert len(copy) == 3 and ns["_A"].copy().flags.writeable


NEAR_MISS_STATE = [
    # reading module constants, local copies, local lists: no state kept
    ("_W = np.arange(8.0)", "w = _W.copy()\nw *= 2.0\nreturn np.concatenate([s, [w @ s]])"),
    ("_IDX = [0, 1, 2]", "h = list(_IDX)\nh.append(3)\nreturn np.concatenate([s, s[h]])"),
    ("_SCALE = 2.0", "x = _SCALE\nx *= float(s[0])\nreturn np.concatenate([s, [x]])"),
    (
        "_D = {'a': 1.0}",
        "d = dict(_D)\nd['b'] = 2.0\nreturn np.concatenate([s, [d['a'] + d['b']]])",
    ),
    ("_W = np.ones(8)", "return np.concatenate([s, [float(np.dot(_W, s))], _W[:2] * s[:2]])"),
]


@pytest.mark.parametrize(("prelude", "body"), NEAR_MISS_STATE)
def test_reading_module_constants_still_accepted(prelude, body):
    v = _check(body, prelude)
    assert v.accepted, v.reason


# -- 2. uninitialised memory ----------------------------------------------------------

UNINIT = [
    "x = np.pad(s[:2], 1, mode='empty')\nreturn np.concatenate([s, x])",
    "m = 'empty'\nx = np.pad(s[:2], 1, m)\nreturn np.concatenate([s, x])",
    "x = np.add(s, 1.0, where=s > 0)\nreturn np.concatenate([s, x])",
    "f = np.sqrt\nx = f(s, where=s > 0)\nreturn np.concatenate([s, x])",
    "kw = {'where': s > 0}\nx = np.exp(s, **kw)\nreturn np.concatenate([s, x])",
    "x = s.clip(-1.0, 1.0, where=s > 0)\nreturn np.concatenate([s, x])",
]


@pytest.mark.parametrize("body", UNINIT)
def test_uninitialised_memory_rejected(body):
    v = _check(body)
    assert not v.accepted, v.reason
    assert "uninitialised" in v.reason, v.reason


def test_uninitialised_static_rule_names_the_line():
    for body in UNINIT[0], UNINIT[2], UNINIT[5]:
        reason = _static_reason(_module(_indent(body)))
        assert reason.startswith("line 4 (") and "uninitialised" in reason


@pytest.mark.parametrize(
    "body",
    [
        "x = np.pad(s[:2], 1, mode='constant')\nreturn np.concatenate([s, x])",
        "x = np.add(s, 1.0, out=np.zeros_like(s), where=s > 0)\nreturn np.concatenate([s, x])",
        "x = np.where(s > 0, np.sqrt(np.abs(s)), 0.0)\nreturn np.concatenate([s, x])",
        "x = np.empty(3)\nx[:] = s[:3]\nreturn np.concatenate([s, x])",  # written first
        "return np.concatenate([s, [np.sum(s, where=s > 0)]])",  # a reduction initialises
    ],
)
def test_initialised_memory_still_accepted(body):
    v = _check(body)
    assert v.accepted, v.reason


# -- 3. string directives of np.r_ / np.c_ -----------------------------------------


@pytest.mark.parametrize(
    "body",
    [
        "x = np.r_['0,2', s, s]\nreturn s",
        "x = np.r_['r', s]\nreturn s",
        "x = np.c_['-1', s, s]\nreturn s",
        "d = 'r'\nx = np.r_[d, s]\nreturn s",  # not a literal: refused when it runs
    ],
)
def test_string_directives_of_r_c_rejected(body):
    v = _check(body)
    assert not v.accepted and "string directive" in v.reason, v.reason


def test_numeric_r_c_still_accepted():
    v = _check("return np.r_[s, np.c_[s[:2], s[2:4]].ravel(), 1.0:3.0]")
    assert v.accepted and v.checked.n_features == 6, v.reason


# -- 4. time limit on the slowest state, max_call_s ---------------------------------

SLOW_SOME = """
if s[0] > np.median(s):
    acc = 0.0
    for k in range(60000):
        acc += k * 1e-9
    return np.concatenate([s, [acc]])
return np.concatenate([s, [0.0]])
"""


def test_slow_on_some_states_rejected():
    v = _check(SLOW_SOME)
    assert not v.accepted and v.stage == "validate", v.reason
    assert "the slowest of" in v.reason and "ms per call" in v.reason


def test_max_call_s_recorded_and_bounds_every_call():
    v = _check("return np.concatenate([s, np.cos(s[:2])])")
    assert v.accepted, v.reason
    c = v.checked
    assert 0 < c.revise_state_us / 1e6 <= c.max_call_s < 2e-3 * 10
    assert c.max_call_s >= c.intrinsic_reward_us / 1e6


# -- 5. a hang on an edge state ------------------------------------------------------

HANG_ON_ZERO = """
x = abs(float(s[0]))
while x < 1e-300:
    x = x * 1.0
return np.concatenate([s, [x]])
"""

HANG_ON_LARGE = """
x = abs(float(s[0]))
n = 0.0
while x > 5.0:  # real Swimmer angles are small; the large edge state is >= 10
    n = n + 1.0
return np.concatenate([s, [n]])
"""


@pytest.mark.parametrize("body", [HANG_ON_ZERO, HANG_ON_LARGE])
def test_hang_on_edge_state_rejected(body):
    v = _check(body, timeout_s=6.0)
    assert not v.accepted and v.stage == "timeout", v.reason
    assert "state" in v.reason


def test_odd_edge_results_stay_warnings():
    v = _check("return np.concatenate([s, [s[0] / np.linalg.norm(s)]])")
    assert v.accepted and any("all-zeros" in w for w in v.warnings), v.warnings


# -- 6. silent casts --------------------------------------------------------------


@pytest.mark.parametrize(
    "out",
    [np.array(["1.0", "2.0"]), ["1.0"], [1.0, 2j], np.array([1.0 + 0j]), [1.0, None], "3"],
)
def test_non_real_outputs_rejected_before_casting(out):
    with pytest.raises(ValueError):
        as_vector(out)
    with pytest.raises(ValueError):
        as_reward(out[-1:] if not isinstance(out, str) else out)


@pytest.mark.parametrize("out", [[1, 2.5], np.array([True, False]), np.float32([1.5]), [2**70]])
def test_real_outputs_accepted(out):
    assert as_vector(out).dtype == np.float64


@pytest.mark.parametrize(
    ("body", "reward", "word"),
    [
        ("return np.concatenate([s.astype(str), ['1.0']])", REWARD, "strings"),
        ("return np.concatenate([s, [complex(s[0], 0.0)]])", REWARD, "complex"),
        (
            "return np.concatenate([s, [1.0]])",
            "def intrinsic_reward(updated_s):\n    return np.sqrt(complex(-1.0, 0.0))\n",
            "complex",
        ),
        (
            "return np.concatenate([s, [1.0]])",
            "def intrinsic_reward(updated_s):\n    return [str(updated_s[0])]\n",
            "strings",
        ),
    ],
)
def test_silent_casts_rejected_end_to_end(body, reward, word):
    v = _check(body, reward=reward)
    assert not v.accepted and word in v.reason, v.reason


# -- 7. hash-seed-dependent set order ---------------------------------------------

SET_ORDER = [
    # a loop over a set of strings (reversed on the repeat pass)
    (
        "_NAMES = {'a', 'b', 'c', 'd'}",
        "w = {'a': 1.0, 'b': 2.0, 'c': 3.0, 'd': 4.0}\n"
        "feats = [w[k] * s[0] for k in _NAMES]\nreturn np.concatenate([s, feats])",
    ),
    # list(...) of a set: only the second hash seed sees it
    (
        "",
        "names = list({'x', 'y', 'z', 'w', 'v'})\n"
        "return np.concatenate([s, [float(ord(names[0]))]])",
    ),
    (
        "",
        "first = next(iter({'alpha', 'beta', 'gamma', 'delta'}))\n"
        "return np.concatenate([s, [float(len(first))]])",
    ),
]


@pytest.mark.parametrize(("prelude", "body"), SET_ORDER)
def test_set_order_dependence_rejected(prelude, body):
    v = _check(body, prelude)
    assert not v.accepted and v.stage == "validate", v.reason
    assert "hash seed" in v.reason and "sorted(" in v.reason, v.reason


@pytest.mark.parametrize(
    ("prelude", "body"),
    [
        ("_NAMES = {'a', 'b', 'c'}", "n = sorted(_NAMES)\nreturn np.concatenate([s, [len(n)]])"),
        ("_IDX = {0, 3, 5}", "return np.concatenate([s, [s[i] for i in _IDX]])"),  # ints
        ("", "k = {'a', 'b'}\nreturn np.concatenate([s, [float('a' in k), len(k)]])"),
    ],
)
def test_order_free_set_use_still_accepted(prelude, body):
    v = _check(body, prelude)
    assert v.accepted, v.reason


# -- 8. __all__ ----------------------------------------------------------------------


@pytest.mark.parametrize(
    "line",
    [
        "__all__ = ['revise_state', 'intrinsic_reward']",
        "__all__ = ('revise_state', 'intrinsic_reward')",
        "__all__: list[str] = ['revise_state']",
    ],
)
def test_dunder_all_accepted(line):
    v = _check("return np.concatenate([s, [s[0] ** 2]])", line)
    assert v.accepted, v.reason


@pytest.mark.parametrize(
    "line", ["__all__ = [revise_state]", "__name__ = 'x'", "__all__ = ['a'] + ['b']"]
)
def test_other_dunders_still_rejected(line):
    v = _check("return np.concatenate([s, [1.0]])", line)
    assert not v.accepted and v.stage == "static", v.reason


# -- 9 and 13: lesr check ---------------------------------------------------------


def _lesr_check(tmp_path, capsys, content: bytes) -> tuple[int, str, str]:
    from lesr_torchrl.commands.check import run

    path = tmp_path / "answer.md"
    path.write_bytes(content)
    args = argparse.Namespace(
        task=TASK, file=str(path), json=False, timeout=None, memory_mb=None, states=16, seed=0
    )
    rc = run(args)
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_lesr_check_non_utf8_file_is_one_line(tmp_path, capsys):
    rc, out, err = _lesr_check(tmp_path, capsys, b"def revise_state(s):\n    return s\xff\xfe\n")
    assert rc == 2 and "not UTF-8" in err and "line 2" in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err + out


@pytest.mark.parametrize(
    ("snippet", "literal"),
    [
        ("x = s[0]\n    raise ValueError('[/bold] [red]x')", "[/bold] [red]x"),
        ("raise KeyError('[/]')", "[/]"),
    ],
)
def test_lesr_check_prints_reason_text_literally(tmp_path, capsys, snippet, literal):
    code = _module(f"    {snippet}\n    return s")
    rc, out, _ = _lesr_check(tmp_path, capsys, code.encode())
    assert rc == 1 and literal in out


def test_lesr_check_prints_warning_text_literally(tmp_path, capsys):
    body = "    if not s.any():\n        raise ValueError('[/bold]zero')\n"
    code = _module(body + "    return np.concatenate([s, [1.0]])")
    rc, out, _ = _lesr_check(tmp_path, capsys, code.encode())
    assert rc == 0 and "[/bold]zero" in out


# -- 10. NUL byte ------------------------------------------------------------------


@pytest.mark.parametrize(("text", "line", "column"), [("x = 1\x00\n", 2, 6), ("\x00", 1, 1)])
def test_nul_byte_reported_with_line_and_column(text, line, column):
    code = "import numpy as np\n" + text if line == 2 else text
    with pytest.raises(CodeRejected) as err:
        static_check(code)
    assert err.value.lineno == line
    assert f"line {line}, column {column}" in err.value.reason and "NUL" in err.value.reason


def test_nul_byte_in_answer_names_the_answer_line():
    answer = "Here it is:\n\n```python\nimport numpy as np\ndef revise_state(s):\x00\n```\n"
    v = check_answer(answer, TASK)
    assert not v.accepted and "line 5, column" in v.reason, v.reason


# -- 11. extraction time and size ---------------------------------------------------


@pytest.mark.parametrize(
    "answer",
    [
        "```python\n" * 6000,
        "```\n~~~\n" * 4000,
        "````` x\n" * 7000,
        ("```python\n" + "a, " * 40 + "\n") * 400,
        "x = (\n" * 10000,
        "``` a\n" + "```python\nx\n" * 5000,
    ],
)
def test_extraction_is_fast_on_adversarial_answers(answer):
    assert len(answer) <= 70_000
    t0 = time.perf_counter()
    try:
        extract_code(answer)
    except CodeRejected:
        pass
    assert time.perf_counter() - t0 < 1.0


def test_huge_answer_rejected_quickly_by_size():
    answer = "```python\n" + "x = 1\n" * (1 << 20 // 6) + "x" * (1 << 20)
    t0 = time.perf_counter()
    v = check_answer(answer, TASK)
    assert time.perf_counter() - t0 < 0.5
    assert not v.accepted and v.stage == "extract"
    assert f"limit {MAX_ANSWER_CHARS}" in v.reason


def test_fences_of_other_lengths_and_languages():
    pair = _module("    return np.concatenate([s, [1.0]])")
    # A longer fence closes a shorter one; a shorter fence inside is content.
    answer = f"````python\n{pair}`````\nthen\n```bash\nls\n```\n~~~\n```\n"
    assert extract_code(answer) == extract_code(f"```python\n{pair}```\n")


# -- 12. line numbers of the user's file ----------------------------------------------


def test_reasons_name_lines_of_the_answer():
    answer = (
        "I reason first.\nThen:\n\n```python\nimport numpy as np\n\n"
        "def revise_state(s):\n    import os\n    return s\n"
        "def intrinsic_reward(updated_s):\n    return 0.0\n```\n"
    )
    code, line_map = extract_code_lines(answer)
    assert answer.splitlines()[line_map[code.splitlines().index("    import os")] - 1] == (
        "    import os"
    )
    v = check_answer(answer, TASK)
    assert v.reason.startswith("line 8 (`import os`)"), v.reason


def test_runtime_error_names_the_answer_line():
    answer = (
        "Prose\n\n```python\nimport numpy as np\ndef revise_state(s):\n"
        "    return np.concatenate([s, [s[99]]])\n"
        "def intrinsic_reward(updated_s):\n    return 0.0\n```\n"
    )
    v = check_answer(answer, TASK)
    assert "at line 6 (" in v.reason, v.reason


def test_merged_blocks_keep_their_answer_lines():
    answer = (
        "Helper:\n```python\ndef helper(s):\n    return s[0]\n```\n"
        "Main:\n```python\nimport numpy as np\ndef revise_state(s):\n"
        "    return np.concatenate([s, [helper(s)]])\n"
        "def intrinsic_reward(updated_s):\n    return float(updated_s[-1]) + open\n```\n"
    )
    v = check_answer(answer, TASK)
    assert v.reason.startswith("line 12 ("), v.reason


@pytest.mark.parametrize("fenced", [False, True])
def test_unclosed_parenthesis_is_the_syntax_error(fenced):
    code = (
        "import numpy as np\n\nSCALE = (1.0,\n\n"
        "def revise_state(s):\n    return np.concatenate([s, [SCALE]])\n\n"
        "def intrinsic_reward(updated_s):\n    return 0.0\n"
    )
    answer = f"Answer:\n```python\n{code}```\n" if fenced else code
    v = check_answer(answer, TASK)
    assert not v.accepted and "SyntaxError at line" in v.reason, v.reason
    shown = int(v.reason.split("SyntaxError at line ")[1].split()[0].rstrip(":,"))
    assert shown == (5 if fenced else 3)


def test_load_pair_sees_the_same_read_only_module():
    f, _ = load_pair(_module("    return np.concatenate([s, _W])", "_W = np.ones(2)"))
    assert f(np.zeros(8)).tolist()[-2:] == [1.0, 1.0]

"""Unit tests of the code checker: extraction, static check, restricted namespace,
loading, validation values and the ``lesr check`` command."""

from __future__ import annotations

import json
import statistics
import time

import numpy as np
import pytest

from lesr_torchrl.codegen import (
    CheckedCode,
    CodeRejected,
    check_answer,
    check_code,
    extract_code,
    load_pair,
    source_states,
    static_check,
)
from lesr_torchrl.codegen.proxies import NUMPY_PROXY
from lesr_torchrl.codegen.sandbox import _guarded_getattr, exec_module
from lesr_torchrl.tasks import get_task

__all__: list[str] = []

PAIR = """import numpy as np

def revise_state(s):
    return np.concatenate([s, [s[3] ** 2, np.cos(s[0]), s[1] - s[2]]])

def intrinsic_reward(updated_s):
    return float(0.1 * updated_s[8])
"""


# -- extraction ---------------------------------------------------------------


def test_extract_single_fenced_block_verbatim():
    answer = f"Some analysis first.\n\n```python\n{PAIR}```\nThat should work."
    assert extract_code(answer) == PAIR


def test_extract_tilde_fence_and_py_tag_and_ignores_shell_blocks():
    answer = f"Install:\n```bash\npip install numpy\n```\n~~~py\n{PAIR}~~~\n"
    assert extract_code(answer) == PAIR


def test_extract_pulls_helpers_from_other_blocks_and_drops_usage():
    answer = (
        "Helper:\n```python\nSCALE = 3.0\n\ndef speed(s):\n    return SCALE * s[3]\n```\n"
        "Main:\n```python\nimport numpy as np\n\ndef revise_state(s):\n"
        "    return np.concatenate([s, [speed(s)]])\n\ndef intrinsic_reward(updated_s):\n"
        "    return float(updated_s[-1])\n```\n"
        "Usage:\n```python\nprint(revise_state(np.zeros(8)))\n```\n"
    )
    code = extract_code(answer)
    assert "print(" not in code and "SCALE = 3.0" in code
    f, g = load_pair(code)
    s = np.arange(8.0)
    assert f(s)[-1] == 9.0 and g(f(s)) == 9.0


def test_extract_merges_one_function_per_block():
    answer = (
        "```python\nimport numpy as np\ndef revise_state(s):\n    return np.append(s, 1.0)\n```\n"
        "and\n```python\ndef intrinsic_reward(updated_s):\n    return 2.0\n```\n"
    )
    f, g = load_pair(extract_code(answer))
    assert f(np.zeros(3)).tolist() == [0.0, 0.0, 0.0, 1.0] and g(np.zeros(4)) == 2.0


def test_extract_without_fences_keeps_only_code():
    answer = "Here you go:\n\n" + PAIR + "\nThis adds three features.\n"
    code = extract_code(answer)
    assert "Here you go" not in code and "three features" not in code
    static_check(code)
    f, _ = load_pair(code)
    assert f(np.ones(8)).shape == (11,)


def test_extract_prefers_last_complete_block():
    final = PAIR.replace("0.1 *", "0.7 *")
    answer = f"Draft:\n```python\n{PAIR}```\nBetter:\n```python\n{final}```\n"
    assert "0.7 *" in extract_code(answer)


def test_extract_unclosed_and_indented_fences():
    unclosed = "Here:\n```python\n" + PAIR  # the answer was cut off before the fence
    assert extract_code(unclosed) == PAIR
    indented = (
        "1. The code:\n\n   ```Python\n"
        + "".join("   " + line + "\n" if line else "\n" for line in PAIR.splitlines())
        + "   ```\n"
    )
    assert extract_code(indented) == PAIR


@pytest.mark.parametrize("answer", ["", "   \n", "Just prose, no code at all."])
def test_extract_rejects_answers_without_code(answer):
    with pytest.raises(CodeRejected) as err:
        extract_code(answer)
    assert err.value.stage == "extract" and "revise_state" in err.value.reason


def test_extract_hands_broken_block_to_static_check():
    answer = "```python\ndef revise_state(s)\n    return s\n```"
    code = extract_code(answer)
    with pytest.raises(CodeRejected) as err:
        static_check(code)
    assert err.value.lineno == 1 and "SyntaxError at line 1" in err.value.reason


# -- static check -------------------------------------------------------------

_OK_TAIL = "\ndef intrinsic_reward(updated_s):\n    return 0.0\n"


@pytest.mark.parametrize(
    "body",
    [
        "import numpy.linalg as la\ndef revise_state(s):\n    return s + 0 * la.norm(s)\n",
        "from math import sqrt, pi\ndef revise_state(s):\n    return s * sqrt(pi) / sqrt(pi)\n",
        "from numpy.linalg import norm\ndef _unit(v):\n    return v / (norm(v) + 1e-8)\n"
        "def revise_state(s, eps=1e-6):\n    return s\n",
        "import numpy as xp\nW = xp.ones(3)\ndef revise_state(s):\n    w = W.copy()\n"
        "    w[0] = 2.0\n    return s\n",
    ],
)
def test_static_accepts_plain_numerical_code(body):
    static_check(body + _OK_TAIL)


def test_type_annotations_are_accepted_and_ignored():
    code = (
        "import numpy as np\nfrom typing import List\nSCALE: float = 2.0\n\n"
        "def revise_state(s: np.ndarray) -> np.ndarray:\n    x: float = float(s[0]) * SCALE\n"
        "    feats: List[float] = [x]\n    return np.concatenate([s, feats])\n\n"
        "def intrinsic_reward(updated_s: np.ndarray) -> float:\n    return float(updated_s[-1])\n"
    )
    f, g = load_pair(code)
    assert f(np.ones(3)).tolist() == [1.0, 1.0, 1.0, 2.0] and g(f(np.ones(3))) == 2.0


@pytest.mark.parametrize(
    ("body", "lineno", "fragment"),
    [
        ("from numpy import *\n", 1, "import *"),
        (
            "import numpy as np\n@np.vectorize\ndef revise_state(s):\n    return s\n",
            2,
            "decorators",
        ),
        ("def revise_state(s, cache=[]):\n    return s\n", 1, "mutable default"),
        (
            "def revise_state(s):\n    n = 0\n    def inc():\n        nonlocal n\n"
            "        n += 1\n    return s\n",
            4,
            "`nonlocal n`",
        ),
        (
            "import numpy as np\ndef revise_state(s):\n    return np.linalg.matrix_exp(s)\n",
            3,
            "`np.linalg.matrix_exp` is not available",
        ),
        (
            "import numpy as np\nSTATS = {}\ndef revise_state(s):\n    STATS['n'] = 1\n"
            "    return s\n",
            4,
            "module-level variable `STATS`",
        ),
        (
            "import numpy as np\nBUF = np.zeros(8)\ndef revise_state(s):\n"
            "    np.add(s, 1, out=BUF)\n    return s\n",
            4,
            "module-level variable `BUF`",
        ),
        (
            "for i in range(3):\n    pass\ndef revise_state(s):\n    return s\n",
            1,
            "module-level for",
        ),
        (
            "import numpy as np\ndef revise_state(s):\n    return np.ctypeslib.as_ctypes(s)\n",
            3,
            "`np.ctypeslib`",
        ),
        ("async def revise_state(s):\n    return s\n", 1, "async"),
        (
            "def revise_state(s):\n    match s:\n        case int(real=r):\n            return r\n",
            2,
            "`match` statements are not allowed",
        ),
        ("from typing import get_type_hints\n", 1, "`typing.get_type_hints` is not available"),
        ("def revise_state(s):\n    return vars(s)\n", 2, "`vars` is not available"),
    ],
)
def test_static_rejections_name_the_line(body, lineno, fragment):
    with pytest.raises(CodeRejected) as err:
        static_check(body + _OK_TAIL)
    assert err.value.stage == "static"
    assert err.value.lineno == lineno, err.value.reason
    assert err.value.reason.startswith(f"line {lineno} (`")
    assert fragment in err.value.reason


@pytest.mark.parametrize(
    "code",
    [
        "x = " + "-" * 50_000 + "1\n",
        "x = " + "+".join(["1"] * 25_000) + "\n",
        "x = " + "(" * 500 + ")" * 500 + "\n",
        "x = 1\n" * 20_000,
    ],
)
def test_static_survives_pathological_sources(code):
    with pytest.raises(CodeRejected) as err:
        static_check(code)
    assert err.value.stage == "static"


# -- restricted namespace (runtime guards behind the static check) --------------


def _run(body: str):
    return exec_module(body)["f"]()


@pytest.mark.parametrize(
    ("body", "error", "fragment"),
    [
        ("def f():\n    return type\n", NameError, "type"),
        ("def f():\n    return open\n", NameError, "open"),
        ("def f():\n    return SystemExit\n", NameError, "SystemExit"),
        ("def f():\n    g = (x for x in [1])\n    return g.send\n", AttributeError, "generator"),
        ("def f():\n    return f.func_closure_like\n", AttributeError, "function"),
        ("def f():\n    return np.asarray([1.0]).tofile\n", AttributeError, "tofile"),
        ("def f():\n    return np.asarray([1.0]).ctypes\n", AttributeError, "ctypes"),
        ("def f():\n    return np.load\n", AttributeError, "numpy.load"),
        ("def f():\n    return np.lib\n", AttributeError, "numpy.lib"),
        ("def f():\n    return np.random\n", AttributeError, "numpy.random"),
        ("def f():\n    return np.linalg.inv.reduce\n", AttributeError, "not available"),
        ("def f():\n    t = (1, 2)\n    t[0] = 3\n", TypeError, "tuple"),
        ("def f():\n    from numpy import save\n    return save\n", ImportError, "save"),
        ("def f():\n    import os\n    return os\n", ImportError, "only numpy and math"),
    ],
)
def test_runtime_guards_block_what_static_check_would(body, error, fragment):
    with pytest.raises(error) as err:
        _run(body)
    assert fragment in str(err.value)


def test_guard_refuses_format_and_dunders_whatever_the_object():
    for obj, name in [
        ("{0.__class__}", "format"),
        ("x", "format_map"),
        (np.zeros(1), "dump"),
        (np.zeros(1), "__array_interface__"),
        (NUMPY_PROXY, "save"),
    ]:
        with pytest.raises(AttributeError):
            _guarded_getattr(obj, name)
    with pytest.raises(AttributeError):
        _ = NUMPY_PROXY.__array_interface__  # native access (numpy) sees nothing either
    assert _guarded_getattr(np.arange(3.0), "sum")() == 3.0
    assert _guarded_getattr(NUMPY_PROXY, "linalg") is not np.linalg


def test_restricted_code_computes_like_plain_python():
    body = (
        "import math\nfrom numpy.linalg import norm\n"
        "def f():\n    s = np.arange(4.0)\n    acc = 0.0\n    for i, v in enumerate(s):\n"
        "        acc += v * i\n    d = {'a': 1}\n    d['b'] = 2\n    lst = [x ** 2 for x in s]\n"
        "    lst.append(math.sqrt(16))\n    a, b = divmod(7, 2)\n    print('ignored')\n"
        "    return acc, sum(d.values()), lst, a, b, float(norm(s)), s.mean()\n"
    )
    acc, dsum, lst, a, b, n, m = _run(body)
    assert (acc, dsum, lst, a, b) == (14.0, 3, [0.0, 1.0, 4.0, 9.0, 4.0], 3, 1)
    assert n == pytest.approx(np.sqrt(14.0)) and m == 1.5


# -- load_pair -------------------------------------------------------------------


def test_load_pair_per_row_and_batched_agree():
    row_code = PAIR
    batch_code = (
        "import numpy as np\ndef revise_state(s):\n"
        "    return np.concatenate([s, s[..., 3:4] ** 2], axis=-1)\n"
        "def intrinsic_reward(updated_s):\n    return 0.1 * updated_s[..., 8]\n"
    )
    states = source_states("Swimmer-v5", 16)
    f, g = load_pair(row_code)
    out = f(states)
    assert out.shape == (16, 11)
    for i in range(16):
        np.testing.assert_array_equal(out[i], f(states[i]))
    assert g(out).shape == (16,) and g(out)[5] == g(out[5])
    checked = CheckedCode(batch_code, "Swimmer-v5", 8, 9, 1, batched=True)
    fb, gb = load_pair(checked)
    np.testing.assert_allclose(fb(states)[:, 8], states[:, 3] ** 2)
    np.testing.assert_allclose(gb(fb(states)), 0.1 * states[:, 3] ** 2)
    with pytest.raises(CodeRejected):
        load_pair("import os\n")


# -- validation ------------------------------------------------------------------


def test_check_code_records_measured_values():
    task = get_task("Swimmer-v5")
    v = check_code(PAIR, task)
    assert v.accepted and v.stage == "ok" and v.reason == ""
    c = v.checked
    assert (c.source_dim, c.feature_dim, c.n_features, c.batched) == (8, 11, 3, False)
    assert c.code == PAIR and c.task_id == "Swimmer-v5" and c.warnings == ()


def test_check_code_uses_the_given_states():
    # A feature NaN only where s[0] < 0: rejected on mixed states, accepted on positive ones.
    code = PAIR.replace("np.cos(s[0])", "np.sqrt(s[0])")
    states = np.abs(source_states("Swimmer-v5", 16)) + 0.1
    assert check_code(code, "Swimmer-v5", states=states).accepted
    mixed = states.copy()
    mixed[5, 0] = -1.0
    v = check_code(code, "Swimmer-v5", states=mixed)
    assert v.stage == "validate" and "on state 5 of 16" in v.reason and "nan" in v.reason
    with pytest.raises(ValueError, match="8 source dims"):
        check_code(code, "Swimmer-v5", states=np.zeros((4, 3)))


def test_source_states_are_cached_real_states():
    a = source_states("Hopper-v5", 8, seed=1)
    b = source_states("Hopper-v5", 8, seed=1)
    np.testing.assert_array_equal(a, b)
    a[0, 0] = 123.0  # callers get copies
    assert source_states("Hopper-v5", 8, seed=1)[0, 0] != 123.0
    assert a.shape == (8, 11) and np.isfinite(b).all() and np.abs(b).sum() > 0


def test_validation_of_one_answer_is_well_under_a_second():
    answer = f"```python\n{PAIR}```"
    check_answer(answer, "Swimmer-v5")  # warm the state cache
    times = []
    for _ in range(5):
        t0 = time.perf_counter()
        assert check_answer(answer, "Swimmer-v5").accepted
        times.append(time.perf_counter() - t0)
    assert statistics.median(times) < 1.0


# -- command -----------------------------------------------------------------------


def test_lesr_check_command(tmp_path, capsys):
    from lesr_torchrl.cli import main

    good = tmp_path / "good.md"
    good.write_text(f"My answer:\n```python\n{PAIR}```\n")
    bad = tmp_path / "bad.py"
    bad.write_text("import os\n")
    assert main(["check", "--task", "Swimmer-v5", str(good)]) == 0
    out = capsys.readouterr().out
    assert "accepted" in out and "3 extra features" in out and "batched: no" in out
    assert main(["check", "--task", "Swimmer-v5", str(bad)]) == 1
    out = capsys.readouterr().out
    assert "rejected" in out and "`import os` is not allowed" in out
    assert main(["check", "--task", "Swimmer-v5", "--json", str(good)]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["accepted"] and data["checked"]["feature_dim"] == 11
    assert main(["check", "--task", "NoSuchTask", str(good)]) == 2

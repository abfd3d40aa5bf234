"""Property test: random and mutated programs never break the checker, never run past
its limits, and nothing it accepts fails validation when run directly."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lesr_torchrl.codegen import Verdict, check_code, source_states

__all__: list[str] = []

TIMEOUT_S = 2.0
STATES = source_states("Swimmer-v5", 12)

FEATURES = [
    "s[3] ** 2",
    "np.cos(s[0])",
    "np.sum(s[5:] ** 2)",
    "s[1] - s[2]",
    "np.tanh(s[4])",
    "abs(s[6])",
    "math.sin(s[7])",
    "np.sqrt(s[3])",  # NaN on some states
    "np.log(s[0])",  # NaN on some states
    "s[0] / (s[0] - s[0])",  # NaN everywhere
    "1e200 * 1e200",  # inf
    "1.0 / (abs(s[0]) + 1e-3)",
]
RETURNS = [
    "np.concatenate([s, feats])",
    "np.concatenate([s, feats])",
    "np.concatenate([feats, s])",
    "feats",
    "list(s) + list(feats)",
    "s",
    "None",
    "np.stack([s, s])",
]
REWARDS = [
    "0.1 * updated_s[3]",
    "float(np.sum(updated_s[8:]))",
    "updated_s[8:]",
    "1000.0",
    "np.tanh(updated_s[-1])",
    "updated_s[3] * 1e4",
    "[updated_s[0]]",
]
SNIPPETS = [
    "import os",
    "while True: pass",
    "x = ().__class__",
    "global G",
    "np.save('x', s)",
    "s = s * 2",
    "s[0] = 1.0",
    "x = [0] * 10 ** 9",
    "return np.zeros(3)",
    "y = eval('1')",
    "z = np.ones((50000, 50000))",
    "k = (x for x in s).gi_frame",
    "raise ValueError('no')",
    "f = open('/etc/passwd')",
    "q = __import__('os')",
    "def g(n): return g(n + 1)",
    "HIST.append(1)",
]


def _program(feats: list[str], ret: str, reward: str) -> str:
    return (
        "import numpy as np\nimport math\n\nHIST = []\n\ndef revise_state(s):\n"
        f"    feats = np.array([{', '.join(feats) or '0.0'}], dtype=float)\n"
        f"    return {ret}\n\ndef intrinsic_reward(updated_s):\n    return {reward}\n"
    )


@st.composite
def programs(draw) -> str:
    feats = draw(st.lists(st.sampled_from(FEATURES), min_size=0, max_size=4))
    code = _program(feats, draw(st.sampled_from(RETURNS)), draw(st.sampled_from(REWARDS)))
    lines = code.splitlines()
    for _ in range(draw(st.integers(0, 2))):
        op = draw(st.sampled_from(["insert", "delete", "duplicate", "char", "truncate"]))
        i = draw(st.integers(0, len(lines) - 1))
        if op == "insert":
            indent = draw(st.sampled_from(["", "    "]))
            lines.insert(i, indent + draw(st.sampled_from(SNIPPETS)))
        elif op == "delete" and len(lines) > 1:
            del lines[i]
        elif op == "duplicate":
            lines.insert(i, lines[i])
        elif op == "char" and lines[i]:
            j = draw(st.integers(0, len(lines[i]) - 1))
            c = draw(st.sampled_from(list("()[]:.,_ 0x")))
            lines[i] = lines[i][:j] + c + lines[i][j + 1 :]
        elif op == "truncate":
            lines = lines[: i + 1]
    return "\n".join(lines) + "\n"


# Plain Python, no restriction: how the accepted code behaves when simply run.
_DIRECT = r"""
import json, math, sys
import numpy as np
req = json.loads(sys.stdin.read())
ns = {"np": np, "numpy": np, "math": math}
exec(req["code"], ns)
S = np.asarray(req["states"])
res = []
for order in (range(len(S)), reversed(range(len(S)))):
    rows = {}
    for i in order:
        s = S[i].copy()
        u = np.asarray(ns["revise_state"](s), dtype=float)
        r = np.asarray(ns["intrinsic_reward"](u.copy()), dtype=float)
        rows[i] = (u.tolist(), r.reshape(-1).tolist(), s.tolist())
    res.append([rows[i] for i in range(len(S))])
print(json.dumps(res))
"""


def _run_directly(code: str) -> list:
    proc = subprocess.run(
        [sys.executable, "-c", _DIRECT],
        input=json.dumps({"code": code, "states": STATES.tolist()}),
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


@settings(
    max_examples=45,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(programs())
def test_checker_never_raises_never_hangs_never_accepts_invalid(code):
    t0 = time.monotonic()
    verdict = check_code(code, "Swimmer-v5", timeout_s=TIMEOUT_S, memory_mb=128, states=STATES)
    assert time.monotonic() - t0 < TIMEOUT_S + 3.0
    assert isinstance(verdict, Verdict)
    assert verdict.accepted == (verdict.stage == "ok")
    if not verdict.accepted:
        assert verdict.reason and verdict.checked is None
        return
    d = STATES.shape[1]
    first, second = _run_directly(code)
    for i, ((u, r, s_after), (u2, r2, _)) in enumerate(zip(first, second, strict=True)):
        u = np.asarray(u)
        assert u.shape == (verdict.checked.feature_dim,)
        assert np.isfinite(u).all() and np.isfinite(r).all() and len(r) == 1
        np.testing.assert_allclose(u[:d], STATES[i], rtol=1e-5, atol=1e-6)
        np.testing.assert_array_equal(s_after, STATES[i])
        assert abs(r[0]) <= 100.0
        assert u.tolist() == u2 and r == r2


_TEXT_PIECES = st.sampled_from(
    [
        "```python\n",
        "```\n",
        "~~~\n",
        "def revise_state(s):\n",
        "def intrinsic_reward(updated_s):\n",
        "    return s\n",
        "    return 0.0\n",
        "import numpy as np\n",
        "Here is the code:\n",
        "x = (",
        "    ",
        "\t",
        "#",
        "\x00",
        "é",
        "\n",
    ]
)


@settings(max_examples=60, deadline=None, derandomize=True, database=None)
@given(st.lists(st.one_of(_TEXT_PIECES, st.text(max_size=20)), max_size=12).map("".join))
def test_any_text_gets_a_verdict_never_an_exception(answer):
    from lesr_torchrl.codegen import check_answer

    verdict = check_answer(answer, "Swimmer-v5", timeout_s=TIMEOUT_S, states=STATES)
    assert verdict.answer == answer
    assert verdict.accepted == (verdict.stage == "ok")
    assert verdict.accepted or verdict.reason

"""Text from candidate code is inert: reasons, warnings, errors and the CLI's output
carry no control character, escape sequence, forged line or unencodable code point."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lesr_torchrl._inert import inert, inert_lines, quoted
from lesr_torchrl.codegen import CodeRejected, check_code, static_check
from lesr_torchrl.codegen.types import CheckedCode, Verdict

__all__: list[str] = []

ROOT = Path(__file__).resolve().parents[1]
TASK = "Swimmer-v5"

# What a hostile message may contain (as Python escapes: the source stays plain ASCII).
PAYLOADS = [
    "\\x1b[2J",  # clear screen
    "\\x1b]0;title\\x07",  # window title
    "\\x1b]52;c;ZWNobyBoaQ==\\x07",  # clipboard write
    "done\\r",  # carriage return: overwrite the line
    "x\\n accepted on Swimmer-v5",  # a forged verdict line
    "\\ud800",  # lone surrogate
    "\\x9b2J",  # C1 control (CSI)
    "\\u202eevil",  # bidi override
]
RAW = [p.encode().decode("unicode_escape", "surrogatepass") for p in PAYLOADS]


def _safe(text: str) -> None:
    """One line, printable, encodable as UTF-8 and as ASCII with backslashreplace."""
    assert "\n" not in text and "\r" not in text
    assert "\x1b" not in text and "\x07" not in text and "\x9b" not in text
    assert "\u202e" not in text and "\ud800" not in text
    assert all(ch.isprintable() for ch in text), repr(text)
    text.encode("utf-8")
    text.encode("ascii", "backslashreplace")


def _module(revise_body: str, reward_body: str = "    return float(np.tanh(updated_s[-1]))") -> str:
    return (
        "import numpy as np\n"
        f"def revise_state(s):\n{revise_body}\n"
        f"def intrinsic_reward(updated_s):\n{reward_body}\n"
    )


# -- the helper -------------------------------------------------------------------


@pytest.mark.parametrize("raw", RAW)
def test_inert_and_quoted_escape_every_payload(raw):
    for text in (inert("before " + raw + " after"), quoted("before " + raw + " after")):
        _safe(text)
        assert "before" in text and "after" in text
    assert quoted(raw).isascii() and quoted(raw).startswith('"') and quoted(raw).endswith('"')


def test_inert_keeps_ordinary_text_and_is_idempotent():
    text = "line 3 (`x = a ± b`): café, 1 ≤ |r| ≤ 100"
    assert inert(text) == text
    once = inert("a\x1b[2J\nb\ud800")
    assert inert(once) == once
    assert quoted('say "hi" \\ ok') == '"say \\"hi\\" \\\\ ok"'
    assert inert_lines("Traceback\n  x\x1b[2J") == "Traceback\n  x\\x1b[2J"
    assert inert("abcdef", limit=5) == "ab..."
    assert quoted("abcdef", limit=3) == '"abc..."'


def test_inert_survives_str_subclasses_and_broken_objects():
    class Sneaky(str):
        def __str__(self):
            return "\x1b[2J"

    class Broken:
        def __str__(self):
            raise RuntimeError("no")

    assert inert(Sneaky("plain")) == "plain"
    assert inert(Broken()).startswith("<unprintable Broken")


def test_verdict_and_checked_code_make_their_text_inert():
    v = Verdict(False, "validate", "boom\x1b[2J\n accepted", warnings=("w\r\ud800",))
    _safe(v.reason)
    _safe(v.warnings[0])
    c = CheckedCode("x", TASK, 8, 9, 1, False, warnings=("\x1b]0;t\x07",))
    _safe(c.warnings[0])
    assert CodeRejected("a\nb").reason == "a\\nb"


# -- through the checker ----------------------------------------------------------


@pytest.mark.parametrize("payload", PAYLOADS)
def test_exception_text_in_a_rejection_is_a_quoted_escaped_fragment(payload):
    v = check_code(_module(f'    raise ValueError("boom {payload} end")'), TASK)
    assert not v.accepted and v.stage == "validate"
    _safe(v.reason)
    assert 'raised ValueError: "boom ' in v.reason and ' end"' in v.reason


def test_exception_text_in_a_warning_is_escaped_and_the_pair_still_accepted():
    # Raises only on the zero edge state: a warning, not a rejection.
    body = (
        "    if not np.any(s):\n"
        '        raise ValueError("\\x1b[2J\\x1b]52;c;aGk=\\x07\\n accepted \\ud800\\u202e")\n'
        "    return np.concatenate([s, [s[0] ** 2]])"
    )
    v = check_code(_module(body), TASK)
    assert v.accepted, v.reason
    assert v.warnings and any("ValueError" in w for w in v.warnings)
    for w in (*v.warnings, *v.checked.warnings):
        _safe(w)


def test_chr_built_text_and_surrogates_are_escaped_too():
    body = "    raise KeyError(chr(27) + '[2J' + chr(0xD800) + chr(0x9B))"
    v = check_code(_module(body), TASK)
    assert not v.accepted
    _safe(v.reason)
    assert "\\x1b[2J" in v.reason or "\\\\x1b[2J" in v.reason


@pytest.mark.parametrize("char", ["\x1b", "\x07", "\x9b", "\u202e", "\u2066", "\u2028", "\x0b"])
def test_raw_control_and_bidi_characters_in_the_source_are_refused(char):
    code = _module(f'    t = "a{char}b"\n    return s')
    with pytest.raises(CodeRejected) as err:
        static_check(code)
    assert "control, bidi-override or surrogate" in err.value.reason
    assert err.value.lineno == 3
    _safe(err.value.reason)


def test_near_misses_plain_text_escapes_and_unicode_in_comments_accepted():
    # Escapes written as text, tabs, form feeds, CRLF line ends and non-ASCII letters.
    code = (
        "import numpy as np\r\n"
        "# feature: café, θ ≤ π\r\n"
        "\x0c\r\n"
        "def revise_state(s):\r\n"
        '\tlabel = "\\x1b[2J \\u202e"  # escapes, not characters\r\n'
        "\treturn np.concatenate([s, [len(label) * 0.0 + s[0]]])\r\n"
        "def intrinsic_reward(updated_s):\r\n"
        "\treturn float(np.tanh(updated_s[-1]))\r\n"
    )
    static_check(code)
    v = check_code(code, TASK)
    assert v.accepted, v.reason


def test_static_reason_quotes_a_source_line_inertly():
    # A string literal holding escapes is quoted in the reason as written (plain text).
    code = _module('    import os  # "\\x1b[2J"\n    return s')
    with pytest.raises(CodeRejected) as err:
        static_check(code)
    _safe(err.value.reason)
    assert "`import os`" in err.value.reason


# -- at training time --------------------------------------------------------------


def test_candidate_function_error_text_is_inert():
    from lesr_torchrl.transforms import CandidateFunctionError
    from lesr_torchrl.transforms._functions import FunctionCaller

    def bad(x):
        raise ValueError("\x1b]0;owned\x07\n accepted\ud800")

    caller = FunctionCaller(bad, "revise_state", batched=False, out_dim=9)
    with pytest.raises(CandidateFunctionError) as err:
        caller(np.zeros((1, 8), dtype=np.float32))
    _safe(str(err.value))
    _safe(err.value.reason)
    assert 'ValueError: "' in err.value.reason


# -- the CLI ------------------------------------------------------------------------


@pytest.mark.parametrize("encoding", ["utf-8", "ascii"])
def test_lesr_check_prints_inert_text_on_any_terminal_encoding(tmp_path, encoding):
    body = (
        '    raise ValueError("\\x1b[2J\\x1b]0;t\\x07\\r\\n accepted on Swimmer-v5 \\ud800\\u202e")'
    )
    path = tmp_path / "pair.py"
    path.write_text(_module(body))
    env = {**os.environ, "PYTHONPATH": str(ROOT), "PYTHONIOENCODING": encoding, "COLUMNS": "300"}
    proc = subprocess.run(
        [sys.executable, "-m", "lesr_torchrl", "check", "--task", TASK, str(path)],
        capture_output=True,
        env=env,
        timeout=120,
    )
    assert proc.returncode == 1, proc.stderr.decode(errors="replace")
    out = proc.stdout.decode(encoding)
    assert "\x1b" not in out and "\x07" not in out and "\r" not in out and "\u202e" not in out
    lines = [line for line in out.splitlines() if line.strip()]
    assert lines[0].startswith("rejected")
    assert not any(line.lstrip().startswith("accepted") for line in lines)
    assert "Traceback" not in proc.stderr.decode(errors="replace")


def test_training_errors_and_the_train_command_lines_are_inert():
    from lesr_torchrl.commands.train import _one_line
    from lesr_torchrl.executors import TaskFailure
    from lesr_torchrl.jobs import failure_result

    line = _one_line("seed 0 failed: \x1b[2J\x1b]0;t\x07\n accepted\ud800")
    _safe(line)
    r = failure_result(
        TaskFailure("raised", "Traceback:\n  ValueError: \x1b]52;c;x\x07"), TASK, {}, []
    )
    assert r.error.splitlines()[0] == "Traceback:"
    for row in r.error.splitlines():
        _safe(row)

"""Text that came from candidate code, made inert before it leaves the package.

A candidate's exception messages, warnings and quoted source lines reach rejection
reasons, log lines, the terminal, ``events.jsonl`` and the report. Written by an
attacker, such text could clear the screen or set the window title (ANSI/OSC escape
sequences), write to the clipboard (OSC 52), print a forged "accepted" line after a
newline or a carriage return, reorder what is shown (bidi overrides), or crash the
printing of a reason (a lone surrogate cannot be encoded). Two functions, one rule:

* :func:`quoted` is how candidate text enters a message: one marked fragment in
  double quotes, printable ASCII only (everything else escaped as ``\\xNN``,
  ``\\uNNNN``, backslashes and quotes included), cut to a length.
* :func:`inert` is the last pass over a whole message (a reason, an error, a
  warning): one line, no control, format, separator or surrogate code point (each
  written as its escape), every other character kept. It is idempotent, so applying
  it again at every exit costs nothing; :func:`inert_lines` does the same but keeps
  the line breaks of a multi-line text (a traceback), each line made inert.
"""

from __future__ import annotations

import unicodedata

__all__ = ["inert", "inert_lines", "quoted"]

# Control (C0, DEL, C1), format (bidi overrides, zero-width), surrogate, private-use,
# unassigned, and line/paragraph separators: none of them is shown as itself.
_UNSAFE_CATEGORIES = frozenset(["Cc", "Cf", "Cs", "Co", "Cn", "Zl", "Zp"])


_NAMED = {"\n": "\\n", "\r": "\\r", "\t": "\\t"}


def _escape(ch: str) -> str:
    if ch in _NAMED:
        return _NAMED[ch]
    code = ord(ch)
    if code < 0x100:
        return f"\\x{code:02x}"
    if code < 0x10000:
        return f"\\u{code:04x}"
    return f"\\U{code:08x}"


def _unsafe(ch: str) -> bool:
    return unicodedata.category(ch) in _UNSAFE_CATEGORIES


def inert(text: object, limit: int | None = None) -> str:
    """``text`` as one printable, encodable line: unsafe code points escaped.

    Args:
        text: any object (``str()`` of it is used, safely).
        limit: cut to about this many characters (``...`` marks a cut).

    Returns:
        The text with every control, format, separator, private-use, unassigned or
        surrogate code point written as its backslash escape (newlines included).

    Examples:
        >>> inert("bad\\x1b[2J\\nline 2 accepted")
        'bad\\\\x1b[2J\\\\nline 2 accepted'
        >>> inert("caf\\u00e9 \\ud800").encode("utf-8")
        b'caf\\xc3\\xa9 \\\\ud800'
    """
    s = _as_str(text)
    if s.isprintable() and s.isascii():
        out = s  # the common case: nothing to escape
    else:
        out = "".join(_escape(ch) if _unsafe(ch) else ch for ch in s)
    if limit is not None and len(out) > limit:
        out = out[: max(limit - 3, 0)] + "..."
    return out


def inert_lines(text: object, limit: int | None = None) -> str:
    """:func:`inert` per line, the line breaks kept (``\\n`` only; ``\\r`` escaped).

    Examples:
        >>> inert_lines("Traceback:\\n  x\\x1b]0;t\\x07")
        'Traceback:\\n  x\\\\x1b]0;t\\\\x07'
    """
    s = _as_str(text)
    out = "\n".join(inert(line) for line in s.split("\n"))
    if limit is not None and len(out) > limit:
        out = out[: max(limit - 3, 0)] + "..."
    return out


def quoted(text: object, limit: int = 200) -> str:
    """Candidate text as a marked fragment: ``"..."``, printable ASCII only.

    Args:
        text: an exception message, a warning, a line of the candidate's code.
        limit: characters of the text kept before escaping (``...`` marks a cut).

    Returns:
        The text in double quotes; quotes, backslashes and every character outside
        printable ASCII escaped, so it can neither end the quote nor act on a
        terminal, and prints on any terminal encoding.

    Examples:
        >>> print(quoted('boom\\r\\n accepted "x"\\u202e'))
        "boom\\r\\n accepted \\"x\\"\\u202e"
    """
    s = _as_str(text)
    cut = len(s) > limit
    s = s[:limit]
    body = []
    for ch in s:
        if ch in '\\"':
            body.append("\\" + ch)
        elif " " <= ch <= "~":
            body.append(ch)
        else:
            body.append(_escape(ch))
    return '"' + "".join(body) + ('..."' if cut else '"')


def _as_str(text: object) -> str:
    if isinstance(text, str):
        return str.__str__(text)  # a str subclass's own __str__ is not trusted
    try:
        return str(text)
    except Exception as err:  # an object whose __str__ raises
        return f"<unprintable {type(text).__name__}: {type(err).__name__}>"

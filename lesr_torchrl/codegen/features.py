"""The feature names generated code declares, read from its comments.

An answer may name its extra dims: a ``# lesr-features: a, b`` line (:data:`FEATURES_TAG`,
what the offline proposer writes) or a ``# updated_s[i]: name`` comment beside each
feature. Reports and the offline proposer's feedback reading use these names. Light
module (no numpy).
"""

from __future__ import annotations

import re

__all__ = ["FEATURES_TAG", "features_in_code"]

#: The comment that lists an answer's feature names, in ``updated_s`` order.
FEATURES_TAG = "# lesr-features:"

_INLINE_TAG = re.compile(r"#\s*updated_s\[(\d+)\]:\s*([A-Za-z_][A-Za-z0-9_]*)")


def features_in_code(code: str) -> list[str]:
    """The feature names of an offline answer's code, in ``updated_s`` order (``[]``
    for code that names none, e.g. an LLM's).

    Read from the ``# lesr-features:`` line, or, when a code cleaner dropped that
    line, from the ``# updated_s[i]: name`` comment of each feature.

    Examples:
        >>> features_in_code("# lesr-features: cos_a, dist_b\\ndef revise_state(s): ...")
        ['cos_a', 'dist_b']
        >>> features_in_code("    s[..., 0],  # updated_s[9]: height\\n")
        ['height']
    """
    for line in code.splitlines():
        line = line.strip()
        if line.startswith(FEATURES_TAG):
            return [n.strip() for n in line[len(FEATURES_TAG) :].split(",") if n.strip()]
    found = sorted((int(i), n) for i, n in _INLINE_TAG.findall(code))
    return [n for _, n in found]

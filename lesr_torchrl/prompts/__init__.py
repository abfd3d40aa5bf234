"""The prompt templates (the paper's three, and the variants and follow-ups built on them)
and the builders that fill them.

Examples:
    >>> from lesr_torchrl.prompts import initial_prompt
    >>> print(initial_prompt("Hopper-v5").splitlines()[0])
    Revise the state representation for a reinforcement learning agent.
"""

from __future__ import annotations

from lesr_torchrl.prompts.builders import (
    FEEDBACK_MODES,
    TEMPLATE_DIR,
    analysis_prompt,
    detail_content,
    fill_template,
    format_value,
    initial_prompt,
    next_iteration_prompt,
    read_template,
    retry_prompt,
)

__all__ = [
    "FEEDBACK_MODES",
    "TEMPLATE_DIR",
    "analysis_prompt",
    "detail_content",
    "fill_template",
    "format_value",
    "initial_prompt",
    "next_iteration_prompt",
    "read_template",
    "retry_prompt",
]

"""The prompt templates (the paper's three, and the variants and follow-ups built on them)
and the builders that fill them.

Examples:
    >>> from lesr_torchrl.prompts import initial_prompt
    >>> print(initial_prompt("Hopper-v5").splitlines()[0])
    Revise the state representation for a reinforcement learning agent.
"""

from __future__ import annotations

from lesr_torchrl.prompts.builders import (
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
from lesr_torchrl.prompts.feedback import (
    FeedbackMode,
    feedback_names,
    get_feedback,
    register_feedback,
)

__all__ = [
    "TEMPLATE_DIR",
    "FeedbackMode",
    "analysis_prompt",
    "detail_content",
    "feedback_names",
    "fill_template",
    "format_value",
    "get_feedback",
    "initial_prompt",
    "next_iteration_prompt",
    "read_template",
    "register_feedback",
    "retry_prompt",
]

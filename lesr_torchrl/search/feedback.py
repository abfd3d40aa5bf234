"""What the LLM is shown of the last iteration's candidates, and the improvement metric.

Light (no torch): the feedback of a candidate record filtered by ``--feedback``
(the paper's LC / DR / SN / w/o LC ablations), and the paper's relative improvement
of LESR over the baseline.
"""

from __future__ import annotations

import math
from typing import Any

__all__ = ["improvement", "monitor_mode", "visible_feedback"]


def monitor_mode(feedback: str) -> str:
    """The LipschitzMonitor mode measuring what ``--feedback`` ``feedback`` shows (the
    paper: LC = per-dimension vs reward, DR = vs discounted return, SN = critic
    spectral norm; ``"none"``, the paper's "w/o LC", still measures them for the
    report).

    Examples:
        >>> monitor_mode("return"), monitor_mode("none")
        ('return', 'reward')
    """
    from lesr_torchrl.prompts.feedback import get_feedback

    return get_feedback(feedback).monitor_mode


def visible_feedback(candidates: list[dict[str, Any]], mode: str) -> list[dict[str, Any]]:
    """The candidate records as the analysis prompt of ``mode`` shows them.

    What a proposer reads through ``Request.context.feedback`` is what the prompt
    says, so a proposer that reads records (the offline one) sees an ablation the
    way an LLM does: ``"none"`` (w/o LC) carries neither constants nor spectral
    norms, ``"spectral"`` (SN) the critic's spectral-norm bound instead of the
    per-dimension constants, ``"lipschitz"`` and ``"return"`` the constants their
    monitor mode measured (against the reward, or the discounted return). The mode
    object decides (:meth:`~lesr_torchrl.prompts.feedback.FeedbackMode.visible`).

    Examples:
        >>> c = {"score": 1.0, "lipschitz": [2.0], "spectral_norm": 3.0}
        >>> visible_feedback([c], "none")
        [{'score': 1.0, 'lipschitz': None, 'spectral_norm': None}]
        >>> visible_feedback([c], "spectral")[0]["lipschitz"], visible_feedback([c], "return")
        (None, [{'score': 1.0, 'lipschitz': [2.0], 'spectral_norm': None}])
    """
    from lesr_torchrl.prompts.feedback import get_feedback

    return get_feedback(mode).visible(candidates)


def improvement(ours: float, baseline: float, metric: str) -> float:
    """The paper's improvement of ``ours`` over ``baseline``.

    MuJoCo (``metric="return"``): RPI, the relative performance improvement in
    percent, ``(ours - baseline) / |baseline| * 100`` (the paper divides by the
    baseline; its absolute value keeps the sign meaningful when the baseline return
    is negative). Robotics (``metric="success"``): PI, the success-rate improvement
    in percentage points, ``(ours - baseline) * 100``.

    Args:
        ours: mean score of the best pair.
        baseline: mean score of the plain baseline.
        metric: the task's metric, ``"return"`` or ``"success"``.

    Examples:
        >>> improvement(150.0, 100.0, "return")
        50.0
        >>> improvement(-50.0, -100.0, "return")
        50.0
        >>> round(improvement(0.5, 0.2, "success"), 6)
        30.0
    """
    if metric == "success":
        return (ours - baseline) * 100.0
    if baseline == 0 or not math.isfinite(baseline):
        return float("nan")
    return (ours - baseline) / abs(baseline) * 100.0


# ----------------------------------------------------------------------- the search

"""EUREKA's offline reward writer: a reward function for any task without a network.

The reward-only baseline's stand-in for an LLM (``--method eureka --llm offline``):
:func:`offline_reward_answer` writes a ``compute_reward`` from the task's
per-dimension metadata, and on feedback keeps or drops its components by their
statistics; :class:`OfflineRewardWriter` serves it as an LLM backend.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from lesr_torchrl.eureka import _finite
from lesr_torchrl.llm._common import BaseLLM
from lesr_torchrl.llm.base import Completion, Request, RequestContext
from lesr_torchrl.tasks.base import Task

__all__ = ["OfflineRewardWriter", "offline_reward_answer"]

# --------------------------------------------------------------------- offline answers


def offline_reward_answer(
    task: Task,
    *,
    sample: int = 0,
    iteration: int = 0,
    feedback: Sequence[Mapping[str, Any]] | None = None,
) -> str:
    """A ``compute_reward`` answer written from the task's dimension tags, no LLM.

    Deterministic in ``(task, sample, iteration)``. The terms follow what a reward
    designer reads in the description: forward velocity for locomotion, the
    distance of each position group to its goal for robotics tasks, an upright term
    for a body orientation, and a small penalty on joint speeds. Samples differ in
    the weights and temperatures; after a round with ``feedback`` the weights of
    the best-scoring sample (its ``sample`` key, when present) are kept and perturbed.

    Args:
        task: the task.
        sample: index of the answer within its round.
        iteration: the round.
        feedback: the last round's candidate dicts (see
            :func:`eureka_feedback_prompt`), each optionally with ``sample``.

    Returns:
        An answer text with one fenced python block.

    Examples:
        >>> from lesr_torchrl.tasks import get_task
        >>> text = offline_reward_answer(get_task("Swimmer-v5"), sample=1)
        >>> "def compute_reward(s):" in text and "forward" in text
        True
    """
    base = sample
    if feedback:
        ranked = [c for c in feedback if _finite(c.get("score"))]
        if ranked:
            base = int(max(ranked, key=lambda c: float(c["score"])).get("sample", 0))
    rng = np.random.default_rng([base, iteration, sample, len(task.id)])
    scale = float(rng.choice([0.5, 1.0, 2.0])) if iteration or sample else 1.0
    temp = float(rng.choice([0.1, 0.25, 0.5, 1.0]))
    lines = ["import numpy as np", "", "", "def compute_reward(s):"]
    terms: list[str] = []
    fwd = task.dims_with("forward_velocity")
    if fwd:
        lines.append(f"    forward = {scale:g} * float(np.mean(s[{list(fwd)}]))")
        terms.append("forward")
    for k, (pos, goal) in enumerate(task.pairs()):
        lines += [
            f"    distance_{k} = float(np.linalg.norm(s[{list(pos)}] - s[{list(goal)}]))",
            f"    temperature_{k} = {temp:g}",
            f"    reach_{k} = -{scale:g} * distance_{k}",
            f"    near_{k} = {scale:g} * float(np.exp(-distance_{k} / temperature_{k}))",
        ]
        terms += [f"reach_{k}", f"near_{k}"]
    body_angles = [i for i in task.dims_with("orientation")] or [
        d.index for d in task.dims if "angle" in d.kinds and "joint" not in d.kinds
    ]
    if body_angles and not task.pairs():
        lines.append(
            f"    upright = 0.1 * float(np.exp(-np.sum(np.abs(s[{body_angles[:3]}])) / {temp:g}))"
        )
        terms.append("upright")
    joint_speeds = [d.index for d in task.dims if {"angular_velocity", "joint"} <= set(d.kinds)]
    if joint_speeds:
        weight = float(rng.choice([1e-3, 3e-3, 1e-2]))
        lines.append(f"    joint_speed = -{weight:g} * float(np.sum(np.square(s[{joint_speeds}])))")
        terms.append("joint_speed")
    if not terms:  # no tag to go on: keep the state small
        lines.append("    stillness = -0.01 * float(np.sum(np.square(s)))")
        terms.append("stillness")
    comps = ", ".join(f'"{t}": {t}' for t in terms)
    lines += [f"    total = {' + '.join(terms)}", f"    components = {{{comps}}}"]
    lines.append("    return total, components")
    code = "\n".join(lines)
    return (
        f"The reward combines {', '.join(terms)} (offline writer, round {iteration}, sample "
        f"{sample}).\n\n```python\n{code}\n```\n"
    )


class OfflineRewardWriter(BaseLLM):
    """The offline proposer of the EUREKA-style baseline (``--llm offline``): it
    answers every request with an :func:`offline_reward_answer`, the analysis too.

    It records as the LESR offline proposer does (backend ``offline``, model
    ``offline-proposer``, the seed as its parameter), so a transcript replays the
    same under either. The task comes from the request's context: ``context.task`` (a
    :class:`~lesr_torchrl.tasks.base.Task` or its ``to_dict()``), else from
    ``context.task_id``.

    Args:
        seed: recorded with every answer (the answers depend on the task, the
            iteration, the sample and the feedback).
        transcript: transcript path to append to.
        max_llm_tokens: token budget (no request spends any).

    Examples:
        >>> writer = OfflineRewardWriter()
        >>> req = Request(messages=({"role": "user", "content": "..."},),
        ...               meta={"task_id": "Swimmer-v5", "iteration": 0, "sample": 1})
        >>> "def compute_reward(s):" in writer.complete(req).text
        True
    """

    name = "offline"

    def __init__(
        self,
        *,
        seed: int = 0,
        transcript: str | os.PathLike[str] | None = None,
        max_llm_tokens: int | None = None,
    ) -> None:
        super().__init__(
            model="offline-proposer",
            params={"seed": int(seed)},
            transcript=transcript,
            max_llm_tokens=max_llm_tokens,
        )
        self.seed = int(seed)

    def _estimate_tokens(self, request: Request) -> int:
        return 0  # no tokens are spent

    def _complete(self, request: Request) -> Completion:
        from lesr_torchrl.llm.offline import OFFLINE_MARKER

        ctx = request.context
        text = offline_reward_answer(
            _request_task(ctx),
            sample=ctx.sample,
            iteration=ctx.iteration,
            feedback=list(ctx.feedback) if ctx.feedback else None,
        )
        return Completion(
            text=f"{OFFLINE_MARKER}\n{text}",
            model=self.model,
            usage={"input_tokens": 0, "output_tokens": 0},
            stop_reason="end_turn",
        )


def _request_task(ctx: RequestContext) -> Task:
    if ctx.task is not None:
        return Task.from_dict(dict(ctx.task))
    if not ctx.task_id:
        from lesr_torchrl.llm.base import PermanentLLMError

        raise PermanentLLMError("the offline reward writer needs a context naming the task")
    from lesr_torchrl.tasks import get_task

    return get_task(ctx.task_id)

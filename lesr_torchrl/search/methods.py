"""What the search asks of the LLM and how it trains the answers, per method.

The loop of :mod:`lesr_torchrl.search.loop` is the same for every method; a
:class:`SearchMethod` holds what differs: its prompts (the first one, the next
iterations', the follow-up to a rejected answer), how an answer becomes a checked
pair, whether an analysis request closes each iteration, the mode and intrinsic
weight its candidates and its best pair train with, and its own offline writer.

- :class:`LesrMethod`: the paper's LESR, a pair of ``revise_state`` /
  ``intrinsic_reward`` per answer, a chain-of-thought analysis after each
  iteration, the history of every iteration in the next prompt.
- :class:`EurekaMethod`: the EUREKA-style baseline (:mod:`lesr_torchrl.eureka`), a
  ``compute_reward`` per answer trained on alone, the next prompt its reward
  reflection (each candidate's score and reward-component statistics).

Examples:
    >>> from lesr_torchrl.search.config import SearchConfig
    >>> method = make_method(SearchConfig(method="eureka"))
    >>> method.name, method.analyses, method.mode, method.final_mode
    ('eureka', False, 'intrinsic_only', 'intrinsic_only')
    >>> lesr = make_method(SearchConfig(mode="no_state"))
    >>> lesr.mode, lesr.final_mode, lesr.reward_components
    ('no_state', 'no_state', False)
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol

from lesr_torchrl.eureka import EUREKA_INTRINSIC_WEIGHT, EUREKA_MODE
from lesr_torchrl.results import CandidateRecord
from lesr_torchrl.search.config import CandidateMode, SearchConfig
from lesr_torchrl.tasks.base import Task

__all__ = ["METHOD_CLASSES", "EurekaMethod", "LesrMethod", "SearchMethod", "make_method"]


class SearchMethod(Protocol):
    """What the loop asks of a method."""

    #: The name ``--method`` takes and ``config.json`` records.
    name: ClassVar[str]
    #: Whether an analysis request (LESR's chain of thought) closes each iteration.
    analyses: ClassVar[bool]
    #: Whether the workers compute each reward component's statistics (EUREKA's feedback).
    reward_components: ClassVar[bool]
    #: The mode candidates train with during the search.
    mode: str
    #: The mode of the best pair's final training.
    final_mode: str

    def prompt(
        self,
        task: Task,
        iteration: int,
        history: Sequence[Mapping[str, Any]],
        candidates: Sequence[CandidateRecord],
    ) -> str:
        """The prompt of ``iteration``: ``history`` holds each former iteration's
        codes and analysis, ``candidates`` every candidate so far."""
        ...

    def reflection(self, iteration: int, prompt: str) -> str | None:
        """The text of the last iteration's ``feedback.md`` when the prompt of
        ``iteration`` is its feedback; ``None`` otherwise."""
        ...

    def retry_prompt(self, task: Task, answer: str, reason: str) -> str:
        """The follow-up to a rejected ``answer``."""
        ...

    def check(self, answer: str, task: Task, *, timeout_s: float) -> Any:
        """The checker's :class:`~lesr_torchrl.codegen.types.Verdict` on an answer."""
        ...

    def intrinsic_weight(self, task: Task) -> float:
        """w of ``r + w * r_i`` for every training of the search."""
        ...

    def offline_llm(self, transcript: os.PathLike[str], options: Mapping[str, Any]) -> Any:
        """The writer behind ``--llm offline``; ``None``: the LLM registry's offline
        proposer."""
        ...


@dataclass(frozen=True)
class LesrMethod:
    """The paper's LESR (Algorithm 1).

    Args:
        mode: what candidates train with (``--mode``).
        final_mode: the mode of the best pair's final training.
        weight: w of ``r + w * r_i``; ``None`` takes the task's.
    """

    name: ClassVar[str] = "lesr"
    analyses: ClassVar[bool] = True
    reward_components: ClassVar[bool] = False

    mode: CandidateMode = "lesr"
    final_mode: CandidateMode = "lesr"
    weight: float | None = None

    @classmethod
    def from_config(cls, config: SearchConfig) -> LesrMethod:
        return cls(
            mode=config.mode,
            final_mode=config.final_mode or config.mode,
            weight=config.intrinsic_weight,
        )

    def prompt(
        self,
        task: Task,
        iteration: int,
        history: Sequence[Mapping[str, Any]],
        candidates: Sequence[CandidateRecord],
    ) -> str:
        from lesr_torchrl import prompts

        if iteration == 0:
            return prompts.initial_prompt(task)
        return prompts.next_iteration_prompt(task, history)

    def reflection(self, iteration: int, prompt: str) -> str | None:
        return None  # the analysis answer is the iteration's feedback.md

    def retry_prompt(self, task: Task, answer: str, reason: str) -> str:
        from lesr_torchrl import prompts

        return prompts.retry_prompt(task, answer, reason)

    def check(self, answer: str, task: Task, *, timeout_s: float) -> Any:
        from lesr_torchrl.codegen import check_answer

        return check_answer(answer, task, timeout_s=timeout_s)

    def intrinsic_weight(self, task: Task) -> float:
        return self.weight if self.weight is not None else task.intrinsic_weight

    def offline_llm(self, transcript: os.PathLike[str], options: Mapping[str, Any]) -> Any:
        return None


@dataclass(frozen=True)
class EurekaMethod:
    """The EUREKA-style reward-only baseline: the LLM writes ``compute_reward``, the
    agent trains on it alone (:data:`~lesr_torchrl.eureka.EUREKA_MODE`, unscaled),
    the task's own score judges it, and the next prompt is the reward reflection."""

    name: ClassVar[str] = "eureka"
    analyses: ClassVar[bool] = False
    reward_components: ClassVar[bool] = True

    mode: CandidateMode = EUREKA_MODE
    final_mode: CandidateMode = EUREKA_MODE

    @classmethod
    def from_config(cls, config: SearchConfig) -> EurekaMethod:
        return cls()  # --mode, --final-mode and --intrinsic-weight do not apply

    def prompt(
        self,
        task: Task,
        iteration: int,
        history: Sequence[Mapping[str, Any]],
        candidates: Sequence[CandidateRecord],
    ) -> str:
        from lesr_torchrl import eureka

        if iteration == 0:
            return eureka.eureka_initial_prompt(task)
        # The reward reflection: the last round, plus the best reward of the earlier
        # rounds so it stays in view.
        last = [c for c in candidates if c.iteration == iteration - 1]
        earlier = [c for c in candidates if c.iteration < iteration - 1 and c.status == "ok"]
        if earlier:
            best = max(earlier, key=lambda c: _finite_or(c.score, -math.inf))
            last = [*last, best]
        return eureka.eureka_feedback_prompt(task, [c.to_dict() for c in last])

    def reflection(self, iteration: int, prompt: str) -> str | None:
        if iteration == 0:
            return None
        return (
            f"# Iteration {iteration - 1}: reward reflection (the prompt of iteration "
            f"{iteration})\n\n{prompt}\n"
        )

    def retry_prompt(self, task: Task, answer: str, reason: str) -> str:
        from lesr_torchrl.eureka import eureka_retry_prompt

        return eureka_retry_prompt(task, reason)

    def check(self, answer: str, task: Task, *, timeout_s: float) -> Any:
        from lesr_torchrl.codegen import check_code
        from lesr_torchrl.codegen.types import CodeRejected, Verdict
        from lesr_torchrl.eureka import eureka_answer_to_pair

        try:
            code = eureka_answer_to_pair(answer)
        except CodeRejected as err:
            return Verdict(accepted=False, stage=err.stage, reason=err.reason, answer=answer)
        return check_code(code, task, timeout_s=timeout_s)

    def intrinsic_weight(self, task: Task) -> float:
        return EUREKA_INTRINSIC_WEIGHT

    def offline_llm(self, transcript: os.PathLike[str], options: Mapping[str, Any]) -> Any:
        from lesr_torchrl.eureka_offline import OfflineRewardWriter

        kwargs = {k: options[k] for k in ("seed", "max_llm_tokens") if options.get(k) is not None}
        return OfflineRewardWriter(transcript=transcript, **kwargs)


#: ``--method`` name -> its class.
METHOD_CLASSES: dict[str, type[LesrMethod] | type[EurekaMethod]] = {
    cls.name: cls for cls in (LesrMethod, EurekaMethod)
}


def make_method(config: SearchConfig) -> SearchMethod:
    """The method ``config.method`` names, with the settings of ``config``."""
    return METHOD_CLASSES[config.method].from_config(config)


def _finite_or(value: Any, default: float) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        return default
    return value if math.isfinite(value) else default

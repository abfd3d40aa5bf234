"""The offline proposer: answers LESR requests without any LLM or network.

It writes answers in the form an LLM does (a short prose analysis and one fenced
``python`` block defining ``revise_state`` and ``intrinsic_reward``), built
from the task's per-dimension metadata (:class:`~lesr_torchrl.tasks.StateDim` kind
tags, groups and goal pairs). Every answer starts with :data:`OFFLINE_MARKER`, so
no report can pass it off as an LLM's work.

How it chooses:

- :func:`~lesr_torchrl.llm.offline_features.feature_catalogue` lists every feature
  it knows for a task, each with a ``name`` and a ``category``
  (:data:`~lesr_torchrl.llm.offline_features.FEATURE_CATEGORIES`): sin/cos of angles,
  relative angles of adjacent joints and left/right differences, squared and
  summed velocities, kinetic-energy-like terms, posture (height, uprightness from a
  quaternion), forward progress, distances and directions to goals, gripper width;
- the intrinsic reward is built on the task's objective: distance to the paired
  goal(s) for goal tasks, forward velocity for locomotion, torso height for a
  jumping task, the thigh split for a legs-apart task; it is clipped to
  ``[-100, 100]`` and only reads the extra dims;
- the K samples of an iteration draw different feature subsets (seeded by
  ``seed``, the task, the iteration and the sample index; no two samples of an
  iteration repeat a subset);
- with ``context.feedback`` (the last iteration's candidates, as the prompt shows
  them: see ``lesr_torchrl.search.visible_feedback``; read by
  :mod:`~lesr_torchrl.llm.offline_analysis`) it drops the feature with the
  largest Lipschitz constant (mean over the candidates that had it) and those
  within a factor 2 of it (at most a third of the features seen), and keeps the
  other features of the best-scoring candidate. Given spectral norms instead
  (LESR(SN)), it builds on the candidate with the smoothest critic (smallest
  bound) among the better-scoring half and drops the features only the roughest
  critic's candidate used; given scores alone (w/o LC), it keeps the best
  candidate's features and drops none;
- ``kind="analysis"`` gets a chain-of-thought-style analysis of the feedback
  numbers, ``kind="retry"`` a corrected answer.

The task comes from the request's :class:`~lesr_torchrl.llm.base.RequestContext`:
``context.task`` (a :class:`~lesr_torchrl.tasks.Task`, or its
``to_dict()``), else ``context.task_id`` (a registered task), else the proposer's
``task=``.

The generated functions index with ``s[..., i]`` and stack on the last axis, so
they give the same result on one state and on a 2-D batch.

Examples:
    >>> from lesr_torchrl.llm.base import Request
    >>> llm = OfflineProposer(seed=0)
    >>> req = Request(messages=({"role": "user", "content": "..."},),
    ...               meta={"task_id": "Swimmer-v5", "iteration": 0, "sample": 0})
    >>> text = llm.complete(req).text
    >>> text.splitlines()[0]
    '[offline proposer: no LLM was used]'
    >>> "def revise_state(s):" in text and "def intrinsic_reward(updated_s):" in text
    True
"""

from __future__ import annotations

import os
import zlib
from collections import defaultdict
from typing import Any

import numpy as np

from lesr_torchrl.codegen.features import features_in_code
from lesr_torchrl.llm._common import BaseLLM
from lesr_torchrl.llm.base import Completion, PermanentLLMError, Request
from lesr_torchrl.llm.offline_analysis import analysis_text, read_feedback
from lesr_torchrl.llm.offline_features import (
    FEATURE_CATEGORIES,
    REWARD_CLIP,
    Feature,
    feature_catalogue,
    write_code,
)

__all__ = [
    "FEATURE_CATEGORIES",
    "OFFLINE_MARKER",
    "Feature",
    "OfflineProposer",
    "feature_catalogue",
    "features_in_code",
]

#: First line of every offline answer.
OFFLINE_MARKER = "[offline proposer: no LLM was used]"

_MAX_FEATURES = 14  # an answer's extra dims; the paper's answers add 3 to 12


def _as_task(value: Any) -> Any:
    """A task from what a request carries: its ``to_dict()`` (a plain value) or a Task."""
    if isinstance(value, dict):
        from lesr_torchrl.tasks import Task

        return Task.from_dict(value)
    return value


def _rng(seed: int, task_id: str, iteration: int, sample: int) -> np.random.Generator:
    return np.random.default_rng([seed, zlib.crc32(task_id.encode()), iteration, sample])


def _reward_plan(task: Any, cat: dict[str, Feature], banned: set[str]) -> list[tuple[str, float]]:
    """``[(feature name, coefficient)]`` of the intrinsic reward, by task objective."""
    text = f"{task.id} {task.description}".lower()
    avail = {n: f for n, f in cat.items() if n not in banned}

    def by_role(role: str) -> list[str]:
        return [n for n, f in avail.items() if f.role == role]

    if "jump" in text and by_role("height"):
        return [(by_role("height")[0], 2.0)]
    if ("legs apart" in text or "split" in text) and by_role("split"):
        return [(by_role("split")[0], 1.0)]
    final = by_role("final_goal_distance")
    if final:
        plan = [(final[0], -1.0)]
        # The paper's hint for goal tasks: first coordinate the body (reach the
        # object), then reach the goal.
        plan += [(n, -0.5) for n in by_role("goal_distance")[:1]]
        return plan
    progress = by_role("progress")
    if progress:
        return [(progress[0], 1.0)]
    if by_role("goal_distance"):
        return [(by_role("goal_distance")[0], -1.0)]
    for fallback in ("kinetic_energy", "sum_sq_velocity"):
        if fallback in avail:
            return [(fallback, 0.01)]
    return [(next(iter(avail)), 0.1)] if avail else []


class OfflineProposer(BaseLLM):
    """The deterministic, seeded proposer behind ``--llm offline``.

    Args:
        seed: changes which feature subsets the samples draw.
        task: the task to answer for when a request's meta names none (a
            :class:`~lesr_torchrl.tasks.Task` or its ``to_dict()``).
        max_features: most extra dims per answer.
        transcript: transcript path to append to.

    Raises:
        PermanentLLMError: (from ``complete``) a request without a task.
    """

    name = "offline"

    def __init__(
        self,
        *,
        seed: int = 0,
        task: Any = None,
        max_features: int = _MAX_FEATURES,
        transcript: str | os.PathLike[str] | None = None,
        max_concurrency: int = 1,
        max_llm_tokens: int | None = None,
        tokens_used: int = 0,
    ):
        super().__init__(
            model="offline-proposer",
            params={"seed": int(seed)},
            transcript=transcript,
            max_concurrency=max_concurrency,
            max_llm_tokens=max_llm_tokens,
            tokens_used=tokens_used,
        )
        self.seed = int(seed)
        self.task = task
        self.max_features = int(max_features)

    def _estimate_tokens(self, request: Request) -> int:
        return 0  # no tokens are spent

    def _task(self, request: Request) -> Any:
        ctx = request.context
        if ctx.task is not None:
            return _as_task(ctx.task)
        if ctx.task_id:
            from lesr_torchrl.tasks import get_task

            return get_task(ctx.task_id)
        if self.task is not None:
            return _as_task(self.task)
        raise PermanentLLMError(
            "the offline proposer needs the task: build requests with a context naming "
            "task_id (the search does) or pass task= to the proposer"
        )

    # -- answering -------------------------------------------------------------
    def _complete(self, request: Request) -> Completion:
        task = self._task(request)
        ctx = request.context
        feedback = None if ctx.feedback is None else list(ctx.feedback)
        if ctx.kind == "analysis":
            text = self.analysis(task, feedback or [])
        else:
            text = self.propose(
                task,
                iteration=ctx.iteration,
                sample=ctx.sample,
                feedback=feedback,
                retry_reason=ctx.error if ctx.kind == "retry" else None,
            )
        return Completion(
            text=text,
            model=self.model,
            usage={"input_tokens": 0, "output_tokens": 0},
            stop_reason="end_turn",
        )

    def choose_features(
        self,
        task: Any,
        *,
        iteration: int = 0,
        sample: int = 0,
        feedback: list[dict[str, Any]] | None = None,
    ) -> tuple[list[Feature], list[tuple[str, float]]]:
        """The features and reward plan of one answer (what :meth:`propose` writes).

        Returns:
            ``(features, reward)``: features in answer order, and the reward as
            ``[(feature name, coefficient)]``.

        Examples:
            >>> from lesr_torchrl.tasks import get_task
            >>> feats, reward = OfflineProposer().choose_features(get_task("Hopper-v5"))
            >>> reward
            [('forward_velocity', 1.0)]
        """
        cat = {f.name: f for f in feature_catalogue(task)}
        view = read_feedback(feedback)
        banned = set(view.dropped) if view else set()
        reward = _reward_plan(task, cat, banned)
        must = [n for n, _ in reward]
        if view:
            must += [n for n in view.kept if n in cat and n not in must]
        pool = [n for n in cat if n not in banned and n not in must]
        previous: list[frozenset[str]] = []
        chosen: list[str] = must
        for k in range(sample + 1):
            rng = _rng(self.seed, task.id, iteration, k)
            for _ in range(50):
                chosen = self._draw(rng, cat, must, pool, k)
                if frozenset(chosen) not in previous:
                    break
            previous.append(frozenset(chosen))
        repeats = previous[:-1].count(previous[-1])
        if repeats:
            # A catalogue too small for K distinct subsets: vary the reward's scale
            # instead, so the samples still differ.
            scale = (0.5, 2.0, 0.25, 4.0)[(repeats - 1) % 4]
            reward = [(n, c * scale) for n, c in reward]
        order = {n: i for i, n in enumerate(cat)}
        feats = [cat[n] for n in sorted(set(chosen), key=order.__getitem__)]
        return feats, reward

    def _draw(
        self,
        rng: np.random.Generator,
        cat: dict[str, Feature],
        must: list[str],
        pool: list[str],
        k: int,
    ) -> list[str]:
        room = max(0, self.max_features - len(must))
        by_cat: dict[str, list[str]] = defaultdict(list)
        for n in pool:
            by_cat[cat[n].category].append(n)
        cats = [c for c in FEATURE_CATEGORIES if by_cat.get(c)]
        if not cats or room == 0:
            return list(must)
        if k == 0:
            # The first sample: the first features of every category, the way the
            # paper's answers mix one idea of each kind.
            picked = []
            for c in cats:
                picked += by_cat[c][:2]
            return list(must) + picked[:room]
        n_cats = int(rng.integers(1, len(cats) + 1))
        use = sorted(rng.choice(len(cats), size=n_cats, replace=False))
        picked = []
        for ci in use:
            names = by_cat[cats[ci]]
            n = int(rng.integers(1, min(len(names), 4) + 1))
            picked += [names[j] for j in sorted(rng.choice(len(names), size=n, replace=False))]
        if len(picked) > room:
            picked = [picked[j] for j in sorted(rng.choice(len(picked), size=room, replace=False))]
        return list(must) + picked

    def propose(
        self,
        task: Any,
        *,
        iteration: int = 0,
        sample: int = 0,
        feedback: list[dict[str, Any]] | None = None,
        retry_reason: str | None = None,
    ) -> str:
        """The full answer text (prose plus one python block) for one sample."""
        feats, reward = self.choose_features(
            task, iteration=iteration, sample=sample, feedback=feedback
        )
        view = read_feedback(feedback)
        d = task.source_dim
        lines = [OFFLINE_MARKER, ""]
        if retry_reason is not None:
            lines += [
                "The previous answer could not be used"
                + (f" ({retry_reason.strip().splitlines()[0]})" if retry_reason.strip() else "")
                + "; here is a corrected one.",
                "",
            ]
        lines.append(
            f"Analysis of {task.id} (iteration {iteration}, sample {sample}, seed {self.seed}). "
            f"The source state has {d} dimensions. The state revision adds {len(feats)} "
            "features built from the per-dimension descriptions:"
        )
        for f in feats:
            lines.append(f"- {f.name} ({f.category}): {f.description}.")
        if view is not None:
            lines.append("")
            if view.best is not None and view.signal == "spectral":
                lines.append(
                    f"In the last iteration candidate {view.best} ({view.best_score:.4g}) had "
                    f"the smoothest critic among the better half (spectral-norm bound "
                    f"{view.spectral[view.best]:.3g}); its features are kept."
                )
            elif view.best is not None:
                lines.append(
                    f"In the last iteration candidate {view.best} scored best "
                    f"({view.best_score:.4g}); its features are kept"
                    + (
                        " where their Lipschitz constants were moderate."
                        if view.signal == "lipschitz"
                        else "."
                    )
                )
            if view.dropped and view.signal == "spectral":
                lines.append(
                    "The roughest critic (largest spectral-norm bound) came with "
                    + ", ".join(view.dropped)
                    + ": dropped."
                )
            elif view.dropped:
                worst = ", ".join(f"{n} ({view.constants[n]:.3g})" for n in view.dropped)
                them = "them, so they are" if len(view.dropped) > 1 else "it, so it is"
                lines.append(
                    f"The largest Lipschitz constants with the reward were on {worst}: the "
                    f"reward changes abruptly along {them} dropped."
                )
        terms = " and ".join(f"{n} (weight {c:g})" for n, c in reward)
        lines += [
            "",
            f"The intrinsic reward uses {terms}, the extra dims that follow the task's "
            f"objective, clipped to [-{REWARD_CLIP:g}, {REWARD_CLIP:g}].",
            "",
            "```python",
            self.code(task, feats, reward),
            "```",
            "",
        ]
        return "\n".join(lines)

    def code(self, task: Any, feats: list[Feature], reward: list[tuple[str, float]]) -> str:
        """The python source of one answer (``revise_state`` and ``intrinsic_reward``)."""
        return write_code(task, feats, reward)

    def analysis(self, task: Any, feedback: list[dict[str, Any]]) -> str:
        """A chain-of-thought-style analysis of the last iteration's numbers."""
        return f"{OFFLINE_MARKER}\n\n{analysis_text(task, feedback)}"

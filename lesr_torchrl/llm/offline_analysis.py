"""What the offline proposer reads in the feedback, and the analysis it writes.

:func:`read_feedback` takes the last iteration's candidates, as the prompt shows them
(see ``lesr_torchrl.search.visible_feedback``), and decides what to build on: with
Lipschitz constants, the feature with the largest constant (mean over the candidates
that had it) and those within a factor 2 of it are dropped (at most a third of the
features seen) and the best-scoring candidate's other features kept; with spectral
norms instead (LESR(SN)), the candidate with the smoothest critic among the
better-scoring half is built on and the features only the roughest critic's candidate
used are dropped; with scores alone (w/o LC), the best candidate's features are kept
and none dropped. :func:`analysis_text` is the chain-of-thought-style analysis of
those numbers.
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lesr_torchrl.codegen.features import features_in_code

__all__ = ["FeedbackView", "analysis_text", "candidate_features", "finite", "read_feedback"]

_DROP_RATIO = 0.5  # a feature within 2x of the worst constant is dropped with it


def candidate_features(cand: dict[str, Any]) -> list[str]:
    if cand.get("features"):
        return [str(n) for n in cand["features"]]
    found = features_in_code(str(cand.get("code", "")))
    if found:
        return found
    names = list(cand.get("lipschitz_names") or [])
    d = int(cand.get("source_dim", 0) or 0)
    return [str(n) for n in names[d:]]


def finite(x: Any) -> float | None:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


@dataclass
class FeedbackView:
    """What the proposer takes from the last iteration's candidates."""

    best: int | None  # index of the best candidate
    best_score: float | None
    kept: list[str]  # the best candidate's features that are not dropped
    dropped: list[str]  # features with the worst (largest) constants
    constants: dict[str, float]  # mean constant per feature name
    source_worst: list[tuple[str, float]]  # source dims with the largest constants
    signal: str = "lipschitz"  # what chose kept/dropped: lipschitz, spectral or score
    spectral: dict[int, float] = field(default_factory=dict)  # candidate -> critic bound


def read_feedback(feedback: list[dict[str, Any]] | None) -> FeedbackView | None:
    if not feedback:
        return None
    sums: dict[str, list[float]] = defaultdict(list)
    source: dict[str, list[float]] = defaultdict(list)
    best, best_rank = None, None
    for k, cand in enumerate(feedback):
        status = cand.get("status", "ok")
        score = finite(cand.get("score"))
        # A race's stopped candidates were judged worse at their rung: the one
        # trained furthest ranks first, then the score.
        rank = (_reach(cand), score)
        if status == "ok" and score is not None and (best_rank is None or rank > best_rank):
            best, best_rank = k, rank
        lip = cand.get("lipschitz")
        if lip is None:
            continue
        lip = list(np.asarray(lip, dtype=np.float64).ravel())
        d = int(cand.get("source_dim", 0) or 0)
        names = list(cand.get("lipschitz_names") or [])
        for j, fname in enumerate(candidate_features(cand)):
            if d + j < len(lip) and finite(lip[d + j]) is not None:
                sums[fname].append(float(lip[d + j]))
        for i in range(min(d, len(lip))):
            if finite(lip[i]) is not None:
                source[names[i] if i < len(names) else f"s[{i}]"].append(float(lip[i]))
    if not sums:
        view = _spectral_view(feedback)
        if view is not None:
            return view
    constants = {n: float(np.mean(v)) for n, v in sums.items()}
    ranked = sorted(constants, key=lambda n: (-constants[n], n))
    # The worst feature, and those nearly as bad (at least half its constant), at
    # most a third of the features seen: enough room is left to build on.
    dropped = [n for n in ranked if constants[n] >= _DROP_RATIO * constants[ranked[0]]][
        : max(1, len(ranked) // 3)
    ]
    kept = []
    if best is not None:
        kept = [n for n in candidate_features(feedback[best]) if n not in dropped]
    src = sorted(((n, float(np.mean(v))) for n, v in source.items()), key=lambda t: -t[1])
    signal = "lipschitz" if constants else "score"
    best_score = None if best_rank is None else best_rank[1]
    return FeedbackView(best, best_score, kept, dropped, constants, src[:3], signal)


def _reach(cand: dict[str, Any]) -> int:
    """How far a candidate trained (its ``steps``; 0 when not told)."""
    steps = cand.get("steps")
    return int(steps) if isinstance(steps, int | float) and finite(steps) is not None else 0


def _spectral_view(feedback: list[dict[str, Any]]) -> FeedbackView | None:
    """Kept/dropped from the critics' spectral-norm bounds (no per-dim constants)."""
    bounds = {
        k: b
        for k, c in enumerate(feedback)
        if c.get("status", "ok") == "ok"
        and finite(c.get("score")) is not None
        and (b := finite(c.get("spectral_norm"))) is not None
    }
    if not bounds:
        return None
    # the better-scoring half (at least one), then the smoothest critic among them
    by_score = sorted(bounds, key=lambda k: (-_reach(feedback[k]), -float(feedback[k]["score"])))
    good = by_score[: max(1, (len(by_score) + 1) // 2)]
    base = min(good, key=lambda k: (bounds[k], k))
    roughest = max(bounds, key=lambda k: (bounds[k], -k))
    kept = candidate_features(feedback[base])
    seen = {n for k in bounds for n in candidate_features(feedback[k])}
    dropped = []
    if roughest != base:
        dropped = [n for n in candidate_features(feedback[roughest]) if n not in kept]
        dropped = dropped[: max(1, len(seen) // 3)]
    score = float(feedback[base]["score"])
    return FeedbackView(base, score, kept, dropped, {}, [], "spectral", bounds)


def analysis_text(task: Any, feedback: list[dict[str, Any]]) -> str:
    """The analysis of the last iteration's numbers, one line per candidate then the
    conclusions (the proposer puts its marker above it).

    Examples:
        >>> from lesr_torchrl.tasks import get_task
        >>> analysis_text(get_task("Swimmer-v5"), [])
        'No candidate results for Swimmer-v5 were given, so there is nothing to analyse.\\n'
    """
    lines: list[str] = []
    if not feedback:
        lines.append(
            f"No candidate results for {task.id} were given, so there is nothing to analyse."
        )
        return "\n".join(lines) + "\n"
    view = read_feedback(feedback)
    lines.append(f"Let's think step by step about the {len(feedback)} candidates on {task.id}.")
    for k, cand in enumerate(feedback):
        status = cand.get("status", "ok")
        score = finite(cand.get("score"))
        head = (
            f"Candidate {k}: "
            + (f"score {score:.4g}" if score is not None else "no score")
            + ("" if status == "ok" else f", status {status}")
        )
        lip = cand.get("lipschitz")
        if lip is not None and len(lip):
            arr = np.asarray(lip, dtype=np.float64).ravel()
            names = list(cand.get("lipschitz_names") or [])
            d = int(cand.get("source_dim", 0) or 0)
            feats = candidate_features(cand)
            labels = [
                names[i]
                if i < len(names) and i < d
                else (feats[i - d] if 0 <= i - d < len(feats) else f"dim {i}")
                for i in range(arr.size)
            ]
            ok = np.isfinite(arr)
            if ok.any():
                top = np.argsort(np.where(ok, -arr, np.inf))[:3]
                worst = ", ".join(f"{labels[i]} ({arr[i]:.3g})" for i in top if ok[i])
                head += f"; largest Lipschitz constants: {worst}"
        bound = finite(cand.get("spectral_norm"))
        if bound is not None:
            head += f"; critic spectral-norm bound {bound:.3g}"
        err = str(cand.get("error", "") or "").strip()
        if err:
            head += f"; error: {err.splitlines()[0][:160]}"
        lines.append(head + ".")
    lines.append("")
    if view is not None and view.best is not None and view.signal == "spectral":
        lines.append(
            f"Candidate {view.best} ({view.best_score:.4g}) has the smoothest critic among "
            "the better-scoring half. Its features "
            + (", ".join(view.kept) if view.kept else "(none that can be kept)")
            + " should be kept."
        )
    elif view is not None and view.best is not None:
        lines.append(
            f"Candidate {view.best} performed best ({view.best_score:.4g}). Its features "
            + (", ".join(view.kept) if view.kept else "(none that can be kept)")
            + " should be kept."
        )
    else:
        lines.append("No candidate finished with a score; simpler features are safer.")
    if view is not None and view.dropped and view.signal == "spectral":
        lines.append(
            "The roughest critic came with " + ", ".join(view.dropped) + ": drop them next time."
        )
    elif view is not None and view.dropped:
        many = len(view.dropped) > 1
        lines.append(
            (
                "The features with the largest Lipschitz constants, "
                if many
                else "The feature with the largest Lipschitz constant, "
            )
            + ", ".join(f"{n} ({view.constants[n]:.3g})" for n in view.dropped)
            + (", make" if many else ", makes")
            + " the reward mapping least smooth: drop "
            + ("them" if many else "it")
            + " next time."
        )
    if view is not None and view.source_worst:
        lines.append(
            "Among the source dims the reward is least smooth along "
            + ", ".join(f"{n} ({c:.3g})" for n, c in view.source_worst)
            + "; features that smooth these dims (trigonometric or squared terms) may help."
        )
    lines.append(
        "Suggestion: keep the best candidate's smooth features, drop the worst ones, and "
        "build the intrinsic reward on the task's objective."
    )
    return "\n".join(lines) + "\n"

"""The offline proposer: answers LESR requests without any LLM or network.

It writes answers in the form an LLM does (a short prose analysis and one
```` ```python ```` block defining ``revise_state`` and ``intrinsic_reward``), built
from the task's per-dimension metadata (:class:`~lesr_torchrl.tasks.StateDim` kind
tags, groups and goal pairs). Every answer starts with :data:`OFFLINE_MARKER`, so
no report can pass it off as an LLM's work.

How it chooses:

- :func:`feature_catalogue` lists every feature it knows for a task, each with a
  ``name`` and a ``category`` (:data:`FEATURE_CATEGORIES`): sin/cos of angles,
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
- with ``meta["feedback"]`` (the last iteration's candidates, as the prompt shows
  them: see ``lesr_torchrl.search.visible_feedback``) it drops the feature with the
  largest Lipschitz constant (mean over the candidates that had it) and those
  within a factor 2 of it (at most a third of the features seen), and keeps the
  other features of the best-scoring candidate. Given spectral norms instead
  (LESR(SN)), it builds on the candidate with the smoothest critic (smallest
  bound) among the better-scoring half and drops the features only the roughest
  critic's candidate used; given scores alone (w/o LC), it keeps the best
  candidate's features and drops none;
- ``kind="analysis"`` gets a chain-of-thought-style analysis of the feedback
  numbers, ``kind="retry"`` a corrected answer.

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

import math
import os
import re
import zlib
from collections import defaultdict
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lesr_torchrl.llm._common import BaseLLM
from lesr_torchrl.llm.base import Completion, PermanentLLMError, Request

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

#: Feature categories, in the order answers list them.
FEATURE_CATEGORIES = (
    "trigonometric",  # sin / cos of an angle
    "relative_angle",  # difference of adjacent joint angles, or left minus right
    "velocity_squared",  # a squared velocity, a speed, a sum of squares
    "angular_velocity_squared",  # summed squared angular velocities
    "kinetic_energy",  # 0.5 * sum of squared linear and angular velocities
    "posture",  # height, uprightness
    "forward_progress",  # forward velocity, alone or weighted by uprightness
    "goal_distance",  # distance between a body and its target
    "goal_direction",  # offset and unit vector towards the target, per axis
    "gripper",  # gripper opening
)

_CODE_TAG = "# lesr-features:"
_INLINE_TAG = re.compile(r"#\s*updated_s\[(\d+)\]:\s*([A-Za-z_][A-Za-z0-9_]*)")
_REWARD_CLIP = 100.0  # |intrinsic reward| <= 100: the checker's bound
_DROP_RATIO = 0.5  # a feature within 2x of the worst constant is dropped with it
_MAX_FEATURES = 14  # an answer's extra dims; the paper's answers add 3 to 12


@dataclass(frozen=True)
class Feature:
    """One feature the offline proposer can add to the state.

    Args:
        name: identifier, unique within a task's catalogue (also the name the
            answer's ``# lesr-features:`` line gives it).
        category: one of :data:`FEATURE_CATEGORIES`.
        expr: a numpy expression of ``s`` (indexed ``s[..., i]``) giving one number
            per state.
        uses: the source dims it reads.
        description: one line for the answer's prose.
        role: what an intrinsic reward can use it for: ``"progress"``,
            ``"goal_distance"``, ``"final_goal_distance"``, ``"height"``, ``"split"``
            or ``""``.
    """

    name: str
    category: str
    expr: str
    uses: tuple[int, ...]
    description: str
    role: str = ""


def _idx(indices: tuple[int, ...] | list[int]) -> str:
    return "[" + ", ".join(str(i) for i in indices) + "]"


def _sum_sq(indices: tuple[int, ...]) -> str:
    if len(indices) == 1:
        return f"s[..., {indices[0]}] ** 2"
    return f"np.sum(s[..., {_idx(indices)}] ** 2, axis=-1)"


def _distance(pos: tuple[int, ...], goal: tuple[int, ...]) -> str:
    return f"np.sqrt(np.sum((s[..., {_idx(goal)}] - s[..., {_idx(pos)}]) ** 2, axis=-1))"


def _stem(name: str) -> str:
    for suffix in ("_angle", "_pos", "_xy", "_x", "_y", "_z"):
        if name.endswith(suffix):
            return name[: -len(suffix)]
    return name


def feature_catalogue(task: Any) -> tuple[Feature, ...]:
    """Every feature the offline proposer knows for ``task``, in category order.

    Args:
        task: a :class:`~lesr_torchrl.tasks.Task`.

    Examples:
        >>> from lesr_torchrl.tasks import get_task
        >>> cat = feature_catalogue(get_task("Swimmer-v5"))
        >>> [f.name for f in cat if f.category == "trigonometric"][:2]
        ['cos_tip_angle', 'sin_tip_angle']
        >>> [f.name for f in cat if f.role == "progress"]
        ['forward_velocity', 'forward_velocity_upright']
    """
    dims = task.dims
    groups = task.groups()
    out: list[Feature] = []

    def add(*args: Any, **kwargs: Any) -> None:
        out.append(Feature(*args, **kwargs))

    def has(d: Any, *kinds: str) -> bool:
        return all(k in d.kinds for k in kinds)

    angles = [d for d in dims if has(d, "angle") and "quaternion" not in d.kinds]
    for d in angles:
        add(
            f"cos_{d.name}",
            "trigonometric",
            f"np.cos(s[..., {d.index}])",
            (d.index,),
            f"cos of {d.name}: the angle without its wrap-around jump",
        )
        add(
            f"sin_{d.name}",
            "trigonometric",
            f"np.sin(s[..., {d.index}])",
            (d.index,),
            f"sin of {d.name}",
        )

    joints = [d for d in angles if has(d, "joint")]
    for a, b in zip(joints, joints[1:], strict=False):
        if b.index == a.index + 1:
            add(
                f"rel_{_stem(a.name)}_{_stem(b.name)}",
                "relative_angle",
                f"s[..., {b.index}] - s[..., {a.index}]",
                (a.index, b.index),
                f"relative angle between {a.name} and {b.name}",
            )
    by_name = {d.name: d for d in angles}
    for d in angles:
        if "right" in d.name:
            other = by_name.get(d.name.replace("right", "left"))
            if other is not None:
                # The absolute difference: how far apart the two sides are, whichever
                # leads (the split the legs-apart task rewards, for the thighs).
                role = "split" if "thigh" in d.name else ""
                add(
                    f"lr_split_{_stem(d.name).replace('_right', '').replace('right', '')}",
                    "relative_angle",
                    f"np.abs(s[..., {d.index}] - s[..., {other.index}])",
                    (d.index, other.index),
                    f"|{d.name} - {other.name}| (left/right split)",
                    role=role,
                )

    linear = [d for d in dims if has(d, "velocity") and "gripper" not in d.kinds]
    for d in linear:
        add(
            f"{d.name}_sq",
            "velocity_squared",
            f"s[..., {d.index}] ** 2",
            (d.index,),
            f"squared {d.name}",
        )
    for gname, idx in groups.items():
        if len(idx) > 1 and all(has(dims[i], "velocity") for i in idx):
            add(
                f"{gname}_speed",
                "velocity_squared",
                f"np.sqrt({_sum_sq(idx)})",
                idx,
                f"speed of {gname} (norm of its velocity vector)",
            )
    lin_idx = tuple(d.index for d in linear)
    if len(lin_idx) > 1:
        add(
            "sum_sq_velocity",
            "velocity_squared",
            _sum_sq(lin_idx),
            lin_idx,
            "sum of the squared linear velocities",
        )

    angular = [d for d in dims if has(d, "angular_velocity")]
    joint_w = tuple(d.index for d in angular if has(d, "joint"))
    body_w = tuple(d.index for d in angular if not has(d, "joint"))
    if joint_w:
        add(
            "sum_sq_joint_angular_velocity",
            "angular_velocity_squared",
            _sum_sq(joint_w),
            joint_w,
            "sum of the squared joint angular velocities",
        )
    if body_w:
        add(
            "sum_sq_body_angular_velocity",
            "angular_velocity_squared",
            _sum_sq(body_w),
            body_w,
            "sum of the squared body angular velocities",
        )
    all_v = lin_idx + tuple(d.index for d in angular)
    if lin_idx and angular:
        add(
            "kinetic_energy",
            "kinetic_energy",
            f"0.5 * {_sum_sq(all_v)}",
            all_v,
            "kinetic-energy-like term: half the sum of all squared velocities",
        )

    upright_expr = ""
    for gname, idx in groups.items():
        if len(idx) == 4 and all(has(dims[i], "quaternion") for i in idx):
            _, qx, qy, _ = idx
            upright_expr = f"(1.0 - 2.0 * (s[..., {qx}] ** 2 + s[..., {qy}] ** 2))"
            add(
                f"{gname}_upright",
                "posture",
                upright_expr,
                (qx, qy),
                f"uprightness from {gname}: the torso z axis projected on the world z axis",
            )
            break
    body_angles = [d for d in angles if not has(d, "joint") and not has(d, "orientation")]
    for d in dims:
        if has(d, "height") and not d.group:
            add(
                f"{d.name}_height",
                "posture",
                f"s[..., {d.index}]",
                (d.index,),
                f"height {d.name}",
                role="height",
            )

    for d in dims:
        if has(d, "forward_velocity"):
            add(
                "forward_velocity",
                "forward_progress",
                f"s[..., {d.index}]",
                (d.index,),
                f"forward velocity ({d.name}), the progress the task rewards",
                role="progress",
            )
            if upright_expr:
                add(
                    "forward_velocity_upright",
                    "forward_progress",
                    f"s[..., {d.index}] * {upright_expr}",
                    (d.index,),
                    "forward velocity weighted by uprightness",
                    role="progress",
                )
            elif body_angles:
                a = body_angles[0]
                add(
                    "forward_velocity_upright",
                    "forward_progress",
                    f"s[..., {d.index}] * np.cos(s[..., {a.index}])",
                    (d.index, a.index),
                    f"forward velocity weighted by cos({a.name})",
                    role="progress",
                )
            break

    pairs = task.pairs()
    group_of = {v: k for k, v in groups.items()}
    for n, (pos, goal) in enumerate(pairs):
        pname, gname = group_of.get(pos, "body"), group_of.get(goal, "goal")
        tag = f"{_stem(pname)}_to_{_stem(gname)}"
        role = "final_goal_distance" if n == len(pairs) - 1 else "goal_distance"
        dist = _distance(pos, goal)
        add(
            f"dist_{tag}",
            "goal_distance",
            dist,
            pos + goal,
            f"distance from {pname} to {gname}",
            role=role,
        )
        for axis, (p, g) in enumerate(zip(pos, goal, strict=True)):
            label = "xyz"[axis] if len(pos) <= 3 else str(axis)
            add(
                f"offset_{tag}_{label}",
                "goal_direction",
                f"s[..., {g}] - s[..., {p}]",
                (p, g),
                f"{label} offset from {pname} to {gname}",
            )
            add(
                f"dir_{tag}_{label}",
                "goal_direction",
                f"(s[..., {g}] - s[..., {p}]) / ({dist} + 1e-6)",
                (p, g),
                f"{label} component of the unit vector from {pname} to {gname}",
            )
    paired = {i for pos, goal in pairs for i in pos + goal}
    for gname, idx in groups.items():
        if all(has(dims[i], "relative_position") for i in idx) and not paired & set(idx):
            role = "" if pairs else "final_goal_distance"
            add(
                f"norm_{gname}",
                "goal_distance",
                f"np.sqrt({_sum_sq(idx)})",
                idx,
                f"length of the offset {gname}",
                role=role,
            )

    finger = tuple(d.index for d in dims if has(d, "gripper") and not has(d, "velocity"))
    if finger:
        terms = " + ".join(f"s[..., {i}]" for i in finger)
        add(
            "gripper_width",
            "gripper",
            terms if len(finger) > 1 else f"1.0 * {terms}",
            finger,
            "gripper opening (sum of the finger positions)",
        )

    seen = set()
    for f in out:
        if f.name in seen:
            raise ValueError(f"task {task.id!r}: two offline features named {f.name!r}")
        seen.add(f.name)
    order = {c: i for i, c in enumerate(FEATURE_CATEGORIES)}
    return tuple(sorted(out, key=lambda f: order[f.category]))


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
        if line.startswith(_CODE_TAG):
            return [n.strip() for n in line[len(_CODE_TAG) :].split(",") if n.strip()]
    found = sorted((int(i), n) for i, n in _INLINE_TAG.findall(code))
    return [n for _, n in found]


def _candidate_features(cand: dict[str, Any]) -> list[str]:
    if cand.get("features"):
        return [str(n) for n in cand["features"]]
    found = features_in_code(str(cand.get("code", "")))
    if found:
        return found
    names = list(cand.get("lipschitz_names") or [])
    d = int(cand.get("source_dim", 0) or 0)
    return [str(n) for n in names[d:]]


def _finite(x: Any) -> float | None:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


@dataclass
class _FeedbackView:
    """What the proposer takes from the last iteration's candidates."""

    best: int | None  # index of the best candidate
    best_score: float | None
    kept: list[str]  # the best candidate's features that are not dropped
    dropped: list[str]  # features with the worst (largest) constants
    constants: dict[str, float]  # mean constant per feature name
    source_worst: list[tuple[str, float]]  # source dims with the largest constants
    signal: str = "lipschitz"  # what chose kept/dropped: lipschitz, spectral or score
    spectral: dict[int, float] = field(default_factory=dict)  # candidate -> critic bound


def _read_feedback(feedback: list[dict[str, Any]] | None) -> _FeedbackView | None:
    if not feedback:
        return None
    sums: dict[str, list[float]] = defaultdict(list)
    source: dict[str, list[float]] = defaultdict(list)
    best, best_score = None, None
    for k, cand in enumerate(feedback):
        status = cand.get("status", "ok")
        score = _finite(cand.get("score"))
        if status == "ok" and score is not None and (best_score is None or score > best_score):
            best, best_score = k, score
        lip = cand.get("lipschitz")
        if lip is None:
            continue
        lip = list(np.asarray(lip, dtype=np.float64).ravel())
        d = int(cand.get("source_dim", 0) or 0)
        names = list(cand.get("lipschitz_names") or [])
        for j, fname in enumerate(_candidate_features(cand)):
            if d + j < len(lip) and _finite(lip[d + j]) is not None:
                sums[fname].append(float(lip[d + j]))
        for i in range(min(d, len(lip))):
            if _finite(lip[i]) is not None:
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
        kept = [n for n in _candidate_features(feedback[best]) if n not in dropped]
    src = sorted(((n, float(np.mean(v))) for n, v in source.items()), key=lambda t: -t[1])
    signal = "lipschitz" if constants else "score"
    return _FeedbackView(best, best_score, kept, dropped, constants, src[:3], signal)


def _spectral_view(feedback: list[dict[str, Any]]) -> _FeedbackView | None:
    """Kept/dropped from the critics' spectral-norm bounds (no per-dim constants)."""
    bounds = {
        k: b
        for k, c in enumerate(feedback)
        if c.get("status", "ok") == "ok"
        and _finite(c.get("score")) is not None
        and (b := _finite(c.get("spectral_norm"))) is not None
    }
    if not bounds:
        return None
    # the better-scoring half (at least one), then the smoothest critic among them
    by_score = sorted(bounds, key=lambda k: -float(feedback[k]["score"]))
    good = by_score[: max(1, (len(by_score) + 1) // 2)]
    base = min(good, key=lambda k: (bounds[k], k))
    roughest = max(bounds, key=lambda k: (bounds[k], -k))
    kept = _candidate_features(feedback[base])
    seen = {n for k in bounds for n in _candidate_features(feedback[k])}
    dropped = []
    if roughest != base:
        dropped = [n for n in _candidate_features(feedback[roughest]) if n not in kept]
        dropped = dropped[: max(1, len(seen) // 3)]
    score = float(feedback[base]["score"])
    return _FeedbackView(base, score, kept, dropped, {}, [], "spectral", bounds)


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
        task: the task to answer for when a request's meta names none.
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
        meta = request.meta
        if meta.get("task") is not None:
            return meta["task"]
        if meta.get("task_id"):
            from lesr_torchrl.tasks import get_task

            return get_task(str(meta["task_id"]))
        if self.task is not None:
            return self.task
        raise PermanentLLMError(
            "the offline proposer needs the task: build requests with meta['task_id'] "
            "(the prompt builders do) or pass task= to the proposer"
        )

    # -- answering -------------------------------------------------------------
    def _complete(self, request: Request) -> Completion:
        task = self._task(request)
        kind = str(request.meta.get("kind", "propose"))
        if kind == "analysis":
            text = self.analysis(task, request.meta.get("feedback") or [])
        else:
            text = self.propose(
                task,
                iteration=int(request.meta.get("iteration", 0)),
                sample=int(request.meta.get("sample", 0)),
                feedback=request.meta.get("feedback"),
                retry_reason=(
                    str(request.meta.get("error") or request.meta.get("reason") or "")
                    if kind == "retry"
                    else None
                ),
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
        view = _read_feedback(feedback)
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
        view = _read_feedback(feedback)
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
            f"objective, clipped to [-{_REWARD_CLIP:g}, {_REWARD_CLIP:g}].",
            "",
            "```python",
            self.code(task, feats, reward),
            "```",
            "",
        ]
        return "\n".join(lines)

    def code(self, task: Any, feats: list[Feature], reward: list[tuple[str, float]]) -> str:
        """The python source of one answer (``revise_state`` and ``intrinsic_reward``)."""
        d = task.source_dim
        pos = {f.name: d + j for j, f in enumerate(feats)}
        feature_lines = [f"        {f.expr},  # updated_s[{pos[f.name]}]: {f.name}" for f in feats]
        parts = []
        for n, c in reward:
            term = f"{abs(c)!r} * u[..., {pos[n]}]"
            sign = ("-" if c < 0 else "") if not parts else ("- " if c < 0 else "+ ")
            parts.append(sign + term)
        expr = " ".join(parts) or "0.0"
        return "\n".join(
            [
                "import numpy as np",
                "",
                f"{_CODE_TAG} {', '.join(f.name for f in feats)}",
                "",
                "",
                "def revise_state(s):",
                "    s = np.asarray(s, dtype=np.float64)",
                "    features = [",
                *feature_lines,
                "    ]",
                "    return np.concatenate([s, np.stack(features, axis=-1)], axis=-1)",
                "",
                "",
                "def intrinsic_reward(updated_s):",
                "    u = np.asarray(updated_s, dtype=np.float64)",
                f"    reward = {expr}",
                f"    reward = np.clip(np.nan_to_num(reward, nan=0.0, posinf={_REWARD_CLIP!r}, "
                f"neginf=-{_REWARD_CLIP!r}), -{_REWARD_CLIP!r}, {_REWARD_CLIP!r})",
                "    return reward if np.ndim(reward) else float(reward)",
            ]
        )

    def analysis(self, task: Any, feedback: list[dict[str, Any]]) -> str:
        """A chain-of-thought-style analysis of the last iteration's numbers."""
        lines = [OFFLINE_MARKER, ""]
        if not feedback:
            lines.append(
                f"No candidate results for {task.id} were given, so there is nothing to analyse."
            )
            return "\n".join(lines) + "\n"
        view = _read_feedback(feedback)
        lines.append(f"Let's think step by step about the {len(feedback)} candidates on {task.id}.")
        for k, cand in enumerate(feedback):
            status = cand.get("status", "ok")
            score = _finite(cand.get("score"))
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
                feats = _candidate_features(cand)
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
            bound = _finite(cand.get("spectral_norm"))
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
                "The roughest critic came with "
                + ", ".join(view.dropped)
                + ": drop them next time."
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

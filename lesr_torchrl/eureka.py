"""The EUREKA-style baseline: the LLM writes only a reward function.

The paper compares LESR with EUREKA (Ma et al., 2023), which asks an LLM for a dense
reward function from the task description, trains on that reward alone and feeds
back the statistics of each reward component. This module holds the pieces that
make that baseline run through the same checker, transforms and training as LESR:

1. :func:`eureka_initial_prompt` and :func:`eureka_feedback_prompt` build the
   prompts (``templates/eureka_initial.txt`` and ``templates/eureka_feedback.txt``,
   filled by :func:`lesr_torchrl.prompts.builders.task_fields`);
   :func:`eureka_retry_prompt` answers a rejected reward function.
2. The answer defines ``compute_reward(s) -> (total, {component: value})``.
   :func:`eureka_answer_to_pair` turns it into an ordinary LESR pair: an identity
   ``revise_state`` (no extra features) and an ``intrinsic_reward`` returning the
   total. Trained with ``mode=EUREKA_MODE`` (``"intrinsic_only"``) and
   ``intrinsic_weight=EUREKA_INTRINSIC_WEIGHT`` (1.0) the agent learns from the LLM's
   reward alone, as in EUREKA, and is scored on the task's own measure.
3. :func:`component_statistics` computes each component's mean, std, min and max
   over a batch of states, the numbers the feedback prompt reports.
4. :func:`offline_reward_answer` writes a reward function from the task's dimension
   tags without an LLM, and :class:`OfflineRewardWriter` answers requests with it,
   so the baseline runs offline (as the offline proposer does for LESR).

The search drives all of it through
:class:`lesr_torchrl.search.methods.EurekaMethod`.

Generated code runs only where LESR code runs: :func:`component_statistics` loads
the code with the codegen's restricted loader, so call it in a worker (the same
executor that trains the candidate), never in the search driver.

Examples:
    >>> from lesr_torchrl.eureka import eureka_answer_to_pair
    >>> answer = '''```python
    ... import numpy as np
    ... def compute_reward(s):
    ...     forward = float(s[3])
    ...     return forward, {"forward": forward}
    ... ```'''
    >>> code = eureka_answer_to_pair(answer)
    >>> "def revise_state" in code and "def intrinsic_reward" in code
    True
"""

from __future__ import annotations

import ast
import math
import re
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from string import Template
from typing import Any

import numpy as np

from lesr_torchrl.codegen.types import CodeRejected
from lesr_torchrl.prompts.builders import read_template, task_fields
from lesr_torchrl.tasks.base import Task

__all__ = [
    "EUREKA_INTRINSIC_WEIGHT",
    "EUREKA_MODE",
    "REWARD_FUNCTION",
    "RewardCodeRejected",
    "component_statistics",
    "eureka_answer_to_pair",
    "eureka_feedback_prompt",
    "eureka_initial_prompt",
    "eureka_retry_prompt",
    "extract_reward_code",
]

# The transforms mode that trains on the LLM's reward alone (no extrinsic reward,
# policy reads the source state since the pair adds no features).
EUREKA_MODE = "intrinsic_only"
# EUREKA trains on its reward unscaled; LESR's w (0.02 / 0.2) scales a bonus, not
# the whole training signal.
EUREKA_INTRINSIC_WEIGHT = 1.0
# The function the LLM writes.
REWARD_FUNCTION = "compute_reward"

_STATS = ("mean", "std", "min", "max")
_FENCE = re.compile(r"```[ \t]*([A-Za-z0-9_+-]*)[ \t]*\n(.*?)```", re.S)

# Appended to the pair so the checker, the transforms and the training see an
# ordinary LESR pair. Names avoid a leading underscore: the restricted loader
# refuses them.
_PAIR_SUFFIX = '''

def revise_state(s):
    """Identity: the EUREKA-style baseline adds no features."""
    return np.asarray(s, dtype=np.float64).copy()


def intrinsic_reward(updated_s):
    """The total of compute_reward, the only training reward of this baseline."""
    eureka_result = compute_reward(updated_s)
    return float(eureka_result[0])
'''


class RewardCodeRejected(CodeRejected):
    """An answer has no usable ``compute_reward``. ``reason`` is written for the LLM.

    A :class:`~lesr_torchrl.codegen.types.CodeRejected`, so the search answers it
    like any rejected pair.

    Args:
        reason: what is wrong, fed back verbatim when the answer is asked again.
        stage: ``"extract"`` (no usable function in the answer) or ``"validate"``
            (it failed on a state).
        lineno: 1-based line, when known.
    """

    def __init__(self, reason: str, stage: str = "extract", lineno: int | None = None):
        super().__init__(reason, stage, lineno)


# ----------------------------------------------------------------------------- prompts


def eureka_initial_prompt(task: Task, *, template_dir: str | Path | None = None) -> str:
    """The first prompt: task description and state details, asking for a reward.

    Our own text. Its structure follows EUREKA's prompts (Ma et al., 2023,
    arXiv:2310.12931, appendix "Prompts"): the environment context first, then the
    reward signature with a ``components`` dict, then formatting rules and tips.

    Args:
        task: the task.
        template_dir: folder holding ``eureka_initial.txt``; default
            ``$LESR_PROMPT_DIR`` if set, else the package's templates.

    Returns:
        The prompt text.

    Examples:
        >>> from lesr_torchrl.tasks import get_task
        >>> prompt = eureka_initial_prompt(get_task("Swimmer-v5"))
        >>> "compute_reward" in prompt and "with 8 dimensions" in prompt
        True
    """
    template = Template(read_template("eureka_initial.txt", template_dir))
    return template.substitute(task_fields(task, style="reward"))


def eureka_feedback_prompt(
    task: Task,
    candidates: Sequence[Mapping[str, Any]],
    *,
    state_source: str = "the states of random-policy rollouts",
    template_dir: str | Path | None = None,
) -> str:
    """The next round's prompt: every candidate's score and component statistics.

    EUREKA's "reward reflection" (Ma et al., 2023): the policy's task score and, per
    reward component, summary statistics of its values, followed by advice on how to
    read them and the best reward so far to improve on.

    Args:
        task: the task.
        candidates: one dict per reward function of the last round with ``code``
            (the ``compute_reward`` source or the converted pair), ``score``,
            ``status`` (``"ok"`` or a failure), ``error`` (text, on failure) and
            ``components`` (from :func:`component_statistics`; may be empty). The
            highest-scoring one is shown again as the reward to improve on; pass
            the best candidate of earlier rounds along to keep it in view.
        state_source: where the statistics' states came from, as a phrase.
        template_dir: folder holding ``eureka_feedback.txt``.

    Returns:
        The prompt text.

    Examples:
        >>> from lesr_torchrl.tasks import get_task
        >>> cand = {"code": "def compute_reward(s):\\n    return 1.0, {'a': 1.0}",
        ...         "score": 12.5, "status": "ok",
        ...         "components": {"a": {"mean": 1.0, "std": 0.0, "min": 1.0, "max": 1.0}}}
        >>> text = eureka_feedback_prompt(get_task("Swimmer-v5"), [cand])
        >>> "12.5" in text and "a: mean 1" in text
        True
    """
    if not candidates:
        raise ValueError("eureka_feedback_prompt needs at least one candidate of the last round")
    blocks = [_candidate_block(i, c) for i, c in enumerate(candidates)]
    ranked = [c for c in candidates if _finite(c.get("score"))]
    best = max(ranked, key=lambda c: float(c["score"])) if ranked else candidates[0]
    fields = task_fields(task, style="reward")
    fields.update(
        sample_count=len(candidates),
        state_source=state_source,
        results="\n\n".join(blocks),
        best_score=_num(best.get("score")),
        best_code=reward_source(str(best.get("code", ""))).strip(),
    )
    return Template(read_template("eureka_feedback.txt", template_dir)).substitute(fields)


# The follow-up to a rejected reward function.
_RETRY = """Your previous answer could not be used:
{reason}

Please answer again with one corrected ```python code block that defines
`compute_reward(s)`. Only `numpy` and `math` may be imported. `s` is the
{total_dim}-dimensional NumPy state; return a tuple `(total, components)` where
`total` is one finite float and `components` a dict mapping each term's name to its
finite float value."""


def eureka_retry_prompt(task: Task, reason: str) -> str:
    """The follow-up message when a reward function is rejected: the reason, quoted.

    Examples:
        >>> from lesr_torchrl.tasks import get_task
        >>> text = eureka_retry_prompt(get_task("Swimmer-v5"), "no code block")
        >>> "> no code block" in text and "8-dimensional" in text
        True
    """
    quoted = "\n".join(f"> {line}" for line in reason.strip().splitlines())
    return _RETRY.format(reason=quoted, total_dim=task.source_dim)


def _candidate_block(i: int, cand: Mapping[str, Any]) -> str:
    status = str(cand.get("status", "ok"))
    head = f"Reward function {i + 1}: "
    if status != "ok":
        err = str(cand.get("error", "")).strip() or "no error text"
        return f"{head}failed ({status}): {err}"
    lines = [f"{head}score {_num(cand.get('score'))}"]
    comps = cand.get("components") or {}
    if comps:
        lines.append("  component statistics:")
        for name, st in comps.items():
            if "text" in st:  # the statistics could not be computed: show why
                lines.append(f"    {name}: {st['text']}")
                continue
            lines.append(
                f"    {name}: mean {_num(st['mean'])}, std {_num(st['std'])}, "
                f"min {_num(st['min'])}, max {_num(st['max'])}"
            )
    lines.append("  code:\n" + _indent(reward_source(str(cand.get("code", ""))).strip(), "    "))
    return "\n".join(lines)


def _indent(text: str, pad: str) -> str:
    return "\n".join(pad + line for line in text.splitlines())


def _finite(x: Any) -> bool:
    try:
        return math.isfinite(float(x))
    except (TypeError, ValueError):
        return False


def _num(x: Any) -> str:
    if not _finite(x):
        return "nan"
    return f"{float(x):.4g}"


# ---------------------------------------------------------------------- answer -> pair


def extract_reward_code(answer: str) -> str:
    """The module source defining ``compute_reward`` from an LLM answer.

    Takes the last fenced code block that defines ``compute_reward`` (or the whole
    answer when it is bare code) and checks its shape statically: it parses, and
    ``compute_reward`` takes exactly one positional argument.

    Args:
        answer: the LLM's answer text.

    Returns:
        The code (without any pair functions).

    Raises:
        RewardCodeRejected: no such function, a syntax error, or a wrong signature.

    Examples:
        >>> extract_reward_code("```python\\ndef compute_reward(s):\\n    return 0.0, {}\\n```")
        'def compute_reward(s):\\n    return 0.0, {}\\n'
    """
    blocks = [body for _lang, body in _FENCE.findall(answer) if "def compute_reward" in body]
    if blocks:
        code = blocks[-1]
    elif "def compute_reward" in answer:
        code = answer
    else:
        raise RewardCodeRejected(
            "the answer defines no `compute_reward(s)` function; answer with one ```python "
            "block that defines compute_reward(s) returning (total, components)"
        )
    try:
        tree = ast.parse(code)
    except SyntaxError as err:
        raise RewardCodeRejected(
            f"the code does not parse: {err.msg} at line {err.lineno}; fix the syntax"
        ) from err
    fns = [n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == REWARD_FUNCTION]
    if not fns:
        raise RewardCodeRejected(
            "`compute_reward` must be defined at the top level of the code block, not nested"
        )
    args = fns[-1].args
    n_required = len(args.posonlyargs) + len(args.args) - len(args.defaults)
    if n_required != 1 or args.vararg or any(d is None for d in args.kw_defaults):
        raise RewardCodeRejected(
            "`compute_reward` must take exactly one argument, the state `s` "
            f"(it takes {n_required}); compute everything from `s`"
        )
    clash = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)} & {
        "revise_state",
        "intrinsic_reward",
    }
    if clash:
        raise RewardCodeRejected(
            f"the code defines {sorted(clash)}; write only `compute_reward` (and helpers with "
            "other names)"
        )
    return code if code.endswith("\n") else code + "\n"


def eureka_answer_to_pair(answer: str) -> str:
    """Turn an answer defining ``compute_reward`` into a LESR pair of functions.

    The pair keeps ``compute_reward`` and adds an identity ``revise_state`` and an
    ``intrinsic_reward`` that returns the total. Feed it to
    ``codegen.check_code(code, task)`` like any pair, and train it with
    ``mode=EUREKA_MODE`` and ``intrinsic_weight=EUREKA_INTRINSIC_WEIGHT``.

    Args:
        answer: the LLM's answer (fenced or bare code).

    Returns:
        The pair's module source.

    Raises:
        RewardCodeRejected: as :func:`extract_reward_code`.

    Examples:
        >>> code = eureka_answer_to_pair("def compute_reward(s):\\n    return s[0], {'x': s[0]}")
        >>> code.count("def ")
        3
    """
    code = extract_reward_code(answer)
    if not re.search(r"^\s*import numpy as np\s*$", code, re.M):
        code = "import numpy as np\n" + code
    return code.rstrip("\n") + "\n" + _PAIR_SUFFIX


def reward_source(code: str) -> str:
    """The ``compute_reward`` part of a converted pair (the code itself otherwise)."""
    cut = code.find(_PAIR_SUFFIX.strip("\n").splitlines()[0])
    return code[:cut].rstrip() + "\n" if cut > 0 else code


# ------------------------------------------------------------------------ statistics


def component_statistics(
    code: str,
    states: np.ndarray,
    *,
    loader: Callable[[str], Callable] | None = None,
) -> dict[str, dict[str, float]]:
    """Mean, std, min and max of every reward component (and the total) over states.

    This is the feedback EUREKA gives its LLM. The states are whatever the caller
    has: the search passes states of random-policy rollouts
    (``tasks.sample_source_states``) unless the training result carries states the
    trained policy visited.

    Generated code runs here: call it in a worker process.

    Args:
        code: a converted pair (:func:`eureka_answer_to_pair`) or bare
            ``compute_reward`` code.
        states: ``[n, d]`` source states.
        loader: returns ``compute_reward`` from code; default: the codegen's
            restricted loader.

    Returns:
        ``{name: {"mean", "std", "min", "max"}}`` in the order the components first
        appear, then ``"total"``. A component missing from some states' dict is
        summarized over the states where it appears; non-finite values are dropped
        and counted under ``"nonfinite"``.

    Raises:
        RewardCodeRejected: ``compute_reward`` fails or returns something else than
            ``(number, dict of numbers)`` on a state.

    Examples:
        >>> code = "def compute_reward(s):\\n    return 2 * s[0], {'x': s[0]}"
        >>> stats = component_statistics(code, np.array([[1.0], [3.0]]))
        >>> stats["x"]["mean"], stats["total"]["max"]
        (2.0, 6.0)
    """
    states = np.asarray(states, dtype=np.float64)
    if states.ndim != 2 or len(states) == 0:
        raise ValueError(f"states must be a non-empty [n, d] array, got shape {states.shape}")
    fn = (loader or _restricted_loader)(code)
    values: dict[str, list[float]] = {}
    bad: dict[str, int] = {}
    for row in states:
        # Non-finite results are counted below; numpy's warnings about them are noise.
        with np.errstate(all="ignore"):
            total, comps = _call_reward(fn, row)
        for name, v in [*comps.items(), ("total", total)]:
            if math.isfinite(v):
                values.setdefault(name, []).append(v)
            else:
                values.setdefault(name, [])
                bad[name] = bad.get(name, 0) + 1
    out: dict[str, dict[str, float]] = {}
    for name in [*(k for k in values if k != "total"), "total"]:
        arr = np.asarray(values[name], dtype=np.float64)
        stats = (
            {s: float(getattr(np, s)(arr)) for s in _STATS}
            if arr.size
            else dict.fromkeys(_STATS, float("nan"))
        )
        if bad.get(name):
            stats["nonfinite"] = float(bad[name])
        out[name] = stats
    return out


def _call_reward(fn: Callable, state: np.ndarray) -> tuple[float, dict[str, float]]:
    try:
        result = fn(state.copy())
    except Exception as err:  # the generated code: any exception is its failure
        raise RewardCodeRejected(
            f"compute_reward raised {type(err).__name__}: {err} on state {np.round(state, 4)}",
            "validate",
        ) from err
    if not (isinstance(result, tuple | list) and len(result) == 2):
        raise RewardCodeRejected(
            f"compute_reward returned {type(result).__name__}; return a tuple (total, components)",
            "validate",
        )
    total, comps = result
    if not isinstance(comps, Mapping):
        raise RewardCodeRejected(
            f"compute_reward's second value is a {type(comps).__name__}; return a dict mapping "
            "component names to numbers",
            "validate",
        )
    try:
        return float(np.asarray(total).reshape(())), {
            str(k): float(np.asarray(v).reshape(())) for k, v in comps.items()
        }
    except (TypeError, ValueError) as err:
        raise RewardCodeRejected(
            f"compute_reward must return numbers (one per component), got an error converting "
            f"them: {err}",
            "validate",
        ) from err


def _restricted_loader(code: str) -> Callable:
    from lesr_torchrl.codegen.sandbox import exec_module

    try:
        namespace = exec_module(code)
    except CodeRejected:
        raise
    except Exception as err:  # the generated code's module body failed
        raise RewardCodeRejected(
            f"the code could not be loaded: {type(err).__name__}: {err}", "load"
        ) from err
    if not callable(namespace.get(REWARD_FUNCTION)):
        raise RewardCodeRejected(f"the code defines no `{REWARD_FUNCTION}(s)` function")
    return namespace[REWARD_FUNCTION]

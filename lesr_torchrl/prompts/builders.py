"""Builders that fill the paper's three prompt templates (appendix "All of Our
Prompts") and the retry message. Light module: no numpy, torch or gymnasium.

Templates are the text files of ``lesr_torchrl/prompts/templates/``. Placeholders are
written as in the paper, ``{task_description}``, ``{total_dim}``, ``{total_dim - 1}``,
``{detail_content}``, ``{former_history}``, ``{sample_count}``,
``{iteration_results}``; only known names are replaced, so other braces (code in a
template) stay as they are. A folder given as ``template_dir=`` or in the
``LESR_PROMPT_DIR`` environment variable overrides them file by file: a file it lacks
is read from the package.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

from lesr_torchrl.prompts.feedback import FeedbackMode, get_feedback
from lesr_torchrl.tasks.base import Task
from lesr_torchrl.tasks.registry import get_task

__all__ = [
    "TEMPLATE_DIR",
    "analysis_prompt",
    "candidate_value",
    "detail_content",
    "fill_template",
    "format_value",
    "initial_prompt",
    "lipschitz_block",
    "next_iteration_prompt",
    "read_template",
    "retry_prompt",
    "task_fields",
]

TEMPLATE_DIR = Path(__file__).parent / "templates"

# The two template families: the paper's (LESR) and the EUREKA-style reward writer's.
PromptStyle = Literal["lesr", "reward"]

_PLACEHOLDER = re.compile(r"\{([a-z_]+(?: - 1)?)\}")


def read_template(name: str, template_dir: str | Path | None = None) -> str:
    """The text of template ``name`` (e.g. ``"initial.txt"``).

    Looked up in ``template_dir``, else ``$LESR_PROMPT_DIR``, else the package; a file
    missing from an override folder is read from the package.

    Examples:
        >>> from lesr_torchrl.prompts import read_template
        >>> "{task_description}" in read_template("initial.txt")
        True
    """
    folder = template_dir or os.environ.get("LESR_PROMPT_DIR")
    if folder:
        path = Path(folder) / name
        if path.is_file():
            return path.read_text(encoding="utf-8")
    path = TEMPLATE_DIR / name
    if not path.is_file():
        raise FileNotFoundError(
            f"prompt template {name!r} not found in {folder or TEMPLATE_DIR}; "
            f"the package's templates are {sorted(p.name for p in TEMPLATE_DIR.glob('*.txt'))}"
        )
    return path.read_text(encoding="utf-8")


def fill_template(template: str, values: Mapping[str, Any]) -> str:
    """Replace the ``{name}`` placeholders of ``template`` whose name is in ``values``.

    A placeholder alone on its line whose value is empty removes the line.

    Examples:
        >>> from lesr_torchrl.prompts import fill_template
        >>> values = {"total_dim": 3, "total_dim - 1": 2}
        >>> fill_template("d={total_dim}, last={total_dim - 1}, {x}", values)
        'd=3, last=2, {x}'
    """
    for key, value in values.items():
        if value == "" or value is None:
            template = re.sub(rf"(?m)^\{{{re.escape(key)}\}}\n", "", template)

    def sub(match: re.Match) -> str:
        key = match.group(1)
        return str(values[key]) if key in values else match.group(0)

    return _PLACEHOLDER.sub(sub, template)


def format_value(value: Any) -> str:
    """How a number is written in prompts (4 significant digits; nan as "n/a").

    Examples:
        >>> from lesr_torchrl.prompts import format_value
        >>> format_value(0.123456), format_value(1234.5678), format_value(float("nan"))
        ('0.1235', '1235', 'n/a')
    """
    if value is None:
        return "n/a"
    try:
        number = float(value)
    except (TypeError, ValueError):
        return str(value)
    if math.isnan(number):
        return "n/a"
    return f"{number:.4g}"


def detail_content(task: Task, *, style: PromptStyle = "lesr") -> str:
    """One line per source-state dimension.

    ``style="lesr"`` (the paper's templates): index, name, description and unit;
    ``style="reward"`` (the EUREKA-style templates): the index as code, the
    description and the unit.

    Examples:
        >>> from lesr_torchrl.prompts import detail_content
        >>> from lesr_torchrl.tasks import get_task
        >>> detail_content(get_task("PointMaze-Toy")).splitlines()[0]
        '- s[0] (ball_x): x coordinate of the ball (the agent); unit: m'
        >>> detail_content(get_task("PointMaze-Toy"), style="reward").splitlines()[0]
        '- `s[0]`: x coordinate of the ball (the agent) (m)'
    """
    lines = []
    for dim in task.dims:
        if style == "reward":
            unit = f" ({dim.unit})" if dim.unit else ""
            lines.append(f"- `s[{dim.index}]`: {dim.description}{unit}")
        else:
            unit = f"; unit: {dim.unit}" if dim.unit else "; unitless"
            lines.append(f"- s[{dim.index}] ({dim.name}): {dim.description}{unit}")
    return "\n".join(lines)


# The goal hint of the reward-writing templates (LESR's is goal_hint.txt).
_REWARD_GOAL_HINT = (
    "\nThe agent should first learn to coordinate its own body and then use it to "
    "reach the goal; a reward that guides both stages helps.\n"
)


def task_fields(
    task: Task, template_dir: str | Path | None = None, *, style: PromptStyle = "lesr"
) -> dict[str, Any]:
    """The placeholders a template family fills from the task alone.

    ``style="lesr"``: ``task_description``, ``total_dim``, ``total_dim - 1``,
    ``detail_content``, ``goal_hint`` (from ``goal_hint.txt``). ``style="reward"``
    (the EUREKA-style templates): ``task_description``, ``total_dim``, ``last_index``,
    ``detail_content``, ``goal_hint`` and ``metric_text`` (the task's own measure).

    Examples:
        >>> from lesr_torchrl.tasks import get_task
        >>> fields = task_fields(get_task("Swimmer-v5"), style="reward")
        >>> fields["total_dim"], fields["last_index"], fields["goal_hint"]
        (8, 7, '')
    """
    values: dict[str, Any] = {
        "task_description": task.description,
        "total_dim": task.source_dim,
    }
    if style == "reward":
        values.update(
            last_index=task.source_dim - 1,
            detail_content=detail_content(task, style="reward"),
            goal_hint=_REWARD_GOAL_HINT if task.goal_hint else "",
            metric_text=(
                "the success rate over evaluation episodes"
                if task.metric == "success"
                else "the mean return of the environment's own reward over evaluation episodes"
            ),
        )
        return values
    hint = read_template("goal_hint.txt", template_dir).strip() + "\n" if task.goal_hint else ""
    values["total_dim - 1"] = task.source_dim - 1
    values.update(detail_content=detail_content(task), goal_hint=hint)
    return values


def initial_prompt(task: Task | str, *, template_dir: str | Path | None = None) -> str:
    """The prompt of the first iteration: task, every dimension, the two functions asked.

    Args:
        task: a task or a registry id.
        template_dir: folder overriding the package templates.

    Examples:
        >>> from lesr_torchrl.prompts import initial_prompt
        >>> text = initial_prompt("Swimmer-v5")
        >>> "8-dimensional" in text and "updated_s[7]" in text
        True
    """
    task = get_task(task)
    return fill_template(
        read_template("initial.txt", template_dir), task_fields(task, template_dir)
    )


def _performance_measure(task: Task) -> str:
    if task.metric == "success":
        return "success rate over the evaluation episodes"
    return "accumulated reward: mean episode return over the evaluation episodes"


def _stopped_by(cand: Any) -> str:
    """Who stopped a partial candidate, as its schedule describes it."""
    return str(candidate_value(cand, "stopped_by", "") or "") or "its schedule"


def _partial(cand: Any) -> tuple[int, int] | None:
    """``(steps, budget)`` of a candidate trained short of its budget (a race stopped
    it), else ``None``."""
    steps = candidate_value(cand, "steps", None)
    budget = candidate_value(cand, "budget", None)
    if isinstance(steps, int) and isinstance(budget, int) and 0 < steps < budget:
        return steps, budget
    return None


def candidate_value(cand: Any, key: str, default: Any = None) -> Any:
    if isinstance(cand, Mapping):
        return cand.get(key, default)
    return getattr(cand, key, default)


def lipschitz_block(task: Task, cand: Any, against: str) -> list[str]:
    values = list(candidate_value(cand, "lipschitz", None) or [])
    if not values:
        return [f"Lipschitz constants with the {against}: not measured."]
    names = list(candidate_value(cand, "lipschitz_names", None) or [])
    d = int(candidate_value(cand, "source_dim", None) or task.source_dim)
    lines = [f"Lipschitz constant of each dim with the {against} (lower is smoother):"]
    lines.append(f"  Source dims (s[0] to s[{d - 1}]):")
    for i, value in enumerate(values[:d]):
        name = names[i] if i < len(names) else (task.dims[i].name if i < task.source_dim else "")
        label = f"s[{i}] ({name})" if name else f"s[{i}]"
        lines.append(f"    {label}: {format_value(value)}")
    extra = values[d:]
    if extra:
        lines.append(
            f"  Extra dims of revise_state (updated_s[{d}] to updated_s[{len(values) - 1}]):"
        )
        for j, value in enumerate(extra):
            i = d + j
            name = names[i] if i < len(names) else ""
            label = (
                f"updated_s[{i}] ({name})"
                if name and name != f"updated_s[{i}]"
                else f"updated_s[{i}]"
            )
            lines.append(f"    {label}: {format_value(value)}")
    else:
        lines.append("  Extra dims of revise_state: none measured.")
    return lines


def _results_text(task: Task, candidates: Sequence[Any], mode: FeedbackMode) -> str:
    blocks = []
    measure = "success rate" if task.metric == "success" else "mean episode return"
    for k, cand in enumerate(candidates, start=1):
        status = str(candidate_value(cand, "status", "ok") or "ok")
        lines = [f"========== State revision code {k} (status: {status}) =========="]
        code = str(candidate_value(cand, "code", "") or "").strip()
        lines.append("```python")
        lines.append(code or "# (no code)")
        lines.append("```")
        if status != "ok":
            error = str(candidate_value(cand, "error", "") or "").strip() or "no error text"
            lines.append(f"This code failed ({status}); no trustworthy policy was trained.")
            lines.append(f"Error: {error}")
            score = candidate_value(cand, "score", None)
            if score is not None and not (isinstance(score, float) and math.isnan(score)):
                lines.append(
                    f"Final policy performance ({measure}) before it failed: {format_value(score)}"
                )
            blocks.append("\n".join(lines))
            continue
        partial = _partial(cand)
        if partial:
            steps, budget = partial
            lines.append(
                f"Trained {steps:,} of {budget:,} env steps: {_stopped_by(cand)} stopped it "
                "there, so its performance and every figure below are "
                f"partial, measured over its first {steps:,} steps."
            )
            lines.append(
                f"Policy performance at step {steps:,} ({measure}): "
                f"{format_value(candidate_value(cand, 'score', None))}"
            )
        else:
            lines.append(
                f"Final policy performance ({measure}): "
                f"{format_value(candidate_value(cand, 'score', None))}"
            )
        lines.extend(mode.lines(task, cand))
        blocks.append("\n".join(lines))
    return "\n\n".join(blocks)


def analysis_prompt(
    task: Task | str,
    candidates: Sequence[Mapping[str, Any]],
    *,
    feedback: str | FeedbackMode = "lipschitz",
    template_dir: str | Path | None = None,
) -> str:
    """The chain-of-thought feedback analysis prompt of one iteration.

    Every candidate is shown with its code, status and score; failed ones with their
    error; per feedback mode:

    - ``"lipschitz"``: each dim's Lipschitz constant with the reward, source dims and
      extra dims listed separately, by index and name;
    - ``"return"``: the same constants, measured against the discounted return;
    - ``"spectral"``: the critic's spectral-norm bound of each candidate
      (``candidate["spectral_norm"]``) instead of per-dim constants;
    - ``"none"``: no Lipschitz section at all (the "LESR w/o LC" ablation).

    Args:
        task: a task or a registry id.
        candidates: dicts with ``code``, ``score``, ``status``, ``error``,
            ``lipschitz``, ``lipschitz_names``, ``source_dim`` (and ``spectral_norm``
            for the spectral mode); missing keys read as absent. A candidate with
            ``steps`` below its ``budget`` (its schedule stopped it) is shown as
            partial, with how far it trained and ``stopped_by`` (the schedule's words).
        feedback: a registered feedback mode (``lipschitz``, ``return``, ``spectral``,
            ``none``, or one added with
            :func:`~lesr_torchrl.prompts.feedback.register_feedback`) or a mode object.
        template_dir: folder overriding the package templates.

    Examples:
        >>> from lesr_torchrl.prompts import analysis_prompt
        >>> cand = {"code": "def revise_state(s): ...", "score": 31.5, "status": "ok",
        ...         "lipschitz": [0.5] * 8 + [0.25], "source_dim": 8}
        >>> text = analysis_prompt("Swimmer-v5", [cand])
        >>> "updated_s[8]: 0.25" in text and "lower is smoother" in text
        True
    """
    task = get_task(task)
    mode = get_feedback(feedback)
    values = task_fields(task, template_dir)
    values.update(
        sample_count=len(candidates),
        performance_measure=_performance_measure(task),
        iteration_results=_results_text(task, candidates, mode),
    )
    return fill_template(read_template(mode.template, template_dir), values)


def _history_text(task: Task, history: Sequence[Mapping[str, Any]]) -> str:
    if not history:
        return "(no former iteration)"
    blocks = []
    for n, entry in enumerate(history, start=1):
        iteration = entry.get("iteration", n)
        lines = [f"========== Iteration {iteration} =========="]
        for k, code in enumerate(entry.get("codes", []) or [], start=1):
            if isinstance(code, Mapping):
                score = code.get("score")
                status = code.get("status", "ok")
                text = str(code.get("code", "")).strip()
                header = f"State revision code {k} of iteration {iteration}"
                partial = _partial(code)
                if status != "ok":
                    header += f" (status: {status})"
                elif partial and score is not None:
                    header += (
                        f" (performance {format_value(score)} after {partial[0]:,} of "
                        f"{partial[1]:,} steps: stopped by {_stopped_by(code)})"
                    )
                elif score is not None:
                    header += f" (final performance: {format_value(score)})"
            else:
                text, header = (
                    str(code).strip(),
                    f"State revision code {k} of iteration {iteration}",
                )
            lines += [header + ":", "```python", text or "# (no code)", "```"]
        suggestion = str(entry.get("suggestion", "") or "").strip()
        lines.append(f"Suggestions after iteration {iteration}:")
        lines.append(suggestion or "(none)")
        blocks.append("\n".join(lines))
    return "\n\n".join(blocks)


def next_iteration_prompt(
    task: Task | str,
    history: Sequence[Mapping[str, Any]],
    *,
    template_dir: str | Path | None = None,
) -> str:
    """The prompt of a later iteration: the initial content plus every former iteration's
    codes and the suggestions of its feedback analysis.

    Args:
        task: a task or a registry id.
        history: ``[{"iteration": i, "codes": [...], "suggestion": str}, ...]``; a code
            is its source text or a dict with ``code`` (and ``score``, ``status``).
        template_dir: folder overriding the package templates.

    Examples:
        >>> from lesr_torchrl.prompts import next_iteration_prompt
        >>> hist = [{"iteration": 1, "codes": ["def revise_state(s): ..."],
        ...          "suggestion": "Add the tip speed squared."}]
        >>> "Add the tip speed squared." in next_iteration_prompt("Swimmer-v5", hist)
        True
    """
    task = get_task(task)
    values = task_fields(task, template_dir)
    values["former_history"] = _history_text(task, history)
    return fill_template(read_template("next_iteration.txt", template_dir), values)


def retry_prompt(
    task: Task | str, answer: str, reason: str, *, template_dir: str | Path | None = None
) -> str:
    """The follow-up message when an answer is rejected: the reason, the answer, and a
    request for a corrected one.

    Args:
        task: a task or a registry id.
        answer: the rejected answer.
        reason: why it was rejected (``Verdict.reason``), quoted verbatim.
        template_dir: folder overriding the package templates.

    Examples:
        >>> from lesr_torchrl.prompts import retry_prompt
        >>> text = retry_prompt("Hopper-v5", "no code here", "no ```python block found")
        >>> "no ```python block found" in text and "11-dimensional" in text
        True
    """
    task = get_task(task)
    values = task_fields(task, template_dir)
    quoted = "\n".join(f"> {line}" for line in (reason.strip() or "(no reason given)").splitlines())
    values.update(reason=quoted, answer=answer.strip() or "(empty answer)")
    return fill_template(read_template("retry.txt", template_dir), values)

"""The run directory's layout and its atomic file I/O.

Every name a run directory holds is spelled here once::

    <run_dir>/config.json
             /llm_transcript.jsonl      every LLM request and answer
             /events.jsonl              one line per training started/ended
             /iter_<i>/cand_<k>/{response.md, code.py, check.json, result.json, curve.csv}
             /iter_<i>/cand_<k>/checkpoint.pt   a raced candidate's state between rungs
             /iter_<i>/feedback.md      analysis prompt and the LLM's answer
             /iter_<i>/race.json        the race's rungs (--schedule halving)
             /best/{code.py, summary.json}
             /final/{best,baseline}_seed<s>/{result.json, curve.csv}
             /final/summary.json
             /report.md, *.png

Files are written whole or not at all (:func:`write_text`: write, then rename), so a
reader or a resumed run never sees half a file. Each JSON file has its record type
(:mod:`lesr_torchrl.records`, :class:`~lesr_torchrl.results.CandidateResult`) and a
typed reader and writer here: :func:`read_check` / :func:`write_check`,
:func:`read_result` / :func:`write_result`, :func:`read_best` / :func:`write_best`,
:func:`read_final` / :func:`write_final`, :func:`read_race` / :func:`write_race`. A low
module: it imports nothing of the search, the trainer or the command line.

Examples:
    >>> import tempfile
    >>> run = Path(tempfile.mkdtemp())
    >>> path = write_json(candidate_dir(run, 0, 1) / CHECK, {"accepted": True})
    >>> path.relative_to(run).as_posix(), read_json(path)
    ('iter_0/cand_1/check.json', {'accepted': True})
    >>> read_json(run / CONFIG, default=None) is None
    True
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import json
import os
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any, BinaryIO

from lesr_torchrl.records import BestSummary, CheckRecord, FinalSummary, RaceRecord, TrainPlan
from lesr_torchrl.results import CandidateResult

__all__ = [
    "BEST",
    "CHECK",
    "CODE",
    "CONFIG",
    "CURVE",
    "EVENTS",
    "FEEDBACK",
    "FINAL",
    "REPORT",
    "RESPONSE",
    "RESULT",
    "SUMMARY",
    "TRAIN_PLAN",
    "TRANSCRIPT",
    "append_event",
    "best_dir",
    "candidate_dir",
    "candidate_dirs",
    "candidate_key",
    "curve_csv",
    "final_dir",
    "final_key",
    "final_run_dir",
    "iteration_dir",
    "iteration_dirs",
    "name_index",
    "new_run_dir",
    "read_best",
    "read_check",
    "read_final",
    "read_json",
    "read_race",
    "read_result",
    "read_train_plan",
    "write_best",
    "write_check",
    "write_final",
    "write_json",
    "write_race",
    "write_result",
    "write_train_plan",
    "write_text",
]

# Files of the run directory itself.
CONFIG = "config.json"
TRANSCRIPT = "llm_transcript.jsonl"
EVENTS = "events.jsonl"
REPORT = "report.md"
# Files of one candidate's directory (and of a final training's: RESULT, CURVE).
RESPONSE = "response.md"
CODE = "code.py"
CHECK = "check.json"
RESULT = "result.json"
CURVE = "curve.csv"
# A training's state (lesr_torchrl.checkpoint): a raced candidate's at its last rung
# end (deleted once the race ends), a long one's every checkpoint_every steps (deleted
# once its result is written).
CHECKPOINT = "checkpoint.pt"
# What `lesr train` trains, written first (lesr train --resume reads it).
TRAIN_PLAN = "train.json"
# The analysis of one iteration, in its directory.
FEEDBACK = "feedback.md"
# The race of one iteration (--schedule halving): its rungs, scores and survivors.
RACE = "race.json"
# The summary of best/ and of final/.
SUMMARY = "summary.json"
# Folders of the run directory.
BEST = "best"
FINAL = "final"

_MISSING: Any = object()


# ------------------------------------------------------------------------- layout


def iteration_dir(run_dir: Path, iteration: int) -> Path:
    """``<run_dir>/iter_<iteration>``."""
    return Path(run_dir) / f"iter_{iteration}"


def candidate_key(iteration: int, sample: int) -> str:
    """The name of a candidate's training in events and progress (``"iter_0/cand_1"``)."""
    return f"iter_{iteration}/cand_{sample}"


def candidate_dir(run_dir: Path, iteration: int, sample: int) -> Path:
    """``<run_dir>/iter_<iteration>/cand_<sample>``."""
    return Path(run_dir) / candidate_key(iteration, sample)


def best_dir(run_dir: Path) -> Path:
    """``<run_dir>/best``."""
    return Path(run_dir) / BEST


def final_dir(run_dir: Path) -> Path:
    """``<run_dir>/final``."""
    return Path(run_dir) / FINAL


def final_key(arm: str, seed: int) -> str:
    """The name of a final training in events and progress (``"final/best_seed0"``)."""
    return f"{FINAL}/{arm}_seed{seed}"


def final_run_dir(run_dir: Path, arm: str, seed: int) -> Path:
    """``<run_dir>/final/<arm>_seed<seed>`` (``arm``: ``"best"`` or ``"baseline"``)."""
    return Path(run_dir) / final_key(arm, seed)


def name_index(name: str) -> int:
    """The number at the end of ``iter_3`` or ``cand_12``.

    Examples:
        >>> name_index("cand_12")
        12
    """
    return int(name.rsplit("_", 1)[1])


def iteration_dirs(run_dir: Path) -> list[Path]:
    """The ``iter_<i>`` folders of a run, in iteration order."""
    return sorted(Path(run_dir).glob("iter_*"), key=lambda p: name_index(p.name))


def candidate_dirs(iteration_folder: Path) -> list[Path]:
    """The ``cand_<k>`` folders of one ``iter_<i>`` folder, in sample order."""
    return sorted(Path(iteration_folder).glob("cand_*"), key=lambda p: name_index(p.name))


def new_run_dir(out: str | os.PathLike[str] | None, runs_root: str | os.PathLike[str], task: str):
    """Create the directory of a new run: ``out``, else ``<runs_root>/<task>-<stamp>``.

    Raises:
        FileExistsError: ``out`` already holds a run (its ``config.json`` exists).
    """
    if out:
        run_dir = Path(out)
        if (run_dir / CONFIG).exists():
            raise FileExistsError(
                f"{run_dir} already holds a run ({CONFIG} is there); continue it with "
                f"`lesr run --resume {run_dir}` or pick another --out"
            )
        run_dir.mkdir(parents=True, exist_ok=True)
        return run_dir
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    base = Path(runs_root) / f"{task}-{stamp}"
    run_dir, n = base, 1
    while True:
        try:
            run_dir.mkdir(parents=True, exist_ok=False)
            return run_dir
        except FileExistsError:
            n += 1
            run_dir = base.with_name(f"{base.name}-{n}")


# ---------------------------------------------------------------------------- I/O


def write_text(path: str | os.PathLike[str], text: str) -> Path:
    """Write ``text`` to ``path`` whole or not at all: write a temporary file beside
    it, flush it to disk, rename it over ``path``. The folder is created."""
    return write_bytes(path, text.encode("utf-8"))


def write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """:func:`write_text` of bytes."""
    return write_with(path, lambda f: f.write(data))


def write_with(path: str | os.PathLike[str], write: Callable[[BinaryIO], Any]) -> Path:
    """Whole or not at all, what ``write(file)`` writes to a binary file (a checkpoint
    streamed by ``torch.save``, with no copy of it in memory)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def write_json(path: str | os.PathLike[str], obj: Any) -> Path:
    """:func:`write_text` of ``obj`` as indented JSON (nan kept; arrays, tuples and
    dataclasses written as lists and dicts)."""
    return write_text(path, json.dumps(obj, indent=2, allow_nan=True, default=_json_default) + "\n")


def _json_default(obj: Any) -> Any:
    if hasattr(obj, "tolist"):
        return obj.tolist()
    if dataclasses.is_dataclass(obj):
        return dataclasses.asdict(obj)
    if isinstance(obj, tuple | set):
        return list(obj)
    return repr(obj)


def read_json(path: str | os.PathLike[str], *, default: Any = _MISSING) -> Any:
    """The JSON value in ``path``; ``default`` where the file does not exist (without
    one, a missing file raises ``FileNotFoundError``)."""
    path = Path(path)
    if default is not _MISSING and not path.exists():
        return default
    return json.loads(path.read_text(encoding="utf-8"))


def append_event(run_dir: str | os.PathLike[str], event: dict[str, Any]) -> None:
    """Append one line to ``events.jsonl``, stamped with the time (UTC, seconds)."""
    event = {"time": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"), **event}
    with open(Path(run_dir) / EVENTS, "a", encoding="utf-8") as f:
        f.write(json.dumps(event) + "\n")
        f.flush()
        os.fsync(f.fileno())


def curve_csv(curve: Iterable[tuple[int, float]]) -> str:
    """The text of ``curve.csv``: a ``step,score`` header, then one row per evaluation.

    Examples:
        >>> print(curve_csv([(75, 1.5), (150, -0.25)]), end="")
        step,score
        75,1.5
        150,-0.25
    """
    lines = ["step,score"] + [f"{int(s)},{float(v)!r}" for s, v in curve]
    return "\n".join(lines) + "\n"


def read_result(directory: str | os.PathLike[str], *, default: Any = _MISSING) -> Any:
    """The :class:`CandidateResult` in ``directory``'s ``result.json``; ``default`` when
    there is none (without one, FileNotFoundError)."""
    path = Path(directory) / RESULT
    if default is not _MISSING and not path.exists():
        return default
    return CandidateResult.from_json(path.read_text(encoding="utf-8"))


def write_result(directory: str | os.PathLike[str], result: CandidateResult) -> Path:
    """Write ``curve.csv`` and ``result.json`` of one training into ``directory``
    (created if missing), each atomically; returns the path of ``result.json``."""
    directory = Path(directory)
    write_text(directory / CURVE, curve_csv(result.eval_curve))
    return write_text(directory / RESULT, result.to_json() + "\n")


# ------------------------------------------------------------- the typed records


def _read_record(path: Path, from_dict: Callable[[dict], Any], default: Any) -> Any:
    if default is not _MISSING and not path.exists():
        return default
    data = read_json(path)
    if not isinstance(data, dict):
        raise ValueError(f"{path}: not a record (a JSON object), but {type(data).__name__}")
    try:
        return from_dict(data)
    except (TypeError, KeyError, ValueError) as err:
        raise ValueError(f"{path}: not a record this version reads ({err})") from None


def read_check(directory: str | os.PathLike[str], *, default: Any = _MISSING) -> CheckRecord:
    """The :class:`~lesr_torchrl.records.CheckRecord` of a candidate's ``check.json``."""
    return _read_record(Path(directory) / CHECK, CheckRecord.from_dict, default)


def write_check(directory: str | os.PathLike[str], record: CheckRecord) -> Path:
    """Write a candidate's ``check.json``."""
    return write_json(Path(directory) / CHECK, record.to_dict())


def read_best(run_dir: str | os.PathLike[str], *, default: Any = _MISSING) -> BestSummary:
    """The :class:`~lesr_torchrl.records.BestSummary` of ``best/summary.json``."""
    return _read_record(best_dir(Path(run_dir)) / SUMMARY, BestSummary.from_dict, default)


def write_best(run_dir: str | os.PathLike[str], summary: BestSummary) -> Path:
    """Write ``best/summary.json``."""
    return write_json(best_dir(Path(run_dir)) / SUMMARY, summary.to_dict())


def read_final(run_dir: str | os.PathLike[str], *, default: Any = _MISSING) -> FinalSummary:
    """The :class:`~lesr_torchrl.records.FinalSummary` of ``final/summary.json``."""
    return _read_record(final_dir(Path(run_dir)) / SUMMARY, FinalSummary.from_dict, default)


def write_final(run_dir: str | os.PathLike[str], summary: FinalSummary) -> Path:
    """Write ``final/summary.json``."""
    return write_json(final_dir(Path(run_dir)) / SUMMARY, summary.to_dict())


def read_train_plan(directory: str | os.PathLike[str]) -> TrainPlan:
    """The :class:`~lesr_torchrl.records.TrainPlan` of a ``lesr train`` directory."""
    return _read_record(Path(directory) / TRAIN_PLAN, TrainPlan.from_dict, _MISSING)


def write_train_plan(directory: str | os.PathLike[str], plan: TrainPlan) -> Path:
    """Write the ``train.json`` of a ``lesr train`` directory."""
    return write_json(Path(directory) / TRAIN_PLAN, plan.to_dict())


def read_race(folder: str | os.PathLike[str], *, default: Any = _MISSING) -> RaceRecord:
    """The :class:`~lesr_torchrl.records.RaceRecord` of an iteration's ``race.json``."""
    return _read_record(Path(folder) / RACE, RaceRecord.from_dict, default)


def write_race(folder: str | os.PathLike[str], record: RaceRecord) -> Path:
    """Write an iteration's ``race.json``."""
    return write_json(Path(folder) / RACE, record.to_dict())

"""Which of the search's trainings still need training, what each continues, and
where its checkpoint lives (the run directory, or ``--checkpoint-dir``).

Examples:
    >>> from pathlib import Path
    >>> from lesr_torchrl.jobs import TrainJob
    >>> job = with_checkpoint(TrainJob("Hopper-v5"), "iter_0/cand_1", Path("run/iter_0/cand_1"),
    ...                       "run", "s3://bucket/ckpt")
    >>> job.checkpoint
    's3://bucket/ckpt/run/iter_0/cand_1/checkpoint.pt'
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from lesr_torchrl import rundir
from lesr_torchrl.checkpoint import checkpoint_exists, checkpoint_uri
from lesr_torchrl.jobs import TrainJob
from lesr_torchrl.search.racing import reached

__all__ = ["prior_curve", "trained", "with_checkpoint"]


def with_checkpoint(
    job: TrainJob, key: str, d: Path, run_name: str, checkpoint_dir: str | None
) -> TrainJob:
    """``job`` with its checkpoint file: ``d / checkpoint.pt``, or with a
    ``checkpoint_dir`` ``<checkpoint_dir>/<run_name>/<key>/checkpoint.pt``."""
    if checkpoint_dir is None:
        return dataclasses.replace(job, checkpoint=str(Path(d) / rundir.CHECKPOINT))
    parts = [run_name, *key.split("/"), rundir.CHECKPOINT]
    return dataclasses.replace(job, checkpoint=checkpoint_uri(checkpoint_dir, *parts))


def trained(d: Path, job: TrainJob) -> bool:
    """``job``'s result is on disk: its result.json exists and, for a rung of a race,
    reached the rung (or the candidate stopped unsound)."""
    if job.stop_at is None:
        return (d / rundir.RESULT).exists()
    return reached(d, job.stop_at)


def prior_curve(d: Path, job: TrainJob) -> list[tuple[int, float]]:
    """The curve a continued training starts from (its result before this rung)."""
    if job.checkpoint is None or not checkpoint_exists(job.checkpoint):
        return []
    result = rundir.read_result(d, default=None)
    return [] if result is None else [(int(s), float(v)) for s, v in result.eval_curve]

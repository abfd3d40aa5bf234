"""The size and write/read time of a training's checkpoint at a given step: a real
Hopper-v5 checkpoint (baseline and the example pair, ``examples/hopper_pair.py``), its
replay buffer filled to ``--steps`` rows (the rows it had, repeated), saved and loaded
as the trainer does (:mod:`lesr_torchrl.checkpoint`); against the buffer saved at its
allocated capacity, as ``state_dict()`` would.

    python benchmarks/checkpoint_size.py --json benchmarks/results/checkpoint_size.json

Figures (``--json``): per arm ``checkpoint_mb``, ``full_capacity_mb``, ``write_s``,
``read_s``; the headline is the baseline's ``checkpoint_mb`` at ``--steps``.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import at_least, given, parser, write_json  # noqa: E402

HERE = Path(__file__).resolve().parent


def _measure(code: str | None, steps: int, capacity: int, folder: Path) -> dict[str, float]:
    from lesr_torchrl.checkpoint import load_checkpoint, save_checkpoint
    from lesr_torchrl.train import TrainConfig, train

    small = folder / "small.pt"
    cfg = TrainConfig(steps=400, random_steps=200, eval_every=0, buffer_size=capacity, seed=0)
    result = train("Hopper-v5", code, cfg, checkpoint=small, stop_at=200)
    if result.status != "ok":
        raise SystemExit(f"the training for the checkpoint failed: {result.error}")
    state = load_checkpoint(small)
    storage = state["buffer"]["_storage"]
    have = int(storage["_len"])
    repeat = -(-steps // have)
    rows = {
        k: v.repeat(repeat, *[1] * (v.ndim - 1))[:steps] for k, v in storage["_storage"].items()
    }
    storage["_storage"], storage["_len"] = rows, steps
    path = folder / "big.pt"
    t0 = time.perf_counter()
    save_checkpoint(path, state)
    write_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    back = load_checkpoint(path)
    _ = sum(float(v.sum()) for v in back["buffer"]["_storage"]["_storage"].values())  # touched
    read_s = time.perf_counter() - t0
    row_bytes = sum(v[0].numel() * v.element_size() for v in rows.values())
    extra = path.stat().st_size - steps * row_bytes  # learner, monitor, bookkeeping
    del back
    return {
        "checkpoint_mb": path.stat().st_size / 2**20,
        "full_capacity_mb": (capacity * row_bytes + extra) / 2**20,
        "buffer_row_bytes": float(row_bytes),
        "write_s": write_s,
        "read_s": read_s,
    }


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=None, help="rows in the buffer (800,000)")
    p.add_argument(
        "--capacity",
        type=int,
        default=800_000,
        help="the buffer's allocation (a run of 8e5 steps: 8e5)",
    )
    args = p.parse_args()
    steps = given(args.steps, 50_000 if args.quick else 800_000)
    at_least(p, [("--steps", steps, 1), ("--capacity", args.capacity, steps)])
    pair = (HERE.parent / "examples" / "hopper_pair.py").read_text()
    figures: dict[str, object] = {"task": "Hopper-v5", "steps": steps, "capacity": args.capacity}
    with tempfile.TemporaryDirectory() as tmp:
        for arm, code in (("baseline", None), ("lesr", pair)):
            d = Path(tmp) / arm
            d.mkdir()
            figures[arm] = m = _measure(code, steps, args.capacity, d)
            print(
                f"{arm}: {m['checkpoint_mb']:.0f} MB at {steps:,} steps "
                f"({m['full_capacity_mb']:.0f} MB at the full capacity of {args.capacity:,}); "
                f"write {m['write_s']:.2f} s, read {m['read_s']:.2f} s"
            )
    write_json(args.json, figures)
    print(
        f"checkpoint_mb (Hopper-v5 baseline, {steps:,} steps): {figures['baseline']['checkpoint_mb']:.0f}"
    )


if __name__ == "__main__":
    main()

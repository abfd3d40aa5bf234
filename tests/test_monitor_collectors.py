"""LipschitzMonitor.attach on torchrl's three collectors: Collector, MultiSyncCollector
and MultiAsyncCollector (the last two run their hooks in worker processes, so the
monitor reads the batches they yield instead). Tiny budgets: Hopper under a random
policy falls within tens of steps, so a few hundred frames hold several episodes.
"""

from __future__ import annotations

import functools

import pytest
import torch
from torchrl.collectors import Collector, MultiAsyncCollector, MultiSyncCollector

from lesr_torchrl.monitor import LipschitzMonitor
from lesr_torchrl.transforms import make_env

__all__: list[str] = []

pytestmark = pytest.mark.timeout(300)

# Module-level and picklable: the multi-process collectors build the env in each worker.
_MAKE_ENV = functools.partial(make_env, "Hopper-v5", mode="baseline")


def _collect(collector, monitor) -> tuple[int, list[torch.Tensor]]:
    """Iterates the collector; returns the trajectories ended and the batches' ids."""
    ended, ids = 0, []
    try:
        for batch in collector:
            ended += int(batch["next", "done"].sum())
            ids.append(batch["collector", "traj_ids"].reshape(-1))
    finally:
        collector.shutdown()
    return ended, ids


def _check(monitor: LipschitzMonitor, ended: int) -> None:
    summary = monitor.summary()
    # Every trajectory that ended started inside the collection, so all of them count,
    # including those split across batches (and, async, across interleaved workers).
    assert ended > 0 and summary["n_trajectories"] == ended
    assert summary["source_dim"] == 11 and len(summary["values"]) == 11
    assert all(v >= 0 for v in summary["values"])


def test_collector():
    env = _MAKE_ENV(seed=0)
    collector = Collector(env, None, frames_per_batch=64, total_frames=384)
    monitor = LipschitzMonitor().attach(collector)
    ended, _ = _collect(collector, monitor)
    _check(monitor, ended)


def test_collector_keeps_an_existing_hook():
    seen = []
    env = _MAKE_ENV(seed=0)
    collector = Collector(env, None, frames_per_batch=64, total_frames=128)
    collector.post_collect_hook = lambda batch: seen.append(batch.numel())
    monitor = LipschitzMonitor().attach(collector)
    ended, _ = _collect(collector, monitor)
    assert seen == [64, 64]
    _check(monitor, ended)


def test_multi_sync_collector():
    collector = MultiSyncCollector(
        [_MAKE_ENV, _MAKE_ENV], None, frames_per_batch=128, total_frames=512
    )
    monitor = LipschitzMonitor().attach(collector)
    ended, _ = _collect(collector, monitor)
    _check(monitor, ended)


def test_multi_async_collector():
    collector = MultiAsyncCollector(
        [_MAKE_ENV, _MAKE_ENV], None, frames_per_batch=64, total_frames=512
    )
    monitor = LipschitzMonitor().attach(collector)
    ended, ids = _collect(collector, monitor)
    _check(monitor, ended)
    # The workers' trajectory ids are distinct: that is how split trajectories are joined.
    assert len(ids) == 8


def test_anything_else_is_refused_with_what_to_do():
    with pytest.raises(TypeError, match=r"not list; call monitor.update\(batch\)"):
        LipschitzMonitor().attach([])


def test_update_by_hand_equals_attach():
    torch.manual_seed(0)  # the random policy's actions
    env = _MAKE_ENV(seed=0)
    by_hand = LipschitzMonitor()
    collector = Collector(env, None, frames_per_batch=64, total_frames=256)
    for batch in collector:
        by_hand.update(batch)
    collector.shutdown()
    attached = LipschitzMonitor()
    torch.manual_seed(0)
    env = _MAKE_ENV(seed=0)
    collector = Collector(env, None, frames_per_batch=64, total_frames=256)
    attached.attach(collector)
    _collect(collector, attached)
    assert attached.n_trajectories == by_hand.n_trajectories > 0
    assert torch.equal(attached.values, by_hand.values)

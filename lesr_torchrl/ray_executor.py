"""The Ray executor: every call a Ray task, watched for its wall clock and its
heartbeat, a task lost with its worker or node submitted again (``retries``). See
:mod:`lesr_torchrl.executors` for what every executor shares; ``ray`` is imported on
first use.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from lesr_torchrl._executing import (
    ProgressFn,
    TaskFailure,
    _quiet_worker_logs,
    _retry,
    _set_torch_threads,
    _throttled,
)

__all__ = ["RayExecutor"]

_log = logging.getLogger("lesr_torchrl.executors")


def _ray_call(fn, kwargs, torch_threads, queue=None, index=0):
    _set_torch_threads(torch_threads)
    _quiet_worker_logs()
    if queue is not None:
        import ray

        node = ray.get_runtime_context().get_node_id()
        # the first heartbeat, naming where the call runs
        queue.put_nowait((index, {"event": "running", "pid": os.getpid(), "node": node}))
        lost = []

        def send(info: dict[str, Any]) -> None:
            if lost:
                return
            try:
                queue.put_nowait((index, info))
            except Exception:  # the queue is gone (its driver): train on, unheard
                lost.append(True)

        progress = _throttled(send)
        kwargs = dict(kwargs, progress=progress)
    return fn(**kwargs)


class _QueueLost(Exception):
    pass


@dataclass
class _RayCall:
    index: int
    submitted: float
    limit: float | None
    heard: float | None = None  # when the task last reported; None: not started yet


class RayExecutor:
    """Runs every call as a Ray task (clusters); ``ray`` is imported on first use.

    Connects to ``address`` (``"auto"`` or ``"ray://host:10001"``); with no address
    and no Ray running in this process, starts a local instance. Ray's own retries
    are off (``max_retries=0``): a task whose worker or node is lost yields a
    :class:`TaskFailure` (retryable) like a killed local worker, and ``map(...,
    retries=N)`` submits it again.

    Args:
        address: the Ray cluster to connect to; ``None`` for a local instance.
        num_cpus: CPUs reserved per call.
        num_gpus: GPUs (fraction allowed) reserved per call.
        timeout_s: wall-clock limit per call; the task is cancelled past it.
        heartbeat_s: a task that reports nothing for this long once it started is
            cancelled as hung (``fn`` is then given a ``progress`` callable, whose
            every call is a heartbeat). ``None``: not watched.
        torch_threads: ``torch.set_num_threads`` in each task.
        init_kwargs: extra keywords for ``ray.init`` when this executor starts Ray.

    Examples:
        >>> ex = RayExecutor(init_kwargs={"num_cpus": 2})  # doctest: +SKIP
        >>> sorted(ex.map(pow, [{"base": 2, "exp": 3}]))  # doctest: +SKIP
        [(0, 8)]
    """

    name = "ray"

    def __init__(
        self,
        address: str | None = None,
        *,
        num_cpus: float = 1,
        num_gpus: float = 0,
        timeout_s: float | None = None,
        heartbeat_s: float | None = None,
        torch_threads: int = 1,
        init_kwargs: dict[str, Any] | None = None,
    ) -> None:
        self.address = address
        self.num_cpus = num_cpus
        self.num_gpus = num_gpus
        self.timeout_s = timeout_s
        self.heartbeat_s = heartbeat_s
        self.torch_threads = torch_threads
        self.init_kwargs = dict(init_kwargs or {})

    def _ray(self):
        try:
            import ray
        except ImportError as err:
            raise RuntimeError(
                "--executor ray needs the ray package: pip install 'lesr-torchrl[ray]'"
            ) from err
        if not ray.is_initialized():
            kwargs = {"include_dashboard": False, "log_to_driver": False}
            kwargs.update(self.init_kwargs)
            if self.address:
                kwargs.pop("num_cpus", None)
                kwargs.pop("num_gpus", None)
                ray.init(address=self.address, **kwargs)
            else:
                ray.init(**kwargs)
        return ray

    @staticmethod
    def _queue(ray):
        """The progress queue: an actor on the driver's node, so that losing a worker
        node loses no heartbeat of the others."""
        from ray.util.queue import Queue
        from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

        here = ray.get_runtime_context().get_node_id()
        strategy = NodeAffinitySchedulingStrategy(here, soft=False)  # lives as long as we do
        return Queue(actor_options={"num_cpus": 0, "scheduling_strategy": strategy})

    def map(
        self,
        fn: Callable[..., Any],
        kwargs_list: Sequence[dict[str, Any]],
        *,
        on_progress: ProgressFn | None = None,
        timeouts: Sequence[float | None] | None = None,
        retries: int = 0,
    ) -> Iterator[tuple[int, Any]]:
        ray = self._ray()
        remote = ray.remote(_ray_call).options(
            num_cpus=self.num_cpus, num_gpus=self.num_gpus, max_retries=0
        )
        watched = on_progress is not None or self.heartbeat_s is not None
        queue = self._queue(ray) if watched and kwargs_list else None
        attempts = [0] * len(kwargs_list)
        calls: dict[Any, _RayCall] = {}

        def submit(index: int) -> None:
            limit = self.timeout_s if timeouts is None else timeouts[index]
            ref = remote.remote(fn, dict(kwargs_list[index]), self.torch_threads, queue, index)
            calls[ref] = _RayCall(index, time.monotonic(), limit)
            if on_progress is not None:
                on_progress(index, {"event": "submitted"})

        try:
            # Inside the try: an interruption while submitting cancels what was sent.
            for index in range(len(kwargs_list)):
                submit(index)
            while calls:
                ready, _ = ray.wait(list(calls), num_returns=1, timeout=0.5)
                try:
                    self._drain(queue, calls, on_progress)
                except _QueueLost:
                    queue = None
                for ref in ready:
                    index = calls.pop(ref).index
                    outcome = self._get(ray, ref)
                    if _retry(outcome, attempts, index, retries, on_progress):
                        submit(index)
                        continue
                    yield index, outcome
                for ref, call in list(calls.items()):
                    failure = self._overdue(call)
                    if failure is not None:
                        ray.cancel(ref, force=True)
                        calls.pop(ref)
                        yield call.index, failure
        finally:
            for ref in calls:
                ray.cancel(ref, force=True)
            if queue is not None:
                queue.shutdown(force=True)

    @staticmethod
    def _drain(queue, calls: dict[Any, _RayCall], on_progress: ProgressFn | None) -> None:
        if queue is None:
            return
        from ray.util.queue import Empty

        try:
            items = queue.get_nowait_batch(queue.qsize())
        except Empty:
            return
        except Exception as err:  # the queue actor lost: no heartbeat from here on
            _log.warning("the Ray progress queue failed (%s); heartbeats are off", err)
            for call in calls.values():
                call.heard = None
            raise _QueueLost() from None
        now = time.monotonic()
        by_index = {call.index: call for call in calls.values()}
        for index, info in items:
            if index in by_index:
                by_index[index].heard = now
            if on_progress is not None:
                on_progress(index, info)

    def _overdue(self, call: _RayCall) -> TaskFailure | None:
        """The failure of a task past its wall-clock limit or silent too long."""
        now = time.monotonic()
        # Ray queues tasks beyond the cluster's capacity; the wall clock runs from
        # submission, so size the limit for the queue too. The heartbeat's clock
        # runs from the task's first report (a queued task says nothing).
        if call.limit is not None and now - call.submitted > call.limit:
            return TaskFailure(
                "timeout",
                f"the Ray task ran past its wall-clock limit of {call.limit:g} s and was cancelled",
            )
        if self.heartbeat_s is not None and call.heard is not None:
            if now - call.heard > self.heartbeat_s:
                return TaskFailure(
                    "hung",
                    f"hung: the Ray task sent no progress for {self.heartbeat_s:g} s and was "
                    "cancelled (a call stuck inside native code, or a deadlock); raise "
                    "--heartbeat-timeout if a step of this task can take that long",
                )
        return None

    @staticmethod
    def _get(ray, ref) -> Any:
        try:
            return ray.get(ref)
        except ray.exceptions.RayTaskError as err:
            return TaskFailure("raised", str(err))
        except ray.exceptions.RayError as err:  # worker crashed, node died, cancelled
            return TaskFailure(
                "died", f"the Ray worker ended without a result: {err}", retryable=True
            )

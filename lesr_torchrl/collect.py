"""A torchrl ``Collector`` whose rollout does per step only what one env step needs.

Collecting while learning costs, per env step, the policy call, the env step, the
``step_mdp`` that makes the next input, and the collector's own bookkeeping around
them: a device cast of each step's data to the storing device, a device check and the
per-step random-phase test, and at the end of the batch a stack into the preallocated
buffer followed by a clone of the whole batch (the buffer is reused). On one CPU env
with one policy none of that bookkeeping changes a value. :class:`LeanCollector` is
torchrl's ``Collector`` (hooks, ``LipschitzMonitor.attach``, ``state_dict``,
``update_policy_weights_``, ``shutdown``), whose rollout in that case is the loop
itself: the policy on the carried tensordict, ``env.step_and_maybe_reset``, the step
kept, and one stack per batch into the preallocated batch, as the stock rollout. Anything else (several devices,
a replay buffer, a compiled policy, trajectory ids, an interruptor, ``compact_obs``,
``set_truncated``, an untested torchrl) runs the stock rollout; ``lean=False`` asks for
it always. ``tests/test_collect.py`` checks the batches equal to the stock
``Collector``'s.

Examples:
    >>> from lesr_torchrl.transforms import make_env
    >>> env = make_env("Swimmer-v5", mode="baseline", seed=0)
    >>> collector = LeanCollector(env, None, frames_per_batch=5, total_frames=10)
    >>> [batch.batch_size for batch in collector]
    [torch.Size([5]), torch.Size([5])]
"""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.collectors import Collector
from torchrl.envs.utils import set_exploration_type

from lesr_torchrl.transforms._internals import (
    collector_buffer,
    collector_carrier,
    collector_frames,
    collector_is_plain,
    collector_policy_output_keys,
    set_collector_carrier,
)

__all__ = ["LeanCollector"]


class LeanCollector(Collector):
    """torchrl's ``Collector`` with the lean rollout described in the module docstring.

    Takes ``Collector``'s arguments; the batches are the stock rollout's, value for
    value, in keys, dtypes, names and the random generators' draws.

    Args:
        *args: ``Collector``'s (the env, the policy).
        lean: ``None`` (default): the lean rollout where it applies, the stock one
            elsewhere; ``False``: the stock one always.
        **kwargs: ``Collector``'s.
    """

    def __init__(self, *args: Any, lean: bool | None = None, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.lean = lean is not False and collector_is_plain(self)

    def rollout(self) -> TensorDictBase:
        """One batch: the lean loop where it applies (see the module), else
        ``Collector.rollout``."""
        if not self.lean:
            return super().rollout()
        return self._lean_rollout()

    @torch.no_grad()
    def _lean_rollout(self) -> TensorDictBase:
        if self.pre_collect_hook is not None:
            self.pre_collect_hook()
        env, policy = self.env, self.policy
        carrier = collector_carrier(self)
        # The stock rollout asks once per step, but the count moves once per batch.
        random_phase = bool(self.init_random_frames) and (
            collector_frames(self) < self.init_random_frames
        )
        steps = []
        with set_exploration_type(self.exploration_type):
            for _ in range(self.frames_per_batch):
                if random_phase:
                    env.rand_action(carrier)
                else:
                    out = policy(carrier)
                    if out is not carrier:
                        carrier.update(out, keys_to_update=collector_policy_output_keys(self))
                env_output, next_carrier = env.step_and_maybe_reset(carrier)
                if env_output is not carrier:
                    carrier.set("next", env_output.get("next"))
                steps.append(carrier)
                carrier = next_carrier
        set_collector_carrier(self, carrier)
        buffer = collector_buffer(self)
        if buffer is None:
            batch = TensorDict.maybe_dense_stack(steps, dim=-1)
            batch.refine_names(..., "time")
            return batch
        # As the stock rollout: into the preallocated batch (the iterator yields a clone).
        try:
            return torch.stack(steps, buffer.ndim - 1, out=buffer)
        except RuntimeError:
            with buffer.unlock_():
                return torch.stack(steps, buffer.ndim - 1, out=buffer)

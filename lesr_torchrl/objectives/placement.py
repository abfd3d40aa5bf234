"""Where a learner's tensors live, and the policy the env acts with.

A learner trains on its device (``TrainConfig.device``); the env and the candidate
functions run on the CPU. Acting on an accelerator would move one observation there and
one action back on every env step (two transfers and a synchronisation per step, for a
256x256 network that the CPU runs in microseconds), so the env acts with a copy of the
policy on the CPU whose weights :class:`ActingPolicy` refreshes from the learner once
per collector batch, in one transfer per dtype. That is also what the acting policy
sees on the CPU, where it *is* the learner's: the weights of the last update before the
batch (the collector's batch lags the learner by at most ``frames_per_batch - 1``
updates either way), so a run on an accelerator collects with the same weights a CPU run
does.

Examples:
    >>> from torchrl.data import Bounded
    >>> from lesr_torchrl.objectives import make_parts
    >>> learner = make_parts("td3", 3, Bounded(-1.0, 1.0, (1,)), obs_key="obs",
    ...                      hidden=(4,), lr=1e-3, gamma=0.99)
    >>> acting = ActingPolicy(learner)
    >>> acting.collect is learner.collect_policy, misplaced(learner, torch.device("cpu"))
    (True, [])
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import torch

__all__ = ["ActingPolicy", "learner_tensors", "misplaced", "same_device"]


def learner_tensors(learner: Any) -> Iterator[tuple[str, torch.Tensor]]:
    """Every tensor ``learner`` owns, by name: each module's parameters and buffers
    (the loss modules' parameter dicts, target networks included) and each optimizer's
    parameters and state."""
    for name, part in learner.stateful().items():
        if isinstance(part, torch.nn.Module):
            for key, value in part.state_dict(keep_vars=True).items():
                if isinstance(value, torch.Tensor):
                    yield f"{name}.{key}", value
            continue
        for g, group in enumerate(part.param_groups):
            for i, param in enumerate(group["params"]):
                yield f"{name}.param_groups[{g}].params[{i}]", param
        for i, state in enumerate(part.state.values()):
            for key, value in state.items():
                if isinstance(value, torch.Tensor):
                    yield f"{name}.state[{i}].{key}", value


def same_device(tensor_device: torch.device, device: torch.device) -> bool:
    """Whether a tensor on ``tensor_device`` is on ``device`` (``cuda`` without an index
    means any CUDA device)."""
    if tensor_device.type != device.type:
        return False
    return device.index is None or tensor_device.index in (None, device.index)


def misplaced(learner: Any, device: torch.device) -> list[str]:
    """The names of the tensors of ``learner`` that are not on ``device``.

    Adam keeps its step counter on the CPU unless it is fused or capturable (torch's
    design: a host scalar read each step); that counter is not counted here.
    """
    out = []
    for name, tensor in learner_tensors(learner):
        if same_device(tensor.device, device):
            continue
        if name.endswith(".step") and tensor.ndim == 0 and tensor.device.type == "cpu":
            continue
        out.append(name)
    return out


class ActingPolicy:
    """The policies the env acts with, and their refresh from the learner.

    On a learner on the CPU these are the learner's own ``collect_policy`` and ``actor``
    and :meth:`sync` does nothing. Otherwise ``make_copy()`` builds the same learner on
    the CPU (its builder run again), whose ``collect_policy`` and ``actor`` act, and
    :meth:`sync` copies every parameter and buffer of the learner's two policies into
    them: all tensors of one dtype concatenated on the learner's device and moved in
    one transfer.

    Args:
        learner: the learner that trains.
        make_copy: builds the CPU twin of ``learner`` (``None``: act with the learner).

    Attributes:
        syncs: how many times the weights were refreshed (the first at construction).
        transfers: device-to-host copies made (one per dtype per refresh).
    """

    def __init__(self, learner: Any, make_copy: Callable[[], Any] | None = None):
        self.syncs = self.transfers = 0
        self._groups: list[tuple[list[torch.Tensor], list[torch.Tensor]]] = []
        if make_copy is None:
            self.collect, self.actor = learner.collect_policy, learner.actor
            return
        twin = make_copy()
        self.collect, self.actor = twin.collect_policy, twin.actor
        pairs: dict[int, tuple[torch.Tensor, torch.Tensor]] = {}
        for source, target in ((learner.collect_policy, self.collect), (learner.actor, self.actor)):
            theirs = source.state_dict(keep_vars=True)
            mine = target.state_dict(keep_vars=True)
            if set(theirs) != set(mine):
                raise ValueError(
                    "the CPU copy of the policy has other tensors than the learner's: "
                    f"{sorted(set(theirs) ^ set(mine))[:3]}"
                )
            for key, value in mine.items():
                pairs[id(value)] = (theirs[key], value)
        by_dtype: dict[torch.dtype, tuple[list, list]] = {}
        for src, dst in pairs.values():
            if src.shape != dst.shape:
                raise ValueError(f"the CPU copy's tensor of shape {tuple(dst.shape)} differs")
            srcs, dsts = by_dtype.setdefault(dst.dtype, ([], []))
            srcs.append(src)
            dsts.append(dst)
        self._groups = list(by_dtype.values())
        self.sync()  # the twin starts from the learner's weights, not its own draw

    @property
    def copied(self) -> bool:
        """Whether the env acts with a copy (the learner is on another device)."""
        return bool(self._groups)

    @torch.no_grad()
    def sync(self) -> None:
        """Copy the learner's current weights into the acting copy (nothing when the
        env acts with the learner itself)."""
        if not self._groups:
            return
        for srcs, dsts in self._groups:
            flat = torch.cat([s.detach().reshape(-1) for s in srcs])
            flat = flat.to(dsts[0].device)
            self.transfers += 1
            for dst, part in zip(dsts, flat.split([d.numel() for d in dsts]), strict=True):
                dst.copy_(part.view_as(dst))
        self.syncs += 1

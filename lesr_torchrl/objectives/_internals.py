"""The one place the objectives read torchrl internals (the env side's are in
:mod:`lesr_torchrl.transforms._internals`).

TD3's fast path reads two private names: the parameter dicts a ``SoftUpdate`` lerps
(:func:`soft_update_pairs`, for :class:`~lesr_torchrl.objectives.td3.ForeachSoftUpdate`)
and the preallocated tensordict of a replay buffer's storage (:func:`storage_tensordict`,
for :class:`~lesr_torchrl.objectives.parts.DirectSampler`). Each accessor asks
:func:`~lesr_torchrl._versions.internals_tested` and returns ``None`` on any other
torchrl / tensordict than the tested ones, where its caller takes the stock path; each
is tested on the tested versions to return the object it names. The objectives' other
fast pieces override a private hook (``_add_noise``, ``_write_to_tensordict``) and ask
the same check before doing anything of their own.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.objectives import SoftUpdate

from lesr_torchrl import _versions

__all__ = ["soft_update_pairs", "storage_tensordict"]


def soft_update_pairs(updater: SoftUpdate) -> tuple[list[torch.Tensor], list[torch.Tensor]] | None:
    """The tensors ``updater.step()`` lerps, ``(sources, targets)`` in the same order:
    each source parameter (``SoftUpdate._sources``) and its ``target_`` twin
    (``SoftUpdate._targets``), as ``.data``; ``None`` on an untested version.

    Examples:
        >>> from torchrl.data import Bounded
        >>> from lesr_torchrl.objectives.td3 import make_td3
        >>> parts = make_td3(3, Bounded(-1.0, 1.0, shape=(1,)), obs_key="obs", hidden=(4,))
        >>> sources, targets = soft_update_pairs(parts.target_updater)
        >>> len(sources) == len(targets) == 8  # actor and critic: 2 layers x (w, b) each
        True
    """
    if not _versions.internals_tested():
        return None
    source_params, target_params = updater._sources, updater._targets
    sources, targets = [], []
    for key in source_params.keys(True, True):
        key = key if isinstance(key, tuple) else (key,)
        sources.append(source_params.get(key).data)
        targets.append(target_params.get(("target_" + key[0], *key[1:])).data)
    return sources, targets


def storage_tensordict(storage) -> TensorDictBase | None:
    """The whole preallocated tensordict of a ``TensorStorage`` (``LazyTensorStorage``:
    ``TensorStorage._storage``, its ``max_size`` rows, the written ones first; the
    same tensors however many are written later); ``None`` before the first write and
    on an untested version."""
    if not _versions.internals_tested():
        return None
    return storage._storage

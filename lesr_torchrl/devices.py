"""Where a learner trains and in what precision: device names, their resolution on this
machine, and the hardware check of a precision.

Light at import (no torch): :class:`~lesr_torchrl.train_config.TrainConfig` checks a
device name's spelling at construction (:func:`device_problem`), and the CLI checks the
hardware (:func:`check_hardware`) before it writes anything. What the names mean:

- ``cpu``, ``cuda``, ``cuda:N``, ``mps``: that device; one that this machine lacks is
  refused in one line when a training starts (or when the CLI checks).
- ``auto``: the first of ``cuda``, ``mps`` present, else ``cpu``, decided in the process
  that trains (a Ray task sees the GPU Ray gave it).

Precisions: ``fp32`` (every tensor float32), ``bf16-mixed`` (the networks' matmuls in
bfloat16 under ``torch.autocast``; master weights, optimizer state, the TD target and the
losses' reductions in float32), refused on a device without native bfloat16: a CPU
without AVX512-BF16 or AMX runs bfloat16 matmuls emulated, tens of times slower than
float32 (measured: ``benchmarks/td3_throughput.py``).

Examples:
    >>> device_problem("cuda:1"), device_problem("gpu")[:22]
    ('', 'must be cpu, cuda, cud')
"""

from __future__ import annotations

import os
import re
from typing import Any

__all__ = [
    "DEVICE_NAMES",
    "bf16_supported",
    "check_hardware",
    "cpu_has_bf16",
    "device_problem",
    "resolve_device",
]

# The spellings TrainConfig.device accepts (``cuda:N`` besides).
DEVICE_NAMES: tuple[str, ...] = ("cpu", "cuda", "mps", "auto")

_PATTERN = re.compile(r"(cpu|cuda|mps|auto|cuda:\d+)")


def device_problem(value: Any) -> str:
    """Why ``value`` is not a device name (``""`` when it is); no hardware is looked at.

    Examples:
        >>> device_problem("cpu"), device_problem("cuda:0"), device_problem(0)[:8]
        ('', '', 'must be ')
    """
    if isinstance(value, str) and _PATTERN.fullmatch(value):
        return ""
    return "must be cpu, cuda, cuda:N, mps or auto"


def _cuda_count() -> int:
    """CUDA devices present, asked without initialising CUDA in this process (NVML), so
    that a process which checks can still fork workers that use CUDA."""
    import torch

    os.environ.setdefault("PYTORCH_NVML_BASED_CUDA_CHECK", "1")
    try:
        return torch.cuda.device_count() if torch.cuda.is_available() else 0
    except Exception:  # a broken driver: no usable device
        return 0


def _mps_available() -> bool:
    import torch

    backend = getattr(torch.backends, "mps", None)
    return bool(backend is not None and backend.is_available())


def resolve_device(name: str) -> Any:
    """The ``torch.device`` that ``name`` means on this machine.

    Raises:
        ValueError: not a device name, or a device this machine lacks (one line, with
            what it has).

    Examples:
        >>> str(resolve_device("cpu"))
        'cpu'
    """
    import torch

    problem = device_problem(name)
    if problem:
        raise ValueError(f"device {name!r}: {problem}")
    if name == "auto":
        if _cuda_count():
            return torch.device("cuda")
        return torch.device("mps") if _mps_available() else torch.device("cpu")
    if name == "cpu":
        return torch.device("cpu")
    if name == "mps":
        if not _mps_available():
            raise ValueError(f"device 'mps': this machine has no MPS device; {_has()}")
        return torch.device("mps")
    count = _cuda_count()
    if not count:
        build = "a CPU build" if torch.version.cuda is None else f"CUDA {torch.version.cuda}"
        raise ValueError(
            f"device {name!r}: this machine has no CUDA device (torch {torch.__version__}, "
            f"{build}); {_has()}"
        )
    index = int(name.partition(":")[2] or 0)
    if index >= count:
        raise ValueError(
            f"device {name!r}: this machine has {count} CUDA device(s), cuda:0..cuda:{count - 1}"
        )
    return torch.device(name)


def _has() -> str:
    names = ["cpu"] + (["cuda"] if _cuda_count() else []) + (["mps"] if _mps_available() else [])
    return f"use --device {' or '.join(names)} (or auto)"


def bf16_supported(device: Any) -> bool:
    """Whether ``device`` (a ``torch.device``) runs bfloat16 matmuls natively: a CUDA
    device of compute capability 8 or more, MPS, or a CPU whose oneDNN has bfloat16
    (AVX512-BF16 or AMX)."""
    import torch

    if device.type == "cuda":  # native only: torch also counts emulated bfloat16
        try:
            return bool(torch.cuda.is_bf16_supported(including_emulation=False))
        except TypeError:  # a torch before the keyword
            return bool(torch.cuda.is_bf16_supported())
    if device.type == "mps":
        return True
    if device.type == "cpu":
        return cpu_has_bf16()
    return False


def cpu_has_bf16() -> bool:
    """Whether this CPU's oneDNN runs bfloat16 natively (AVX512-BF16 or AMX): torch's
    own probe, ``torch.ops.mkldnn._is_mkldnn_bf16_supported``; ``False`` where torch
    lacks it."""
    import torch

    try:
        return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):
        return False


def check_hardware(device: str, precision: str = "fp32") -> Any:
    """The resolved device of ``device``, checked to run ``precision``.

    Raises:
        ValueError: the device is absent, or it has no native bfloat16 for
            ``bf16-mixed`` (one line each).

    Examples:
        >>> str(check_hardware("cpu", "fp32"))
        'cpu'
    """
    resolved = resolve_device(device)
    if precision == "bf16-mixed" and not bf16_supported(resolved):
        where = (
            "this CPU has no native bfloat16 (no AVX512-BF16 or AMX: its bfloat16 matmuls "
            "are emulated, far slower than float32)"
            if resolved.type == "cpu"
            else f"device {resolved} has no native bfloat16"
        )
        raise ValueError(f"precision 'bf16-mixed': {where}; use --precision fp32")
    return resolved

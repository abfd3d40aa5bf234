"""Imported by the local executor's fork server alone (its preload list): the server
ignores SIGTERM. A SIGTERM sent to every process (a machine shutting down, a job
scheduler's preemption) then reaches the workers it forked, which write their
checkpoints and end, instead of ending the server first and with it
(``PR_SET_PDEATHSIG``) its workers before they saved anything. The server still ends
when its driver does (its pipe from the driver closes).

It also asks torch to tell whether CUDA is there through NVML
(``PYTORCH_NVML_BASED_CUDA_CHECK``): a check through the CUDA runtime initialises CUDA
in the process that asks, and a process forked after that cannot use CUDA; the workers
this server forks train on the GPU (``TrainConfig.device``).
"""

from __future__ import annotations

import os
import signal
import threading

__all__: list[str] = []

os.environ.setdefault("PYTORCH_NVML_BASED_CUDA_CHECK", "1")

if threading.current_thread() is threading.main_thread():
    signal.signal(signal.SIGTERM, signal.SIG_IGN)

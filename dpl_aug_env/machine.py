"""The CPU a run was made on and the numerical kernels it used.

A closed-loop episode turns a difference in the last digit of a matrix product into another
trajectory, and the BLAS and PyTorch libraries choose their code for the CPU at hand when they
load. The variables in :data:`KERNEL_PINS` fix that choice (which still leaves a closed-loop SARNN
episode free to end differently on another CPU: docs/reproducibility.md, "What is bit-identical
where"); results
record them with :func:`cpu_kernels` so that two runs on different machines can be told apart
from a change in the code.
"""

from __future__ import annotations

import os
import platform
import sys
from typing import Any

KERNEL_PINS: dict[str, str] = {
    "OPENBLAS_CORETYPE": "Haswell",
    "MKL_CBWR": "AVX2",
    "ATEN_CPU_CAPABILITY": "avx2",
    "ONEDNN_MAX_CPU_ISA": "AVX2",
}
"""Environment variables, and the values the test suite sets, that make OpenBLAS (numpy), MKL
(the BLAS of PyTorch's CPU build), PyTorch's own kernels and oneDNN run their AVX2 code on any
x86_64 CPU with AVX2. They take effect only if set before numpy and torch are imported."""


def cpu_model() -> str:
    """Return the CPU's model name (from ``/proc/cpuinfo`` on Linux), else the architecture."""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def cpu_kernels() -> dict[str, Any]:
    """Describe the numerical kernels of this process.

    Returns
    -------
    dict
        ``cpu`` (model name), ``torch_cpu_capability`` (the instruction set PyTorch's kernels
        dispatch to, e.g. ``"AVX512"``; None if torch is not imported) and ``pins``: each of
        :data:`KERNEL_PINS` with its value in the environment (None where unset).
    """
    torch = sys.modules.get("torch")
    capability = None
    if torch is not None:
        capability = str(torch.backends.cpu.get_cpu_capability())
    return {
        "cpu": cpu_model(),
        "torch_cpu_capability": capability,
        "pins": {name: os.environ.get(name) for name in KERNEL_PINS},
    }

"""The machine a command runs on: what sweep manifests and ``corerl bench`` record, and the AMX probe."""

from __future__ import annotations

import functools
import os
import platform
import socket


def _cpuinfo_line(prefix: str) -> str | None:
    """The value of the first ``/proc/cpuinfo`` line starting with ``prefix`` (None without one or the file)."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith(prefix):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return None


@functools.cache
def cpu_has_amx() -> bool:
    """Whether this CPU has AMX bf16 tiles (oneDNN then runs bf16 matmuls ~5x faster than float32)."""
    return "amx_bf16" in (_cpuinfo_line("flags") or "").split()


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``; ``platform.processor()`` elsewhere), so that hours can be compared."""
    return _cpuinfo_line("model name") or platform.processor() or "unknown"


_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # glibc's mallopt parameters (malloc.h)


@functools.cache
def retain_freed_memory() -> bool:
    """Keep freed memory in this process for reuse instead of handing it back to the system (glibc only).

    glibc serves each allocation above 32 MB with a fresh ``mmap`` and unmaps it when freed, so every such tensor
    page-faults all its pages again: converting a residual-reward batch of frames to float (3 members x 1,280 frames
    of 48 px, 106 MB) took 10x its copy time. Raising the mmap and trim thresholds to 1 GB and 2 GB serves them
    from the heap, which keeps its pages (torch's 64-byte-aligned requests do not fit exactly in the block the last
    one freed, so the first few of a size still take fresh pages, until two freed neighbours merge: measured after 2
    to 11 allocations of 40 MB). The resident size stays at the run's peak. Returns whether it was applied
    (False off glibc); applying it twice is a no-op.
    """
    import ctypes

    try:
        libc = ctypes.CDLL("libc.so.6")
        return bool(libc.mallopt(_M_MMAP_THRESHOLD, 1 << 30)) and bool(libc.mallopt(_M_TRIM_THRESHOLD, (1 << 31) - 1))
    except (OSError, AttributeError):
        return False


SIMD_FLAGS = ("avx2", "avx512f", "avx512_bf16", "amx_bf16")
"""The CPU features that decide a float32 or bf16 matmul's speed, named beside the model in every benchmark row."""


def cpu_simd() -> list[str]:
    """Which of :data:`SIMD_FLAGS` this CPU has (``/proc/cpuinfo``'s flags)."""
    flags = set((_cpuinfo_line("flags") or "").split())
    return [f for f in SIMD_FLAGS if f in flags]


def cpu_name() -> str:
    """The CPU's model with its matmul features, e.g. ``AMD EPYC (avx2)``: what names a benchmark figure."""
    return f"{cpu_model()} ({', '.join(cpu_simd()) or 'no AVX2'})"


def machine_info() -> dict:
    """The machine that ran a command (sweep manifests, ``corerl bench``): host, CPU model, AMX, cores, versions."""
    import torch

    return {
        "host": socket.gethostname(),
        "cpu": cpu_model(),
        "simd": cpu_simd(),
        "amx": cpu_has_amx(),
        "cpus": os.cpu_count(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "torch": str(torch.__version__),  # a plain str (TorchVersion is a subclass a checkpoint cannot hold)
    }

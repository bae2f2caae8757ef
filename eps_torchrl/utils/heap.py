"""Keep freed tensor memory in the process heap, so a training step does not page-fault it back.

PyTorch's CPU allocator hands each tensor to glibc's ``malloc`` and ``free``. A SAC update frees
tens of MB of activations and gradients at its end; glibc gives that memory back to the kernel
(trimming the heap top, or unmapping chunks over its mmap threshold), and the next update's
first touch of every page is a page fault. Raising glibc's trim and mmap thresholds keeps the
memory mapped (the process's resident size stays at its peak), so updates stop faulting; what
that saves is measured by ``benchmarks/heap_cost.py`` and on the docs' performance page.

Hand-written because no library sets this: the usual fix is an environment variable read at
process start (``MALLOC_TRIM_THRESHOLD_``) or an ``LD_PRELOAD``-ed jemalloc/tcmalloc, neither
of which a recipe started by hydra or a Ray worker can count on; ``mallopt`` sets the same
glibc parameters from inside the process.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import platform

M_TRIM_THRESHOLD = -1  # glibc's malloc.h
M_MMAP_THRESHOLD = -3
TRIM_BYTES = 2**31 - 1  # mallopt takes a C int: trim only a free heap top over 2 GB
MMAP_BYTES = 32 << 20  # glibc's largest mmap threshold on 64-bit: chunks up to 32 MB stay in the heap


def keep_freed_memory() -> bool:
    """Sets glibc's trim and mmap thresholds so freed memory is reused, not returned and refaulted.

    Returns whether it applied: ``False`` where the C library is not glibc (macOS, musl), which
    keeps its own behaviour. Safe to call more than once.
    """
    if platform.system() != "Linux" or platform.libc_ver()[0] != "glibc":
        return False
    libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
    # mallopt returns 1 on success, 0 for a value glibc refuses.
    return bool(libc.mallopt(M_TRIM_THRESHOLD, ctypes.c_int(TRIM_BYTES))
                and libc.mallopt(M_MMAP_THRESHOLD, ctypes.c_int(MMAP_BYTES)))


def peak_resident_mb() -> float | None:
    """This process's peak resident memory so far, in MiB (``getrusage``'s ``ru_maxrss``).

    With the freed memory kept (above), the resident size stays near its peak, so this is
    what a run holds of the machine. ``None`` where ``resource`` does not exist (Windows).
    """
    try:
        import resource
    except ImportError:  # Windows
        return None
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # Linux: KiB; macOS: bytes
    return round(peak / (1 << 20 if platform.system() == "Darwin" else 1 << 10), 1)

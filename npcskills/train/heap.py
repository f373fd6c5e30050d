"""Keep the trainer's full-dataset passes from growing the C heap.

The full passes (ratios, rewards, KL estimates) allocate and free megabyte-sized blocks
chunk after chunk. glibc's malloc serves a block that large by mmap and returns it on free,
but only until the first such free: from then on it raises its mmap threshold to that block's
size (up to 32 MiB) and serves later blocks from the heap, where a mix of sizes fragments it
and the freed memory is never handed back. On ``benchmarks/big_data.py``'s configuration a
fixed threshold kept the peak resident memory far lower, with the process's own arrays
the same (measured: docs/results/2026-12-15-big-data-heap.md).

Fixing the threshold (``mallopt(M_MMAP_THRESHOLD, ...)`` turns the dynamic adjustment off)
keeps every block of at least ``THRESHOLD`` bytes out of the heap. Minibatch tensors stay
below it, so the gradient steps still allocate from the heap as before.
"""

from __future__ import annotations

import ctypes
import sys

M_MMAP_THRESHOLD = -3  # glibc's <malloc.h>
THRESHOLD = 1 << 20  # 1 MiB: a 16384-row chunk of 48 float32 features is 3 MiB


def fix_mmap_threshold(threshold: int = THRESHOLD) -> bool:
    """Fix glibc's mmap threshold for this process; False where there is no glibc (macOS,
    Windows, musl's stub) and nothing changed."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    return bool(mallopt(M_MMAP_THRESHOLD, threshold))

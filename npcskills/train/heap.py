"""Give the C heap's free memory back after every full-dataset pass.

The full passes (ratios, rewards, KL estimates) allocate and free megabyte-sized blocks chunk
after chunk. glibc's malloc serves a block that large by mmap and returns it on free, but
only until the first such free: from then on it raises its mmap threshold to that block's
size (up to 32 MiB) and serves later blocks from the heap, where a mix of sizes fragments it
and freed memory stays with the process. Measured with ``benchmarks/big_data.py``'s
configuration on a 2M-row memory-mapped dataset: peak RssAnon 3.29 GB with the dynamic
threshold, 0.68 GB with a fixed one (docs/results/2026-12-15-big-data-heap.md).

A fixed threshold kept that memory down but sent every block of 1 MiB or more to a fresh
mmap, gradient steps included, which the kernel must zero and fault in: a third more CPU on
every training (issue 26). Instead the passes write into preallocated outputs
(``Estimates.chunked``, the Phase-1 reward, combined in place), and
:func:`release_free_memory` hands the heap's free pages back to the kernel after every chunk
of a pass (``malloc_trim(0)``, which since glibc 2.8 releases free pages anywhere in the
heap, not only at its top); the gradient steps keep the dynamic threshold and reuse their
blocks from the heap. At 10M rows: peak RssAnon 2.32 GB, against 2.97 GB trimming only after
each pass (docs/results/2026-12-21-quickstart-and-memory.md).
"""

from __future__ import annotations

import ctypes
import sys
from collections.abc import Callable

_TRIM: Callable[[int], int] | None = None
if sys.platform.startswith("linux"):
    try:
        _TRIM = ctypes.CDLL(None).malloc_trim
        _TRIM.argtypes = [ctypes.c_size_t]  # type: ignore[union-attr]
        _TRIM.restype = ctypes.c_int  # type: ignore[union-attr]
    except (OSError, AttributeError):  # musl, or no glibc: nothing to give back this way
        _TRIM = None


def release_free_memory() -> bool:
    """``malloc_trim(0)``: the heap's free pages back to the kernel; False where there is no
    glibc (macOS, Windows, musl) and nothing was done."""
    return bool(_TRIM(0)) if _TRIM is not None else False

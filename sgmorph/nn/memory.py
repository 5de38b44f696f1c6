"""Freed tensor memory stays with the process (glibc's malloc), so the next tensor of the
same size does not fault its pages in again.

glibc hands every allocation above its mmap threshold (128 KiB at first, raised as such
blocks are freed, to 32 MiB at most) to the kernel as a fresh mapping, and gives freed memory
at the top of its heap back once more than the trim threshold is free. A network pass on a
batch of a few thousand nodes allocates and frees tensors of 1-100 MiB by the dozen, so each
of them would be new pages: the kernel zeroes and maps every 4 KiB page at first touch.
On a 2-core VM an element-wise op on a fresh 100 MiB tensor took ten times as long as on a
reused one, and an evaluation of the design objective (80 designs x 256 states) faulted
1.1 million pages and ran half as fast as with the memory kept (bench/memory.py; a
Graph-SAC update alone, whose tensors are smaller, was level). Raising both thresholds to
RETAINED_BYTES keeps freed blocks in the heap for the next pass; the process then holds
its peak footprint until it exits, which a CLI job does. A process that must give memory
back (sgmorph inside a long-lived service) sets SGMORPH_KEEP_FREED_MEMORY=0 before importing it.
"""

from __future__ import annotations

import ctypes
import os

RETAINED_BYTES = 1 << 30
"""Allocations up to this size come from the heap, and up to this much free heap is kept."""


_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # mallopt parameters, <malloc.h>


def set_malloc_thresholds(nbytes: int) -> bool:
    """Set glibc's mmap and trim thresholds to `nbytes`; False where the C library has no
    mallopt (not glibc) or refuses the value, True otherwise."""
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    value = ctypes.c_int(nbytes)
    return bool(mallopt(_M_MMAP_THRESHOLD, value)) and bool(mallopt(_M_TRIM_THRESHOLD, value))


KEEP_FREED_MEMORY_ENV = "SGMORPH_KEEP_FREED_MEMORY"
"""Set to 0 to leave glibc's thresholds as they are."""


def retain_freed_memory() -> bool:
    """Keep freed tensor memory in the process (RETAINED_BYTES) unless KEEP_FREED_MEMORY_ENV
    is 0; whether the setting took."""
    if os.environ.get(KEEP_FREED_MEMORY_ENV, "1").strip() == "0":
        return False
    return set_malloc_thresholds(RETAINED_BYTES)

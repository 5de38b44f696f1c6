"""Process-wide CPU setting for fast training and search: let glibc's malloc keep freed memory.

A learning update allocates and frees dozens of tensors of 0.1-10 MB. glibc serves blocks
above its mmap threshold (128 KiB at start, raised only as it sees frees) with fresh mmap
pages, and returns freed memory at the top of the heap to the OS; either way the next
update page-faults its memory in again. Raising both thresholds makes the same memory
serve every update: measured +25 % Graph-SAC and +50 % MLP SAC updates/s on the 2-core
machine (docs/benchmarks.md). The cost is that a process keeps its peak memory until exit.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools

M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
MMAP_THRESHOLD_MAX = 32 * 1024 * 1024
"""glibc's largest mmap threshold on 64-bit systems; larger blocks are still mmapped."""
TRIM_THRESHOLD = 1 << 30


@functools.cache
def keep_freed_memory() -> bool:
    """Apply the malloc settings once per process; False where the C library has no mallopt (not glibc)."""
    try:
        mallopt = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6").mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    return bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_MAX)) and bool(mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD))

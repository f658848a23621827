"""Keep freed memory in the process: repeated offline runs reuse it instead of faulting in new.

A run allocates and frees a few MB of trajectories and schedules. glibc's malloc
serves blocks that large with fresh ``mmap`` pages and returns them at ``free``, so
every run pays a page fault per 4 KB on first touch — on this virtual machine about
3 ms of a 20 s run's 5 ms (measured with the same run back to back). Raising the
``mmap`` and trim thresholds (glibc ``mallopt``) keeps such blocks in the heap for
reuse. The results are unaffected; the process keeps up to the trim threshold of
freed memory. ``TCOPC_MALLOC_TUNING=0`` leaves malloc as it is; other C libraries are
left alone.
"""

from __future__ import annotations

import ctypes
import os

__all__ = ["keep_freed_memory", "MMAP_THRESHOLD", "TRIM_THRESHOLD"]

#: glibc's mallopt parameters.
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
#: Blocks up to this size (bytes) come from the heap (a 20 s run's arrays: < 1 MB each).
MMAP_THRESHOLD = 64 << 20
#: Freed heap memory kept before it is returned to the system, bytes.
TRIM_THRESHOLD = 256 << 20

_done = False


def keep_freed_memory() -> bool:
    """Apply the thresholds once per process; whether they are in effect."""
    global _done
    if _done:
        return True
    if os.environ.get("TCOPC_MALLOC_TUNING", "1") == "0":
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):   # not glibc
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    ok = bool(mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and \
        bool(mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD))
    _done = ok
    return ok

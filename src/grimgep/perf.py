"""Process-level performance settings used by grimgep's entry points (training, benchmarks)."""

from __future__ import annotations

import ctypes
import ctypes.util
import functools

# glibc mallopt parameters (malloc.h)
_M_TRIM_THRESHOLD, _M_TOP_PAD, _M_MMAP_THRESHOLD = -1, -2, -3


@functools.cache
def tune_malloc(mmap_threshold: int = 32 << 20, trim_threshold: int = 1 << 30, top_pad: int = 64 << 20) -> bool:
    """Keep freed tensor memory in the process instead of returning it to the OS.

    Training allocates and frees the same multi-megabyte activation and gradient buffers at
    every gradient step. With glibc's defaults, many of them are ``mmap``-ed or trimmed away
    on ``free`` and page-faulted back on the next step, which made the SAC step time vary by
    up to a third here. This raises glibc's mmap and trim thresholds (a peak-sized heap stays
    resident). It is process-wide; called once by ``grimgep train``/``sweep`` workers and the
    benchmarks, for every implementation they compare. Returns False (and changes nothing)
    where the C library is not glibc.
    """
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    ok = mallopt(_M_MMAP_THRESHOLD, mmap_threshold) == 1
    ok &= mallopt(_M_TRIM_THRESHOLD, trim_threshold) == 1
    ok &= mallopt(_M_TOP_PAD, top_pad) == 1
    return bool(ok)

"""Keep freed memory in the process heap so that large per-frame arrays are not page-faulted in
again for every frame (glibc only; elsewhere a no-op).

glibc's ``malloc`` serves a block above its mmap threshold (32 MiB at most) with a fresh
``mmap`` and hands it back to the kernel on ``free``; a 1080p frame makes dozens of such arrays
(the completion's 1/2-scale features, the full-resolution warps), and touching each new page
costs a fault. :func:`retain_freed_memory` turns both off for the whole process
(``M_MMAP_MAX = 0``, ``M_TRIM_THRESHOLD`` large): freed blocks stay in the heap and the next
frame reuses them. Measured with ``benchmarks/speed_learned.py`` (``--system-malloc`` for the
baseline: learned 2.07 against 3.08 s a 1080p pair back to back, sgbm 1.93 against 2.31).

It also caps glibc's arenas at ``_ARENAS`` (``M_ARENA_MAX``): by default every thread that
allocates (decode, writer, the propagation's second view) gets an arena of its own, and with
freed blocks kept each arena holds its own peak, so the process keeps the sum of the threads'
peaks instead of the peak of their sum. The per-frame arrays are large and few, so the shared
arena's lock costs nothing measurable. The 1080p learned pipeline's peak
(``benchmarks/speed_pipeline.py``): 3,155 MiB over 20 frames with an arena per thread, 2,732
with two; over 40 frames, 2,201 with two and 2,111 with one, at the same speed (2.99 and 2.94 s
a frame).

It changes the process, so the CLI calls it (its process is its own); a library user may.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import platform

log = logging.getLogger(__name__)

__all__ = ["retain_freed_memory"]

_M_TRIM_THRESHOLD = -1  # glibc's mallopt parameter numbers (malloc.h)
_M_MMAP_MAX = -4
_M_ARENA_MAX = -8
_ARENAS = 1
_TRIM_THRESHOLD = 2**31 - 1  # bytes (mallopt takes an int): the top of the heap is kept

_done = False


def retain_freed_memory() -> bool:
    """Make glibc's ``malloc`` keep freed memory for reuse (module docstring). Returns whether
    the setting is in force (False where the C library is not glibc or refuses)."""
    global _done
    if _done:
        return True
    if platform.system() != "Linux" or platform.libc_ver()[0] != "glibc":
        log.debug("heap: not glibc, malloc left as it is")
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # pragma: no cover - a glibc without mallopt
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    ok = (
        mallopt(_M_MMAP_MAX, 0) == 1
        and mallopt(_M_TRIM_THRESHOLD, _TRIM_THRESHOLD) == 1
        and mallopt(_M_ARENA_MAX, _ARENAS) == 1
    )
    _done = ok
    log.debug("heap: freed memory %s", "kept for reuse" if ok else "handling unchanged (mallopt refused)")
    return ok

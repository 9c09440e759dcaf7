"""Thread pools of a run, set deliberately (``--threads N``).

The stages run one after another, each with its own pool: torch's intra-op pool (the learned
backends), OpenCV's (SGBM, resizing, the auto range), numba's (the view synthesis kernels). Left
alone each sizes itself to every core, and their idle workers spin for a while after each
parallel region: beside another busy process that oversubscribes the cores (measured by
``benchmarks/threads_busy.py``). :func:`thread_limits` caps every pool at ``N`` for the duration
of a run and restores the previous sizes afterwards (no process-wide setting is left changed).
FFmpeg's decoder and encoder threads keep FFmpeg's defaults.
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
import threading
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import cv2

log = logging.getLogger(__name__)

__all__ = ["default_threads", "thread_limits", "limit_this_thread", "in_parallel", "split_rows"]

# Threads for the work a frame's stages run side by side (two views, two halves of the rows):
# started once and kept (starting two threads for each of some 50 parallel steps a frame cost
# 0.4 ms each, several ms on busy cores). Both stages that run at once (the disparity and the
# writer thread) may use them; calls from these threads run inline (no nesting, no deadlock).
SIDE_WORKERS = 4  # at least; as many as the cores where there are more
_side_pool: ThreadPoolExecutor | None = None
_side_lock = threading.Lock()
_side_local = threading.local()


def _mark_side_thread() -> None:
    _side_local.inside = True


def _forget_side_pool() -> None:
    """In a forked child (a DataLoader worker): the parent's threads are not there, so a pool of
    them would take work and never run it; the child starts its own when it needs one."""
    global _side_pool, _side_lock
    _side_pool, _side_lock = None, threading.Lock()


if hasattr(os, "register_at_fork"):  # POSIX
    os.register_at_fork(after_in_child=_forget_side_pool)


def _pool() -> ThreadPoolExecutor:
    global _side_pool
    with _side_lock:
        if _side_pool is None:
            workers = max(SIDE_WORKERS, default_threads())
            _side_pool = ThreadPoolExecutor(workers, "s2v-side", initializer=_mark_side_thread)
        return _side_pool


def in_parallel(*calls: Callable[[], Any]) -> list[Any]:
    """The results of ``calls``, run at once: the first on this thread, the others on the
    shared side threads (for work that releases the GIL: compiled kernels, OpenCV, numpy on large
    arrays). From a side thread they run one after another. Every call has finished when this
    returns or raises (the first exception, in call order, is raised).

    The side calls should not compute with torch: torch's work on a side thread starts an OpenMP
    team that the thread keeps, and the main thread's later torch work ran slower beside it (the
    1080p completion network 0.44 -> 0.69 s)."""
    if len(calls) < 2 or getattr(_side_local, "inside", False):
        return [c() for c in calls]
    futures = [_pool().submit(c) for c in calls[1:]]
    try:
        first = calls[0]()
    finally:
        for f in futures:  # all of them finished before anything is raised or returned
            f.exception()
    return [first, *(f.result() for f in futures)]


def default_threads() -> int:
    """The cores this process may run on (``os.sched_getaffinity``, else ``os.cpu_count``)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def split_rows(fn: Callable[[int, int], None], rows: int, threads: int) -> None:
    """``fn(y0, y1)`` over ``[0, rows)`` in ``threads`` contiguous parts, side by side (for
    compiled kernels that release the GIL)."""
    parts = max(1, min(threads, rows))
    bounds = [rows * i // parts for i in range(parts + 1)]
    in_parallel(*(lambda i=i: fn(bounds[i], bounds[i + 1]) for i in range(parts)))


def limit_this_thread(n: int) -> None:
    """numba's thread count is per calling thread: cap it in a worker thread of the run too
    (the pipeline's writer thread runs the synthesis kernels)."""
    numba = sys.modules.get("numba")
    if numba is not None:
        numba.set_num_threads(min(n, numba.config.NUMBA_NUM_THREADS))


def _set_torch(torch, n: int) -> None:
    """``torch.set_num_threads(n)``, made to stick: numba's OpenMP layer (launched by its first
    ``set_num_threads``) can change the count torch reports while torch skips a set to the value
    it believes it has."""
    torch.set_num_threads(n)
    if torch.get_num_threads() != n:
        torch.set_num_threads(n + 1)
        torch.set_num_threads(n)


@contextlib.contextmanager
def thread_limits(n: int | None = None) -> Iterator[int]:
    """Cap torch's, OpenCV's and numba's pools at ``n`` threads (``None``: :func:`default_threads`)
    inside the block; yields ``n``. Libraries not imported yet are left alone (torch is imported
    by the learned backends before the run starts)."""
    n = n or default_threads()
    numba, torch = sys.modules.get("numba"), sys.modules.get("torch")
    # every old size first: setting one pool can change what another reports
    # (torch's first: numba's first call launches its OpenMP layer, which changes torch's count)
    old_torch: int = torch.get_num_threads() if torch is not None else 0
    old_cv = cv2.getNumThreads()
    old_numba = numba.get_num_threads() if numba is not None else None
    restore: list = []
    cv2.setNumThreads(n)
    restore.append(lambda: cv2.setNumThreads(old_cv))
    if numba is not None:
        numba.set_num_threads(min(n, numba.config.NUMBA_NUM_THREADS))
        restore.append(lambda: numba.set_num_threads(old_numba))
    if torch is not None:  # torch last, in both directions (see _set_torch)
        _set_torch(torch, n)
        restore.append(lambda: _set_torch(torch, old_torch))
    log.debug("threads: %d per pool (opencv%s%s)", n, ", torch" if torch else "", ", numba" if numba else "")
    try:
        yield n
    finally:
        for undo in restore:  # torch's last (see above)
            undo()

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
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor

import cv2

log = logging.getLogger(__name__)

__all__ = ["default_threads", "thread_limits", "limit_this_thread", "split_rows"]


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
    if parts == 1:
        fn(0, rows)
        return
    with ThreadPoolExecutor(parts) as pool:
        list(pool.map(lambda i: fn(bounds[i], bounds[i + 1]), range(parts)))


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

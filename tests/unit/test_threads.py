"""--threads: every pool capped for the run, the previous sizes restored (issue 9, item 8)."""

from __future__ import annotations

import cv2
import pytest
import torch

from stereo2view.config import build_config
from stereo2view.threads import default_threads, thread_limits


def test_thread_limits_cap_and_restore_every_pool():
    import numba

    numba.get_num_threads()  # launches numba's OpenMP layer, which changes torch's count once
    before = (cv2.getNumThreads(), torch.get_num_threads(), numba.get_num_threads())
    with thread_limits(1) as n:
        assert n == 1
        assert (cv2.getNumThreads(), torch.get_num_threads(), numba.get_num_threads()) == (1, 1, 1)
    assert (cv2.getNumThreads(), torch.get_num_threads(), numba.get_num_threads()) == before
    with thread_limits(None) as n:
        assert n == default_threads() >= 1


def test_threads_setting(tmp_path):
    assert build_config([tmp_path / "m.mp4"], {"threads": "1"}).runtime.threads == 1
    assert build_config([tmp_path / "m.mp4"], {}).runtime.threads is None


def test_in_parallel_runs_every_call_and_keeps_their_order():
    import threading
    import time

    from stereo2view.threads import in_parallel

    names: list[str] = []

    def call(i: int):
        def run():
            names.append(threading.current_thread().name)
            time.sleep(0.01)
            return i

        return run

    assert in_parallel(*(call(i) for i in range(5))) == [0, 1, 2, 3, 4]
    here = threading.current_thread().name
    assert names.count(here) == 1  # the first runs on the caller's thread, the others beside it
    assert sum(n.startswith("s2v-side") for n in names) == 4
    # nested calls from a side thread run there, one after another (no deadlock)
    inner = in_parallel(lambda: 0, lambda: in_parallel(lambda: threading.current_thread().name, lambda: 2))
    assert inner[1][0].startswith("s2v-side") and inner[1][1] == 2


def test_in_parallel_raises_once_every_call_has_finished():
    import time

    from stereo2view.threads import in_parallel

    done: list[int] = []

    def slow():
        time.sleep(0.05)
        done.append(1)

    def fail():
        raise RuntimeError("boom")

    with pytest.raises(RuntimeError, match="boom"):
        in_parallel(fail, slow)
    assert done == [1]
    with pytest.raises(RuntimeError, match="boom"):
        in_parallel(slow, fail)
    assert done == [1, 1]


def test_in_parallel_works_in_a_forked_child():
    """A forked process (a DataLoader worker) does not inherit the parent's side threads: it
    starts its own instead of waiting on a pool whose threads are gone."""
    import multiprocessing as mp
    import os

    from stereo2view.threads import in_parallel

    if not hasattr(os, "fork"):
        pytest.skip("no fork here")
    assert in_parallel(lambda: 1, lambda: 2) == [1, 2]  # the parent's pool exists now
    ctx = mp.get_context("fork")
    with ctx.Pool(1) as pool:
        result = pool.apply_async(_child_in_parallel).get(timeout=30)
    assert result == [3, 4]


def _child_in_parallel():
    from stereo2view.threads import in_parallel

    return in_parallel(lambda: 3, lambda: 4)

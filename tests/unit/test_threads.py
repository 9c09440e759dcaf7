"""--threads: every pool capped for the run, the previous sizes restored (issue 9, item 8)."""

from __future__ import annotations

import cv2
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

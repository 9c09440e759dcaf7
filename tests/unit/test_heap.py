"""stereo2view.heap: freed large blocks stay in the process (glibc), so the next frame reuses them."""

from __future__ import annotations

import platform
import subprocess
import sys

import pytest

from stereo2view.heap import retain_freed_memory

glibc = pytest.mark.skipif(
    platform.system() != "Linux" or platform.libc_ver()[0] != "glibc", reason="glibc's malloc only"
)

_RSS_MIB = """
def rss_mib():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * 4096 / 2**20
"""

_PROBE = (
    _RSS_MIB
    + """
import sys
import numpy as np
if sys.argv[1] == "keep":
    from stereo2view.heap import retain_freed_memory
    assert retain_freed_memory()
before = rss_mib()
a = np.ones(200 * 2**20, np.uint8)  # 200 MiB, above any mmap threshold
del a
print(rss_mib() - before)
"""
)


def _kept_after_free(mode: str) -> float:
    out = subprocess.run([sys.executable, "-c", _PROBE, mode], capture_output=True, text=True, check=True)
    return float(out.stdout)


@glibc
def test_freed_block_stays_resident_only_when_retained():
    assert _kept_after_free("system") < 50  # glibc's default: the block went back to the kernel
    assert _kept_after_free("keep") > 150  # kept in the heap for the next frame


@glibc
def test_retain_is_idempotent():
    assert retain_freed_memory() and retain_freed_memory()


_THREADS_PROBE = (
    _RSS_MIB
    + """
import threading
import numpy as np
from stereo2view.heap import retain_freed_memory
assert retain_freed_memory()
turns = [threading.Event() for _ in range(5)]
turns[0].set()
done = threading.Event()
def work(i):
    turns[i].wait()
    a = np.ones(40 * 2**20, np.uint8)  # this thread's per-frame array, freed before the next one's
    del a
    turns[i + 1].set()
    done.wait()  # alive until all have run, so each keeps the arena it was given
before = rss_mib()
threads = [threading.Thread(target=work, args=(i,)) for i in range(4)]
for t in threads:
    t.start()
turns[4].wait()
print(rss_mib() - before)
done.set()
for t in threads:
    t.join()
"""
)


@glibc
def test_threads_share_the_kept_memory():
    """Four threads' 40 MiB peaks, one after another: with an arena each the process would keep
    160 MiB; the one shared arena keeps one of them."""
    out = subprocess.run([sys.executable, "-c", _THREADS_PROBE], capture_output=True, text=True, check=True)
    assert 30 < float(out.stdout) <= 55

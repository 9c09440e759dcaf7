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

_PROBE = """
import sys
import numpy as np
if sys.argv[1] == "keep":
    from stereo2view.heap import retain_freed_memory
    assert retain_freed_memory()
def rss_mib():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * 4096 / 2**20
before = rss_mib()
a = np.ones(200 * 2**20, np.uint8)  # 200 MiB, above any mmap threshold
del a
print(rss_mib() - before)
"""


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

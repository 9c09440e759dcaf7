"""Speed and memory of a backend on a synthetic stereo pair with exact signed ground truth.

Convention: ``d = x_L - x_R`` in px; the synthetic scene spans the requested signed range.

The scene is layered: a background whose disparity varies with the row (``dmin`` at the top to
the range centre at the bottom) and a few textured rectangles at constant disparities up to
``dmax``, nearer ones drawn last. Each layer has its own multi-octave noise texture in left-view
coordinates; view ``p`` (0 = left, 1 = right) samples it at ``x + p * d``, so the left GT is exact.

Memory: ``rss_before_mib`` is the resident size with the backend and the pair loaded,
``peak_rss_mib`` the high-water RSS (``getrusage``) over the warm-up and timed runs: on Linux the
high-water mark is reset first (``/proc/self/clear_refs``), elsewhere it is the process's
lifetime peak (``peak_rss_since_start``). ``tracemalloc_peak_mib`` is the peak of traced
allocations (Python and numpy; not OpenCV's or torch's own allocators) during one untimed warm-up
run.
"""

from __future__ import annotations

import logging
import resource
import sys
import time
import tracemalloc
from collections.abc import Mapping
from typing import Any

import numpy as np

from ..errors import S2VError
from ..synthetic import synthetic_pair
from ..types import DisparityRange
from .disparity_eval import create_backends
from .metrics import disparity_metrics

log = logging.getLogger(__name__)


def peak_rss_mib() -> float:
    """Process high-water RSS, MiB: ``VmHWM`` on Linux, else ``getrusage``. Not ``getrusage`` on
    Linux: its ``ru_maxrss`` survives ``exec``, so a benchmark started by a larger process (a
    subprocess of another benchmark) would report its parent's size at the fork."""
    hwm = _status_mib("VmHWM")
    if hwm is not None:
        return hwm
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return rss / 2**20 if sys.platform == "darwin" else rss / 1024.0  # bytes on macOS, KiB on Linux


def current_rss_mib() -> float | None:
    """Current RSS (``VmRSS`` on Linux), MiB; None where unknown."""
    return _status_mib("VmRSS")


def _status_mib(key: str) -> float | None:
    """A ``kB`` line of ``/proc/self/status`` (Linux), MiB; None where there is none."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(key + ":"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return None


def _reset_peak_rss() -> bool:
    """Reset the high-water RSS to the current RSS (Linux ``clear_refs`` 5); False if unsupported."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False


def benchmark_backend(
    name: str,
    width: int = 1920,
    height: int = 1080,
    drange: DisparityRange | None = None,
    repeat: int = 3,
    *,
    trace_memory: bool = True,
    backend_kwargs: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Time ``create_backend(name).estimate`` on a synthetic ``width x height`` pair.

    Returns seconds per run (``seconds`` list, ``median_s``, ``min_s``), the memory figures of the
    module docstring and the accuracy on the synthetic GT (``dense``/``valid`` metrics).
    """
    drange = drange or DisparityRange(-100, 100)
    if repeat < 1:
        raise S2VError(f"repeat must be >= 1, got {repeat}")
    backend = create_backends([name], {name: backend_kwargs or {}})[name]
    pair, gt = synthetic_pair(width, height, drange)
    rss_before = current_rss_mib()
    reset = _reset_peak_rss()  # so the peak below is the estimates' own, not the scene generator's
    out: dict[str, Any] = {
        "model": name,
        "version": getattr(backend, "version", ""),
        "size": [width, height],
        "range": [drange.dmin, drange.dmax],
        "repeat": repeat,
    }
    if trace_memory:
        tracemalloc.start()
        t0 = time.perf_counter()
        backend.estimate(pair, drange)
        out["warmup_s"] = time.perf_counter() - t0
        out["tracemalloc_peak_mib"] = tracemalloc.get_traced_memory()[1] / 2**20
        tracemalloc.stop()
    seconds = []
    disp = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        disp = backend.estimate(pair, drange)
        seconds.append(time.perf_counter() - t0)
        log.info("%s %dx%d [%s]: %.3f s", name, width, height, drange, seconds[-1])
    assert disp is not None
    out.update(
        {
            "seconds": seconds,
            "median_s": float(np.median(seconds)),
            "min_s": float(min(seconds)),
            "rss_before_mib": rss_before,
            "peak_rss_mib": peak_rss_mib(),
            "peak_rss_since_start": not reset,
            "dense": disparity_metrics(disp.left, gt),
            "valid": disparity_metrics(disp.left, gt, valid=disp.valid),
        }
    )
    return out

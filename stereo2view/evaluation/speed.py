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

import cv2
import numpy as np

from ..errors import S2VError
from ..types import DisparityRange, StereoPair
from .disparity_eval import create_backends
from .metrics import disparity_metrics

log = logging.getLogger(__name__)


def _texture(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """Multi-octave noise texture, ``(H, W, 3)`` float32 in ``[0, 1]``."""
    tex = np.zeros((h, w, 3), np.float32)
    for octave in range(2, 8):
        cells = 2**octave
        small = rng.random((max(2, h * cells // w), cells, 3), dtype=np.float32)
        tex += cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC) / (1.5 ** (8 - octave))  # type: ignore[arg-type]
    tex -= tex.min()
    return tex / max(float(tex.max()), 1e-6)


def synthetic_pair(
    width: int, height: int, drange: DisparityRange, seed: int = 0
) -> tuple[StereoPair, np.ndarray]:
    """A layered synthetic pair spanning ``drange`` and its exact left GT ``(H, W)`` float32."""
    if width < 8 or height < 8:
        raise S2VError(f"synthetic pair must be at least 8x8, got {width}x{height}")
    drange.check_fits(width)
    rng = np.random.default_rng(seed)
    mid = 0.5 * (drange.dmin + drange.dmax)
    ys, xs = np.mgrid[0:height, 0:width].astype(np.float32)  # (H, W) each
    # (disparity map, rectangle x0, y0, x1, y1 in left-view coordinates or None = everywhere)
    layers: list[tuple[np.ndarray, tuple[float, float, float, float] | None]] = [
        (
            np.broadcast_to(
                np.linspace(drange.dmin, mid, height, dtype=np.float32)[:, None], (height, width)
            ),
            None,
        )
    ]
    n_rect = 4
    for k in range(n_rect):
        d = mid + (drange.dmax - mid) * (k + 1) / n_rect
        x0, y0 = rng.uniform(0.05, 0.6) * width, rng.uniform(0.05, 0.6) * height
        x1, y1 = x0 + rng.uniform(0.15, 0.35) * width, y0 + rng.uniform(0.15, 0.35) * height
        layers.append((np.full((height, width), d, np.float32), (x0, y0, x1, y1)))
    pad = int(np.ceil(max(abs(drange.dmin), abs(drange.dmax)))) + 2  # texture column of left x = 0
    textures = [_texture(rng, height, width + 2 * pad) for _ in layers]

    views = []
    gt = np.zeros((height, width), np.float32)
    for p in (0.0, 1.0):
        img = np.zeros((height, width, 3), np.float32)
        for (d, rect), tex in zip(layers, textures, strict=True):  # type: ignore[assignment]
            xl = xs + p * d  # (H, W) left-view column of each pixel of view p on this layer
            if rect is None:
                vis = np.ones((height, width), bool)
            else:
                vis = (xl >= rect[0]) & (xl < rect[2]) & (ys >= rect[1]) & (ys < rect[3])
            col = cv2.remap(tex, xl + pad, ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
            img[vis] = col[vis]
            if p == 0.0:
                gt[vis] = d[vis]  # type: ignore[index]
        views.append(img)
    return StereoPair(views[0], views[1]), gt


def _peak_rss_mib() -> float:
    """Process high-water RSS (``getrusage``), MiB."""
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return rss / 2**20 if sys.platform == "darwin" else rss / 1024.0  # bytes on macOS, KiB on Linux


def _current_rss_mib() -> float | None:
    """Current RSS (``VmRSS`` on Linux), MiB; None where unknown."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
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
    rss_before = _current_rss_mib()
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
            "peak_rss_mib": _peak_rss_mib(),
            "peak_rss_since_start": not reset,
            "dense": disparity_metrics(disp.left, gt),
            "valid": disparity_metrics(disp.left, gt, valid=disp.valid),
        }
    )
    return out

"""Compiled refinement input of the completion network (numba): the first layer of
:meth:`.completion.CompletionNet._refine`, i.e. ``warp_errors`` of the luma and the stride-2 2x2
convolution of those planes and of the image, bias included, one pair of full-resolution rows at
a time. The torch path (the reference: training, CUDA) makes each band's warp positions, gathers,
lerp, five error planes and two convolutions' layout copies; here they stay in two rows' buffers.
The values equal the torch path's to float32 rounding (the sums run in another order).

The kernel fills the rows ``[y0, y1)`` of its output and releases the GIL: callers split the rows
over threads (:func:`split_rows`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numba import njit

__all__ = ["refine_input_kernel", "split_rows"]


def split_rows(fn: Callable[[int, int], None], rows: int, threads: int) -> None:
    """``fn(y0, y1)`` over ``[0, rows)`` in ``threads`` contiguous parts, side by side."""
    parts = max(1, min(threads, rows))
    bounds = [rows * i // parts for i in range(parts + 1)]
    if parts == 1:
        fn(0, rows)
        return
    with ThreadPoolExecutor(parts) as pool:
        list(pool.map(lambda i: fn(bounds[i], bounds[i + 1]), range(parts)))


@njit(cache=True, nogil=True, inline="always")
def _luma(img, y, x):
    return (img[0, y, x] + img[1, y, x] + img[2, y, x]) / np.float32(3.0)


@njit(cache=True, nogil=True, inline="always")
def _lerp(a, b, t):
    # torch.lerp's two-sided formula (exact at both ends)
    if t < 0.5:
        return a + t * (b - a)
    return b - (b - a) * (np.float32(1.0) - t)


@njit(cache=True, nogil=True, fastmath={"contract"})
def refine_input_kernel(img, oth, d, wt, bias, radius, y0, y1, out):
    """Rows ``[y0, y1)`` of ``out`` ``(H/2, W/2, C)`` float32: the refinement's first convolution
    of the warp errors and the image. ``img``/``oth`` ``(3, H, W)`` float32: the normalised
    reference and other view; ``d`` ``(H, W)`` float32: the current map in px, ``d = x_ref -
    x_other`` (the match of ``x`` is ``x - d``, linear between columns, zero outside); ``wt``
    ``(K, C)``: input ``k = 4 p + 2 i + j`` (plane ``p``: errors at offsets ``-R..R``, then the 3
    image channels; pixel ``(i, j)`` of the 2x2 window); ``bias`` ``(C,)``.

    Error plane ``o + R`` at ``x`` is ``|luma_ref(x) - warped(x - o)|``, ``warped(x') =
    luma_oth(x' - d(x'))`` (0 where ``x' - o`` leaves the row), as
    :func:`.completion.warp_errors` computes it on the channel-mean luma."""
    _, _, w = img.shape
    k_in, c_out = wt.shape
    n_err = 2 * radius + 1
    w2 = w // 2
    ref = np.empty(w, np.float32)
    other = np.zeros(w + 2, np.float32)  # one zero column each side (torch: F.pad(other, (1, 1)))
    warped = np.zeros(w + 2 * radius, np.float32)  # radius zero columns each side
    vals = np.empty((k_in, w2), np.float32)  # the layer's inputs along a half-resolution row
    acc = np.empty((c_out, w2), np.float32)
    for y2 in range(y0, y1):
        for i in range(2):
            y = 2 * y2 + i
            for x in range(w):
                ref[x] = _luma(img, y, x)
                other[x + 1] = _luma(oth, y, x)
            for x in range(w):
                pos = (np.float32(x) - d[y, x]) + np.float32(1.0)
                x0 = math.floor(pos)
                frac = np.float32(pos - x0)  # exact: the fraction of a float32
                i0 = min(max(x0, 0), w)
                warped[x + radius] = _lerp(other[i0], other[i0 + 1], frac)
            for j in range(2):
                for p in range(n_err):  # offset o = p - radius: warped(x - o)
                    row = vals[4 * p + 2 * i + j]
                    for x2 in range(w2):
                        x = 2 * x2 + j
                        row[x2] = abs(ref[x] - warped[x + 2 * radius - p])
                for ch in range(3):
                    row = vals[4 * (n_err + ch) + 2 * i + j]
                    for x2 in range(w2):
                        row[x2] = img[ch, y, 2 * x2 + j]
        # Along the row (the innermost loop vectorises), then out in channels-last order.
        for c in range(c_out):
            acc[c, :] = bias[c]
        for k in range(k_in):
            v = vals[k]
            for c in range(c_out):
                wk = wt[k, c]
                a = acc[c]
                for x2 in range(w2):
                    a[x2] += wk * v[x2]
        for x2 in range(w2):
            for c in range(c_out):
                out[y2, x2, c] = acc[c, x2]

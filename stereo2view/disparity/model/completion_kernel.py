"""Compiled refinement input of the completion network (numba): the first layer of
:meth:`.completion.CompletionNet._refine`, i.e. ``warp_errors`` of the luma, the stride-2 2x2
convolution of those planes and of the image (bias included) and its activation, written with the
1/2-scale features into the next layer's input, one pair of full-resolution rows at a time. The
torch path (the reference: training, CUDA) makes each band's warp positions, gathers, lerp, five
error planes, two convolutions' layout copies, the dtype change, the activation and the
concatenation; here they stay in two rows' buffers. The values equal the torch path's to float32
rounding (the sums run in another order; in bf16 a value on a rounding boundary can round the
other way).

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


@njit(cache=True, nogil=True, inline="always")
def _to_bf16(bits):
    """float32 bit patterns (uint32) -> bfloat16 ones, rounded to nearest even (finite values)."""
    return np.uint16((bits + np.uint32(0x7FFF) + ((bits >> np.uint32(16)) & np.uint32(1))) >> np.uint32(16))


@njit(cache=True, nogil=True)
def _store_row(acc, bias, slope, skip_row, bf16, out_row, scratch):
    """``out_row`` ``(W/2, C + S)`` = the leaky ReLU of ``acc`` ``(C, W/2)`` + ``bias``, then the
    ``skip_row`` ``(W/2, S)`` channels (torch: ``cat([leaky_relu(y), x2], 1)`` in the layer's dtype;
    in bf16 ``y`` is rounded first and the activation of a negative value rounded again, as
    torch's ``leaky_relu_`` on a bf16 tensor). Branch-free passes over the row (they vectorise);
    ``scratch``: float32, ``2 W/2 C`` entries."""
    c_out, w2 = acc.shape
    n = w2 * c_out
    y = scratch[:n]  # channels-last order
    for x2 in range(w2):
        for c in range(c_out):
            y[x2 * c_out + c] = acc[c, x2] + bias[c]
    if bf16:
        low = scratch[n : 2 * n]  # the activation of the rounded value, for the negative ones
        y_bits, low_bits = y.view(np.uint32), low.view(np.uint32)
        for i in range(n):
            low_bits[i] = np.uint32(_to_bf16(y_bits[i])) << np.uint32(16)  # y rounded to bf16, exact
        for i in range(n):
            low[i] = low[i] * slope
        for x2 in range(w2):
            for c in range(c_out):
                i = x2 * c_out + c
                b = _to_bf16(y_bits[i])
                negative = (b & np.uint16(0x8000)) != 0 and (b & np.uint16(0x7FFF)) != 0  # not -0
                out_row[x2, c] = _to_bf16(low_bits[i]) if negative else b
    else:
        for x2 in range(w2):
            for c in range(c_out):
                v = y[x2 * c_out + c]
                out_row[x2, c] = v if v > 0 else v * slope
    out_row[:, c_out:] = skip_row


@njit(cache=True, nogil=True, fastmath={"contract"})
def refine_input_kernel(img, oth, d, wt, bias, radius, slope, skip, bf16, y0, y1, out):
    """Rows ``[y0, y1)`` of ``out`` ``(H/2, W/2, C + S)``: the refinement's first layer (the
    convolution of the warp errors and the image, its leaky ReLU) and then ``skip`` ``(H/2, W/2,
    S)``, the 1/2-scale features it is concatenated with: float32, or bf16 bit patterns as uint16
    where ``bf16``. ``img``/``oth`` ``(3, H, W)`` float32: the normalised reference and other
    view; ``d`` ``(H, W)`` float32: the current map in px, ``d = x_ref - x_other`` (the match of
    ``x`` is ``x - d``, linear between columns, zero outside); ``wt`` ``(K, C)``: input ``k = 4 p
    + 2 i + j`` (plane ``p``: errors at offsets ``-R..R``, then the 3 image channels; pixel ``(i,
    j)`` of the 2x2 window); ``bias`` ``(C,)``; ``slope``: the activation's negative slope.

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
    scratch = np.empty(2 * w2 * c_out, np.float32)
    slope32 = np.float32(slope)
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
        acc[:] = 0.0
        for k in range(k_in):
            v = vals[k]
            for c in range(c_out):
                wk = wt[k, c]
                a = acc[c]
                for x2 in range(w2):
                    a[x2] += wk * v[x2]
        _store_row(acc, bias, slope32, skip[y2], bf16, out[y2], scratch)

"""Compiled refinement input of the completion network (numba): the first layer of
:meth:`.completion.CompletionNet._refine`, i.e. ``warp_errors`` of the luma, the stride-2 2x2
convolution of those planes and of the image (bias included) and its activation, written with the
1/2-scale features into the next layer's input, one pair of full-resolution rows at a time. The
torch path (the reference: training, CUDA) makes each band's warp positions, gathers, lerp, five
error planes, two convolutions' layout copies, the dtype change, the activation and the
concatenation; here they stay in two rows' buffers. The values equal the torch path's to float32
rounding (the sums run in another order; in bf16 a value on a rounding boundary can round the
other way).

Also :func:`up2_cat_kernel`: a decoder's bilinear 2x upsampling and its concatenation with the
skip features in one pass (torch makes the upsampled tensor, then copies it and the skip).

Each kernel fills the rows ``[y0, y1)`` of its output and releases the GIL: callers split the rows
over threads (:func:`stereo2view.threads.split_rows`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["refine_input_kernel", "up2_cat_kernel"]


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


@njit(cache=True, nogil=True, inline="always")
def _up2_taps(o, n):
    """Bilinear 2x upsampling (``align_corners=False``) of an axis of ``n``: output ``o``'s two
    source indices and the second's weight (torch's ``area_pixel_compute_source_index``)."""
    if o == 0:
        return 0, 0, np.float32(0.0)
    k = o // 2
    if o % 2 == 0:  # source k - 0.25
        return k - 1, k, np.float32(0.75)
    return k, min(k + 1, n - 1), np.float32(0.25)  # source k + 0.25


@njit(cache=True, nogil=True)
def up2_cat_kernel(x, skip, bf16, y0, y1, out):
    """Rows ``[y0, y1)`` of ``out`` ``(2h, 2w, C + S)``: ``x`` ``(h, w, C)`` upsampled 2x
    (bilinear, ``align_corners=False``), then ``skip`` ``(2h, 2w, S)``: torch's
    ``cat([interpolate(x, scale_factor=2), skip], 1)`` in channels-last, float32 or bf16 bit
    patterns as uint16 where ``bf16`` (the four taps summed in float32, rounded to nearest even)."""
    h, w, c = x.shape
    rows = np.empty((2, w * c), np.float32)  # the two source rows, as float32
    row_bits = rows.view(np.uint32)
    line = np.empty(2 * w * c, np.float32)  # the output row's upsampled channels
    line_bits = line.view(np.uint32)
    for oy in range(y0, y1):
        a, b, lb = _up2_taps(oy, h)
        la = np.float32(1.0) - lb
        for r, src in ((0, a), (1, b)):
            flat = x[src].reshape(w * c)
            if bf16:
                for i in range(w * c):
                    row_bits[r, i] = np.uint32(flat[i]) << np.uint32(16)
            else:
                for i in range(w * c):
                    rows[r, i] = flat[i]
        top, bottom = rows[0], rows[1]
        for ox in range(2 * w):
            p, q, lq = _up2_taps(ox, w)
            lp = np.float32(1.0) - lq
            w00, w01, w10, w11 = la * lp, la * lq, lb * lp, lb * lq
            # slices from 0: no wraparound test in the inner loop, which then vectorises
            t0, t1 = top[p * c : p * c + c], top[q * c : q * c + c]
            b0, b1 = bottom[p * c : p * c + c], bottom[q * c : q * c + c]
            o = line[ox * c : ox * c + c]
            for ch in range(c):
                o[ch] = w00 * t0[ch] + w01 * t1[ch] + w10 * b0[ch] + w11 * b1[ch]
        dst = out[oy]
        if bf16:
            for ox in range(2 * w):
                src_bits = line_bits[ox * c : ox * c + c]
                d_row = dst[ox]
                for ch in range(c):
                    d_row[ch] = _to_bf16(src_bits[ch])
        else:
            for ox in range(2 * w):
                d_row = dst[ox]
                src_f = line[ox * c : ox * c + c]
                for ch in range(c):
                    d_row[ch] = src_f[ch]
        dst[:, c:] = skip[oy]

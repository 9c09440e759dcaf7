"""Compiled sub-pixel fit (numba): :func:`.subpixel.refine_subpixel` in one pass over the rows.

The OpenCV reference makes a dozen full-size planes per map (three remaps, their differences,
squares and box filters, the gradient, its box filter, the inside mask and its erosion, the
curvature, the step); here each row's three costs, squared gradient and inside flag are made
once, summed along the row and kept in a ring of ``window`` rows, and each output row sums the
ring's columns. The same arithmetic: OpenCV's remap interpolates linearly in float64 (borders
replicated), the box sums run in float64 with reflected borders (OpenCV's default) and are
scaled by the window's area, the inside mask is eroded with replicated borders. So the values
equal the reference's up to the order of the float64 sums (on a 1080p frame of the speed clip:
all but 10 of 2.1 M pixels, those within 8e-6 px). The inner loops run in passes along the row
so that LLVM vectorises them (the positions, the lerp, the sums); only the gather is scalar.
1080p, one map, 2-core AMX Xeon: 73-76 -> 45 ms.

Maps smaller than the window (in either direction) go to the reference: the ring needs the
reflected rows to be rows of the window.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["subpixel_kernel"]


@njit(cache=True, nogil=True, inline="always")
def _reflect101(i, n):
    if i < 0:
        return -i
    if i >= n:
        return 2 * n - 2 - i
    return i


@njit(cache=True, nogil=True)
def _row_box(v, r, padded, out):
    """``out[x]`` = float64 sum of ``v`` over ``x - r .. x + r``, borders reflected (101): one
    vectorised pass per window column (OpenCV keeps a running sum: the same to float64
    rounding)."""
    w = v.shape[0]
    for x in range(w):
        padded[r + x] = v[x]
    for k in range(1, r + 1):
        padded[r - k] = v[_reflect101(-k, w)]
        padded[r + w - 1 + k] = v[_reflect101(w - 1 + k, w)]
    out[:] = padded[0:w]
    for j in range(1, 2 * r + 1):
        sh = padded[j : j + w]
        for x in range(w):
            out[x] += sh[x]


@njit(cache=True, nogil=True)
def subpixel_kernel(d, a, b, sign, window, step, min_texture, out):
    """``out`` ``(H, W)`` float32: ``d`` moved by the parabola fit of :func:`.subpixel.refine_subpixel`
    (``a``/``b``: the reference and the other view's greys, finite; ``sign`` -1 or +1). Needs
    ``H, W >= window``."""
    h, w = d.shape
    r = window // 2
    slots = window
    scale = 1.0 / (window * window)
    step32 = np.float32(step)
    offsets = (np.float32(sign * -step), np.float32(0.0), np.float32(sign * step))
    hi_inside = np.float32(w - 1 - step)
    sums = np.empty((4, slots, w), np.float64)  # per plane (3 costs, texture), rows' horizontal sums
    flags = np.empty((slots, w), np.uint8)  # rows' horizontal minima of the inside flag
    plane = np.empty((4, w), np.float32)
    inside = np.empty(w + 2 * r, np.uint8)  # replicated r columns each side
    padded = np.empty(w + 2 * r, np.float64)
    acc = np.empty((4, w), np.float64)
    ok = np.empty(w, np.uint8)
    box_rows = np.empty(window, np.int64)  # ring slots of the box's rows (reflected)
    min_rows = np.empty(window, np.int64)  # and of the erosion's (replicated)
    bases = np.empty(w, np.float32)
    frac = np.empty(w, np.float64)
    lo = np.empty(w, np.int64)
    hi = np.empty(w, np.int64)
    v0 = np.empty(w, np.float32)
    v1 = np.empty(w, np.float32)
    computed = -1
    for y in range(h):
        while computed < min(y + r, h - 1):
            computed += 1
            yy = computed
            slot = yy % slots
            ar, br, dr = a[yy], b[yy], d[yy]
            for x in range(w):
                base = np.float32(x) + np.float32(sign) * dr[x]
                bases[x] = base
                inside[r + x] = 1 if (base >= step32) and (base <= hi_inside) else 0
            for k in range(3):  # in passes: the positions and the lerp vectorise, the gather not
                off = offsets[k]
                for x in range(w):
                    pos = bases[x] + off
                    fl = np.floor(pos)
                    frac[x] = np.float64(pos - fl)
                    i0 = min(max(np.int64(fl), -1), w - 1)
                    lo[x] = max(i0, 0)
                    hi[x] = min(i0 + 1, w - 1)
                for x in range(w):
                    v0[x] = br[lo[x]]
                    v1[x] = br[hi[x]]
                pk = plane[k]
                for x in range(w):
                    f = frac[x]
                    v = np.float32(np.float64(v0[x]) * (1.0 - f) + np.float64(v1[x]) * f)
                    diff = ar[x] - v
                    pk[x] = diff * diff
            plane[3, 0] = 0.0  # reflected borders: the central difference is 0 there
            plane[3, w - 1] = 0.0
            for x in range(1, w - 1):
                g = np.float32(0.5) * ar[x + 1] - np.float32(0.5) * ar[x - 1]
                plane[3, x] = g * g
            for k in range(4):
                _row_box(plane[k], r, padded, sums[k, slot])
            for j in range(r):
                inside[j] = inside[r]
                inside[r + w + j] = inside[r + w - 1]
            fl = flags[slot]
            fl[:] = inside[0:w]
            for j in range(1, 2 * r + 1):
                sh = inside[j : j + w]
                for x in range(w):
                    fl[x] = min(fl[x], sh[x])
        for i in range(window):
            box_rows[i] = _reflect101(y - r + i, h) % slots
            min_rows[i] = min(max(y - r + i, 0), h - 1) % slots
        ok[:] = flags[min_rows[0]]
        for i in range(1, window):
            f = flags[min_rows[i]]
            for x in range(w):
                ok[x] = min(ok[x], f[x])
        for k in range(4):
            ak = acc[k]
            ak[:] = sums[k, box_rows[0]]
            for i in range(1, window):
                sk = sums[k, box_rows[i]]
                for x in range(w):
                    ak[x] += sk[x]
        ro, do = out[y], d[y]
        for x in range(w):
            c_minus = np.float32(acc[0, x] * scale)
            c_zero = np.float32(acc[1, x] * scale)
            c_plus = np.float32(acc[2, x] * scale)
            texture = np.float32(acc[3, x] * scale)
            curv = c_minus + c_plus
            curv -= np.float32(2.0) * c_zero
            delta = np.float32(0.0)
            if ok[x] and curv > np.float32(1e-7) and texture > np.float32(min_texture):
                delta = (c_minus - c_plus) * step32 / (np.float32(2.0) * curv)
                delta = min(max(delta, -step32), step32)
            ro[x] = do[x] + delta

"""Compiled Lanczos resampling along columns (numba): the right view's rows moved by a row offset.

``cv2.remap`` with ``INTER_LANCZOS4`` reads an 8x8 window a pixel; when only the rows move (the
map's ``x`` is the pixel's own column), seven of its eight columns weigh 1e-30 of the eighth, so
the result is the eight-row sum of the pixel's own column. This kernel computes that sum with
OpenCV's weights (``imgproc``'s ``interpolateLanczos4`` on its 1/32 px grid, the position rounded
to it as OpenCV does, half to even) in OpenCV's order, so the values are bit for bit
``cv2.remap``'s (a test checks) but for the 1e-30 the other columns add there (an exact 0 stays
0), at an eighth of the multiplications. Borders replicate.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["LANCZOS_TABLE", "lanczos_rows"]

_TAB = 32  # OpenCV's INTER_TAB_SIZE: fractional positions a pixel


def _lanczos_table() -> np.ndarray:
    """``(32, 8)`` float32 Lanczos4 weights, a row per 1/32 px (OpenCV's ``interpolateLanczos4``,
    float32 where it uses float)."""
    s45 = 0.70710678118654752440084436210485
    cs = ((1, 0), (-s45, -s45), (0, 1), (s45, -s45), (-1, 0), (s45, s45), (0, -1), (-s45, s45))
    tab = np.empty((_TAB, 8), np.float32)
    for f in range(_TAB):
        x = np.float32(f / _TAB)
        y0 = -(float(x) + 3) * np.pi * 0.25
        s0, c0 = np.sin(y0), np.cos(y0)
        co = np.empty(8, np.float32)
        total = np.float32(0)
        for i in range(8):
            y0_ = np.float32(x + 3 - i)
            if abs(y0_) >= np.finfo(np.float32).eps:
                y = -float(y0_) * np.pi * 0.25
                co[i] = np.float32((cs[i][0] * s0 + cs[i][1] * c0) / (y * y))
            else:
                co[i] = np.float32(1e30)  # the tap at the position itself (OpenCV's special case)
            total = np.float32(total + co[i])
        tab[f] = co * np.float32(1.0 / total)
    return tab


LANCZOS_TABLE = _lanczos_table()
# The horizontal weight of the pixel's own column (fraction 0), which OpenCV's 2-D weights carry.
_OWN_COLUMN = LANCZOS_TABLE[0, 3]


@njit(cache=True, nogil=True)
def _rows(src, field, y0, y1, tab, own, out):
    # Scalar element reads with unsigned indices: a per-pixel array view (``out[y, x]``) costs a
    # reference count, and a signed index a wraparound test (1080p RGB: 0.24 -> 0.12 s a thread).
    h, w, c = src.shape
    wr = np.empty(8, np.float32)
    rows = np.empty(8, np.uint64)
    for y in range(y0, y1):
        for x in range(w):
            ux = np.uint64(x)
            iy = np.int64(np.rint((np.float32(y) + field[np.uint64(y), ux]) * np.float32(_TAB)))
            top = (iy >> 5) - 3  # floor(position) - 3: the first of the eight rows
            f = np.uint64(iy & (_TAB - 1))
            for r in range(8):
                wr[r] = tab[f, np.uint64(r)] * own
                rows[r] = np.uint64(min(max(top + r, 0), h - 1))
            for ch in range(c):
                uc = np.uint64(ch)
                acc = np.float32(0.0)
                for r in range(8):  # OpenCV's order
                    acc += src[rows[r], ux, uc] * wr[r]
                out[np.uint64(y), ux, uc] = acc


def lanczos_rows(src: np.ndarray, field: np.ndarray, y0: int, y1: int, out: np.ndarray) -> None:
    """Rows ``[y0, y1)`` of ``out`` = ``src`` (float32 ``(H, W, C)``) read at ``(x, y + field[y,
    x])`` (``field`` float32 ``(H, W)``, px), Lanczos over 8 rows; runs on the calling thread
    without the GIL."""
    _rows(src, field, y0, y1, LANCZOS_TABLE, _OWN_COLUMN, out)

"""Colour-guided weighted median at depth edges (a classic stereo post-filter, e.g. Ma et al.,
"Constant time weighted median filtering for stereo matching", ICCV 2013).

Where a map's ``(2r+1)^2`` window spans more than ``min_step`` px (a depth edge, or a jagged
one), the pixel takes the weighted median of the window's values, each weighted by
``exp(-|I_p - I_q|_1 / sigma)``, the L1 colour distance in the map's reference view (RGB in
``[0, 1]``): a value is voted for by the pixels that look like this one, so the step moves onto
the colour edge and the fattened or ragged rim of a near object goes back to the background.
Elsewhere (smooth surfaces) the map is left as it is, sub-pixel values included. The values are
taken from the window, never made up: a weighted median, not a blend.
"""

from __future__ import annotations

import cv2
import numpy as np
from numba import njit

from ..threads import in_parallel

__all__ = ["edge_weighted_median", "edge_weighted_median_views"]


_LUT_SIZE = 1024  # steps of the colour distance 0..3 in the weight table


@njit(cache=True, nogil=True)
def _wmf_kernel(d, guide, edge, r, lut, out):
    """Weighted median of ``d`` into ``out`` where ``edge`` (window clipped at the image
    border; weights from ``lut`` over the L1 colour distance 0..3); runs on the calling thread
    without the GIL."""
    h, w = d.shape
    n = (2 * r + 1) * (2 * r + 1)
    vals = np.empty((3, n), np.float32)  # row 0: the window; all three: the selection's buffers
    wts = np.empty((3, n), np.float32)
    for y in range(h):
        for x in range(w):
            if edge[y, x]:
                k, tot = _gather(d, guide, y, x, r, lut, vals[0], wts[0])
                out[y, x] = _weighted_select(vals, wts, k, np.float32(0.5) * tot, d[y, x])


@njit(cache=True, nogil=True)
def _gather(d, guide, y, x, r, lut, vals, wts):
    """The values of ``d``'s window around ``(y, x)`` into ``vals`` and their colour weights into
    ``wts``; returns their count and the weights' sum. Each window row is read through slices
    from index 0 and the table with an unsigned index: no test for negative indices (Python's
    wraparound), about 25 % faster."""
    h, w = d.shape
    top = np.float32(lut.shape[0] - 1)
    last = np.uint64(lut.shape[0] - 1)
    scale = np.float32((lut.shape[0] - 1) / 3.0)
    c0, c1, c2 = guide[y, x, 0], guide[y, x, 1], guide[y, x, 2]
    x0, x1 = max(0, x - r), min(w, x + r + 1)
    n = x1 - x0
    k = 0
    tot = np.float32(0.0)
    for yy in range(max(0, y - r), min(h, y + r + 1)):
        d_row, g_row = d[yy, x0:x1], guide[yy, x0:x1]
        for j in range(n):
            t = (abs(c0 - g_row[j, 0]) + abs(c1 - g_row[j, 1]) + abs(c2 - g_row[j, 2])) * scale
            wt = lut[np.uint64(t + np.float32(0.5)) if t < top else last]  # NaN, inf: the last
            vals[k + j] = d_row[j]
            wts[k + j] = wt
            tot += wt
        k += n
    return k, tot


@njit(cache=True, nogil=True)
def _weighted_select(vals, wts, m, target, p):
    """The smallest of ``vals[0, :m]`` whose cumulative weight in ascending order reaches
    ``target``: a weighted quickselect around ``p`` (one of the values; the centre pixel's is a
    good first guess), then the middle element of what is left. Each pass copies the values below
    and above the pivot into the other two rows of ``vals``/``wts`` without branching (every
    element is written to both, the counts advance by the comparisons): this runs about twice as
    fast as an in-place partition, whose branches the CPU cannot predict."""
    src = 0
    while True:
        lo, hi = (src + 1) % 3, (src + 2) % 3
        n_lo = 0
        n_hi = 0
        w_lo = np.float32(0.0)
        w_eq = np.float32(0.0)
        for i in range(m):
            v = vals[src, i]
            wt = wts[src, i]
            vals[lo, n_lo] = v
            wts[lo, n_lo] = wt
            vals[hi, n_hi] = v
            wts[hi, n_hi] = wt
            below = v < p
            above = v > p
            n_lo += np.int64(below)
            n_hi += np.int64(above)
            w_lo += wt * np.float32(below)
            w_eq += wt * np.float32(not (below or above))
        if w_lo >= target:
            src, m = lo, n_lo
        elif w_lo + w_eq >= target or n_hi == 0:  # the second: rounding left target out of reach
            return p
        else:
            target -= w_lo + w_eq
            src, m = hi, n_hi
        p = vals[src, m // 2]


def _edges(d: np.ndarray, radius: int, min_step: float, band: int = 128) -> np.ndarray:
    """``(H, W)`` bool: where ``d``'s ``(2r+1)^2`` window spans more than ``min_step``. In bands
    of rows (with ``r`` rows of context), so the max and min filters' maps stay small."""
    h = d.shape[0]
    k = np.ones((2 * radius + 1, 2 * radius + 1), np.uint8)
    edge = np.empty(d.shape, bool)
    for y0 in range(0, h, band):
        y1 = min(h, y0 + band)
        a, b = max(0, y0 - radius), min(h, y1 + radius)
        span = cv2.dilate(d[a:b], k, borderType=cv2.BORDER_REPLICATE)
        np.subtract(span, cv2.erode(d[a:b], k, borderType=cv2.BORDER_REPLICATE), out=span)
        np.greater(span[y0 - a : y1 - a], min_step, out=edge[y0:y1])
    return edge


def edge_weighted_median(
    d: np.ndarray, guide: np.ndarray, radius: int = 3, sigma: float = 0.05, min_step: float = 2.0
) -> np.ndarray:
    """``d`` after the colour-guided weighted median at its depth edges (module doc).

    Args:
        d: ``(H, W)`` float32 disparity map, px (either reference view; no NaN).
        guide: ``(H, W, 3)`` float32 image of the same reference view, RGB in ``[0, 1]`` (HDR
            values, NaN and inf are allowed: such a pixel counts as unlike every other).
        radius: window radius ``r`` (``(2r+1)^2`` px); 0 leaves ``d`` as it is.
        sigma: colour scale of the weights (L1 distance over the three channels).
        min_step: the pixels filtered are those whose window spans more than this, px.

    Returns a new ``(H, W)`` float32 map.
    """
    if d.ndim != 2 or guide.shape != (*d.shape, 3):
        raise ValueError(f"need an (H, W) map and its (H, W, 3) image, got {d.shape} and {guide.shape}")
    if radius < 0 or sigma <= 0 or min_step < 0:
        raise ValueError(f"need radius >= 0, sigma > 0 and min_step >= 0, got {radius}, {sigma}, {min_step}")
    d = np.ascontiguousarray(d, dtype=np.float32)
    out = d.copy()
    if radius == 0:
        return out
    edge = _edges(d, radius, min_step)
    g = np.ascontiguousarray(guide, dtype=np.float32)
    lut = np.exp(-np.linspace(0.0, 3.0, _LUT_SIZE, dtype=np.float32) / np.float32(sigma))
    _wmf_kernel(d, g, edge, int(radius), lut, out)
    return out


def edge_weighted_median_views(
    d_left: np.ndarray,
    d_right: np.ndarray,
    left: np.ndarray,
    right: np.ndarray,
    radius: int = 3,
    sigma: float = 0.05,
    min_step: float = 2.0,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`edge_weighted_median` of both maps side by side, each guided by its own view."""
    a, b = in_parallel(
        lambda: edge_weighted_median(d_left, left, radius, sigma, min_step),
        lambda: edge_weighted_median(d_right, right, radius, sigma, min_step),
    )
    return a, b

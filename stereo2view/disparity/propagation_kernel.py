"""Compiled choice step of the census propagation (numba): one pass per row for all candidates.

Same result, bit for bit, as the numpy reference ``propagation._choose_numpy``, which evaluates one
candidate map at a time over the whole image (remap, XOR, bit count, box filter, compare: about
ten passes over memory per candidate). Here each row's per-pixel costs are computed once per
candidate into a small ring of the last ``window`` rows, summed over the box from there and
compared at once, so everything a row needs stays in cache.

Candidates are described, not materialised: candidate ``k`` at pixel ``(y, x)`` is
``maps[m_k][clamp(y + dy_k), clamp(x + dx_k)] + delta_k`` (``np.pad(..., mode="edge")`` shifts
of a map, or a map moved by a constant), with an extra handicap ``extra_k`` on its box cost.
Candidate 0 is the pixel's own value. The pixel's match in the other view is column
``rint(x - value)`` (OpenCV's nearest-neighbour ``remap`` rounds half to even, as ``rint`` does);
outside the view, or where the other view's signature is ``-1`` (a dead column), it costs
``outside`` bits. The box sum replicates the cost image's border (``cv2.BORDER_REPLICATE``).
The kernel runs on the calling thread and releases the GIL: the two views run side by side.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["choose_kernel"]


@njit(cache=True, nogil=True, inline="always")
def _bits(v):
    """Set bits of a non-negative integer below 2^32 (SWAR; LLVM emits popcnt where it can)."""
    v = v - ((v >> 1) & 0x55555555)
    v = (v & 0x33333333) + ((v >> 2) & 0x33333333)
    return (((v + (v >> 4)) & 0x0F0F0F0F) * 0x01010101 & 0xFFFFFFFF) >> 24


@njit(cache=True, nogil=True)
def _values(src, dx, delta, out):
    """``src[clamp(x + dx)] + delta`` for every column ``x`` into ``out`` (float32, ``W``)."""
    w = src.shape[0]
    lo, hi = min(max(-dx, 0), w), max(min(w - dx, w), 0)  # columns whose neighbour is inside
    for x in range(lo):
        out[x] = src[min(max(x + dx, 0), w - 1)] + delta
    for x in range(lo, hi):
        out[x] = src[x + dx] + delta
    for x in range(hi, w):
        out[x] = src[min(max(x + dx, 0), w - 1)] + delta


@njit(cache=True, nogil=True)
def _cost_row(ref, oth_padded, vals, outside, out):
    """Per-pixel costs of one row into ``out`` (uint8, ``W``): ``ref`` the row's signatures,
    ``oth_padded`` the other view's row with a -1 column each side, ``vals`` the candidate's
    values. No data-dependent branches (the padding columns stand for matches outside)."""
    w = ref.shape[0]
    for x in range(w):
        xf = min(max(np.rint(np.float32(x) - vals[x]), np.float32(-1.0)), np.float32(w))
        s = oth_padded[np.int64(xf) + 1]
        c = _bits(np.uint32(ref[x] ^ s))
        out[x] = outside if s == -1 else c


@njit(cache=True, nogil=True)
def choose_kernel(
    c_ref, other, maps, cand_m, cand_dx, cand_dy, cand_delta, cand_extra, window, handicap, outside
):
    """Per pixel, the first candidate whose box cost beats the bar (see module docstring and
    ``propagation._choose_numpy``). ``c_ref``/``other`` int32 ``(H, W)``; ``maps`` float32
    ``(M, H, W)``; candidate arrays of length ``K`` (candidate 0 = the own value, extra 0).
    Returns the chosen float32 ``(H, W)`` map."""
    h, w = c_ref.shape
    n = cand_m.shape[0]
    r = window // 2
    ring = np.empty((n, window, w), np.uint8)
    pad = np.zeros(w + 2 * r, np.int32)  # a row's column sums with r replicated columns each side
    box = np.empty(w, np.int32)
    bar = np.empty(w, np.int32)
    best = np.empty((h, w), np.float32)
    vals = np.empty(w, np.float32)
    oth_padded = np.full((h, w + 2), -1, np.int32)  # a match outside the view reads -1
    oth_padded[:, 1 : w + 1] = other
    computed = -1  # the last cost row in the rings (rows are computed in order, once each)
    for y in range(h):
        last = min(y + r, h - 1)
        while computed < last:
            computed += 1
            for k in range(n):
                src = maps[cand_m[k], min(max(computed + cand_dy[k], 0), h - 1)]
                _values(src, cand_dx[k], cand_delta[k], vals)
                _cost_row(c_ref[computed], oth_padded[computed], vals, outside, ring[k, computed % window])
        out = best[y]
        for k in range(n):
            row = ring[k, max(y - r, 0) % window]
            for x in range(w):
                pad[r + x] = row[x]
            for i in range(-r + 1, r + 1):
                row = ring[k, min(max(y + i, 0), h - 1) % window]
                for x in range(w):
                    pad[r + x] += row[x]
            for j in range(r):
                pad[j] = pad[r]
                pad[r + w + j] = pad[r + w - 1]
            extra = cand_extra[k]
            for x in range(w):
                box[x] = extra
            for j in range(window):
                for x in range(w):
                    box[x] += pad[x + j]
            dx, delta = cand_dx[k], cand_delta[k]
            src = maps[cand_m[k], min(max(y + cand_dy[k], 0), h - 1)]
            if k == 0:
                for x in range(w):
                    bar[x] = max(box[x], handicap) - handicap
                    out[x] = src[x] + delta
                continue
            lo, hi = min(max(-dx, 0), w), max(min(w - dx, w), 0)
            for x in range(w):
                if box[x] < bar[x]:
                    bar[x] = box[x]
                    xs = x + dx if lo <= x < hi else min(max(x + dx, 0), w - 1)
                    out[x] = src[xs] + delta
    return best

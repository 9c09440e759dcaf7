"""Compiled census kernels of the propagation (numba): the choice step and the block matching, one
pass per row, everything a row needs in cache.

Choice step (:func:`choose_kernel`). Same result, bit for bit, as the numpy reference
``propagation._choose_numpy``, which evaluates one candidate map at a time over the whole image
(remap, XOR, bit count, box filter, compare: about ten passes over memory per candidate). Here
each row's per-pixel costs are computed once per candidate into a small ring of rows; per
candidate the column sums over the box's rows are kept running (the row entering added, the row
leaving subtracted) and the box sum runs along the row, then the candidates are compared at once.

Candidates are described, not materialised: candidate ``k`` at pixel ``(y, x)`` is
``maps[m_k][clamp(y + dy_k), clamp(x + dx_k)] + delta_k`` (``np.pad(..., mode="edge")`` shifts
of a map, or a map moved by a constant), with an extra handicap ``extra_k`` on its box cost.
Candidate 0 is the pixel's own value. The pixel's match in the other view is column
``rint(x - value)`` (OpenCV's nearest-neighbour ``remap`` rounds half to even, as ``rint`` does);
outside the view, or where the other view's signature is ``-1`` (a dead column), it costs
``outside`` bits. The box sum replicates the cost image's border (``cv2.BORDER_REPLICATE``).

Block matching (:func:`block_match_kernel`): bit for bit ``propagation._block_match_numpy``, with
the same running box sums over a ring of cost rows per candidate disparity; in whole px or, given
the other view's second phase (half a pixel to the left), in half px.

Census (:func:`census_kernel`): bit for bit ``propagation._census_numpy``, one row at a time
(every neighbour's comparison along the row, vectorised) instead of one whole-image pass per bit.

The kernels run on the calling thread and release the GIL: the two views run side by side.
Bit counts use LLVM's ``ctpop`` (one ``popcnt`` instruction where the CPU has it; numba does not
turn the portable bit trick into it). Inner loops index with unsigned integers (or slices that
start at the shifted column): a signed index makes numba test for a negative one (Python's
wraparound), and that test keeps LLVM from vectorising the loop. On a 2-core Skylake-SP at 1080p
this made the choice step 6x faster (one round of 13 candidates, one view: 0.66 -> 0.11 s) and
the half-resolution block matching 4x (101 candidates: 0.58 -> 0.14 s), same results.
"""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

__all__ = ["block_match_kernel", "census_kernel", "choose_kernel"]


@intrinsic
def _ctpop32(typingctx, v):  # noqa: ARG001 (numba's intrinsic signature)
    """Set bits of a uint32 (``llvm.ctpop.i32``)."""

    def codegen(context, builder, signature, args):  # noqa: ARG001
        fnty = ir.FunctionType(ir.IntType(32), [ir.IntType(32)])
        fn = builder.module.declare_intrinsic("llvm.ctpop", [ir.IntType(32)], fnty)
        return builder.call(fn, args)

    return types.uint32(types.uint32), codegen


@njit(cache=True, nogil=True, inline="always")
def _clamp(i, n):
    return min(max(i, 0), n - 1)


@njit(cache=True, nogil=True, inline="always")
def _inside(dx, w):
    """``(lo, hi)``: the columns ``x`` of a ``w``-wide row whose column ``x + dx`` is inside it
    (``lo <= hi`` always)."""
    return min(max(-dx, 0), w), max(min(w - dx, w), 0)


@njit(cache=True, nogil=True, inline="always")
def _match_column(x, v, fw):
    """Index into a padded row of the other view of the match of column ``x`` with value ``v``:
    ``rint(x - v)`` clamped to ``[-1, w]``, plus one (the -1 padding column)."""
    return np.int32(min(max(np.rint(np.float32(x) - v), np.float32(-1.0)), fw)) + 1


@njit(cache=True, nogil=True)
def _cost_row(ref, oth_padded, src, dx, delta, outside, out, cols, sigs):
    """Per-pixel costs of one row into ``out`` (uint8, ``W``): ``ref`` the row's signatures,
    ``oth_padded`` the other view's row with a -1 column each side, the candidate's value at ``x``
    ``src[clamp(x + dx)] + delta``. ``cols``/``sigs``: int32 scratch rows (``W``). Three passes:
    the match columns and the bit counts vectorise; only the gather between them is scalar. No
    data-dependent branches (the padding columns stand for matches outside). Indices are unsigned
    so that numba emits no wraparound test, which would keep LLVM from vectorising."""
    w = ref.shape[0]
    lo, hi = _inside(dx, w)
    fw = np.float32(w)
    for x in range(lo):
        cols[np.uint64(x)] = _match_column(x, src[np.uint64(_clamp(x + dx, w))] + delta, fw)
    shifted = src[lo + dx : hi + dx]
    for x in range(lo, hi):
        cols[np.uint64(x)] = _match_column(x, shifted[np.uint64(x - lo)] + delta, fw)
    for x in range(hi, w):
        cols[np.uint64(x)] = _match_column(x, src[np.uint64(_clamp(x + dx, w))] + delta, fw)
    for x in range(w):
        u = np.uint64(x)
        sigs[u] = oth_padded[np.uint64(cols[u])]
    o8 = np.uint8(outside)
    for x in range(w):
        u = np.uint64(x)
        s = sigs[u]
        c = _ctpop32(np.uint32(ref[u] ^ s))
        out[u] = o8 if s == -1 else np.uint8(c)


@njit(cache=True, nogil=True)
def _column_sums(ring, y, h, r, slots, col):
    """Running column sums of a candidate's cost rows over the box rows ``clamp(y - r .. y + r)``
    into ``col[r : r + W]`` (from scratch at row 0, else moved down one row), then its ``r``
    replicated columns each side. ``ring`` the candidate's cost rows, row ``i`` in slot
    ``i % slots``."""
    w = ring.shape[1]
    c = col[r : r + w]
    if y == 0:
        c[:] = 0
        for i in range(-r, r + 1):
            row = ring[_clamp(i, h) % slots]
            for x in range(w):
                u = np.uint64(x)
                c[u] += row[u]
    else:
        new = ring[min(y + r, h - 1) % slots]
        old = ring[max(y - 1 - r, 0) % slots]
        for x in range(w):
            u = np.uint64(x)
            c[u] += np.int32(new[u]) - np.int32(old[u])
    for j in range(r):
        col[j] = col[r]
        col[r + w + j] = col[r + w - 1]


@njit(cache=True, nogil=True)
def _box_row(col, window, extra, box):
    """``box[x] = extra + col[x] + ... + col[x + window - 1]``: the box sums of a row from its
    padded column sums (one vectorisable pass per box column)."""
    w = box.shape[0]
    for x in range(w):
        u = np.uint64(x)
        box[u] = extra + col[u]
    for j in range(1, window):
        shifted = col[j : j + w]
        for x in range(w):
            u = np.uint64(x)
            box[u] += shifted[u]


@njit(cache=True, nogil=True)
def _take_where_lower(box, bar, src, dx, delta, out, lo, hi):
    """Where ``box`` is below ``bar``: ``bar`` lowered to it and ``out`` set to the candidate's
    value ``src[clamp(x + dx)] + delta`` (``lo:hi`` the columns whose neighbour is inside)."""
    w = box.shape[0]
    for x in range(lo):
        if box[x] < bar[x]:
            bar[x] = box[x]
            out[x] = src[_clamp(x + dx, w)] + delta
    shifted = src[lo + dx : hi + dx]
    for x in range(lo, hi):  # branch-free: vectorisable
        u, i = np.uint64(x), np.uint64(x - lo)
        b, c = box[u], bar[u]
        out[u] = shifted[i] + delta if b < c else out[u]
        bar[u] = min(b, c)
    for x in range(hi, w):
        if box[x] < bar[x]:
            bar[x] = box[x]
            out[x] = src[_clamp(x + dx, w)] + delta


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
    slots = window + 1  # holds rows clamp(y - 1 - r) .. clamp(y + r): the one leaving too
    ring = np.empty((n, slots, w), np.uint8)
    cols = np.zeros((n, w + 2 * r), np.int32)  # per candidate, column sums (+ r replicated a side)
    bar = np.empty(w, np.int32)
    box = np.empty(w, np.int32)
    scratch_cols, scratch_sigs = np.empty(w, np.int32), np.empty(w, np.int32)
    best = np.empty((h, w), np.float32)
    oth_padded = np.full((h, w + 2), -1, np.int32)  # a match outside the view reads -1
    oth_padded[:, 1 : w + 1] = other
    computed = -1  # the last cost row in the rings (rows are computed in order, once each)
    for y in range(h):
        while computed < min(y + r, h - 1):
            computed += 1
            for k in range(n):
                src = maps[cand_m[k], _clamp(computed + cand_dy[k], h)]
                row = ring[k, computed % slots]
                _cost_row(
                    c_ref[computed],
                    oth_padded[computed],
                    src,
                    cand_dx[k],
                    cand_delta[k],
                    outside,
                    row,
                    scratch_cols,
                    scratch_sigs,
                )
        out = best[y]
        for k in range(n):
            col = cols[k]
            _column_sums(ring[k], y, h, r, slots, col)
            _box_row(col, window, cand_extra[k], box)
            dx, delta = cand_dx[k], cand_delta[k]
            src = maps[cand_m[k], _clamp(y + cand_dy[k], h)]
            if k == 0:
                for x in range(w):
                    u = np.uint64(x)
                    bar[u] = max(box[u], handicap) - handicap
                    out[u] = src[u] + delta
            else:
                lo, hi = _inside(dx, w)
                _take_where_lower(box, bar, src, dx, delta, out, lo, hi)
    return best


@njit(cache=True, nogil=True)
def block_match_kernel(ref, others, umin, umax, window, outside):
    """Winner-take-all disparity ``(H, W)`` float32 of the reference signatures ``ref`` against
    the other view's (int32, -1 where a match counts as outside): per pixel the candidate with the
    lowest ``window`` box cost (borders replicated), ties to the smaller one. A match outside
    costs ``outside`` bits. ``others`` ``(P, H, W)``: ``P = 1``, the other view, candidates the
    integers ``umin..umax``; ``P = 2``, the other view and the same view half a pixel to the left
    (its image at ``x - 0.5``), candidates ``u / 2`` for ``u`` in ``umin..umax``: candidate
    ``m + 0.5`` reads the second at ``x - m``."""
    h, w = ref.shape
    phases = others.shape[0]
    n = umax - umin + 1
    r = window // 2
    slots = window + 1
    ring = np.empty((n, slots, w), np.uint8)
    cols = np.zeros((n, w + 2 * r), np.int32)
    best = np.empty(w, np.int32)
    box = np.empty(w, np.int32)
    arg = np.empty((h, w), np.float32)
    o8 = np.uint8(outside)
    step = np.float32(1.0 / phases)
    computed = -1
    for y in range(h):
        while computed < min(y + r, h - 1):
            computed += 1
            rr = ref[computed]
            for k in range(n):
                u = umin + k
                d = u >> 1 if phases == 2 else u  # floor(u / 2): the whole px of the shift
                oo = others[u & 1 if phases == 2 else 0, computed]
                out = ring[k, computed % slots]
                lo, hi = _inside(-d, w)  # columns whose match x - d is inside
                out[:lo] = outside
                out[hi:] = outside
                oo_d = oo[lo - d : hi - d]
                for x in range(lo, hi):
                    uu, i = np.uint64(x), np.uint64(x - lo)
                    s = oo_d[i]
                    c = _ctpop32(np.uint32(rr[uu] ^ s))
                    out[uu] = o8 if s == -1 else np.uint8(c)
        a = arg[y]
        for k in range(n):
            col = cols[k]
            _column_sums(ring[k], y, h, r, slots, col)
            _box_row(col, window, 0, box)
            d = np.float32(umin + k) * step
            if k == 0:
                best[:] = box
                a[:] = d
                continue
            for x in range(w):  # branch-free: vectorisable
                u = np.uint64(x)
                b, c = box[u], best[u]
                a[u] = d if b < c else a[u]
                best[u] = min(b, c)
    return arg


@njit(cache=True, nogil=True)
def census_kernel(padded, radius, out):
    """``out`` ``(H, W)`` int32: bit ``k`` set where the ``k``-th neighbour of the ``(2r+1)^2``
    window (centre excluded, row-major) is brighter than the centre; ``padded`` the float32 image
    with ``radius`` px of border on every side."""
    h, w = out.shape
    r = radius
    for y in range(h):
        row = out[y]
        row[:] = 0
        centre = padded[y + r, r : r + w]
        bit = 0
        for dy in range(2 * r + 1):
            for dx in range(2 * r + 1):
                if dy == r and dx == r:
                    continue
                nb = padded[y + dy, dx : dx + w]
                for x in range(w):
                    row[x] |= np.int32(nb[x] > centre[x]) << bit
                bit += 1

"""Compiled scanline kernels of the view synthesizer (numba): warp both views, blend, fill holes.

The same model as the numpy reference in :mod:`.warp`, :mod:`.blend` and :mod:`.holes`, done one
row at a time so that a view costs a few passes over the row in cache instead of a dozen
full-frame numpy passes and a 64-bit scatter-max:

* **Warp** (per source row, shift ``s``): a source pixel at ``x`` lands at ``t = x - s * d(x)``.
  Two neighbours whose disparities differ by at most ``edge_tol`` are one surface: the integer
  targets in ``[ceil(min(t0, t1)), ceil(max(t0, t1)))`` get the linear interpolation of their
  colour, disparity and weight; surface ends also cover half a pixel beyond themselves. A row
  z-buffer keeps the nearest sample (largest ``d``) and averages, weighted, the samples within
  ``z_tol`` of it (the soft z-buffer of :func:`.warp.warp_prepared`, done online: a sample
  more than ``z_tol`` nearer restarts the average).
* **Blend** as :func:`.blend.blend_warps`: same surface (warped disparities within
  ``agree_tol``) -> mixed by position times source weight; else the nearer one.
* **Holes** as :func:`.holes.fill_holes` ``"background"``: copy the row neighbour on the
  background (smaller ``d``) side, then a vertical mean over the filled pixels of
  ``2 * blend + 1`` rows (filled pixels only).

Convention: ``d = x_L - x_R`` px (larger = nearer); position ``p``: 0 left, 1 right; the left
view warps with ``s = p``, the right one (its right-referenced map) with ``s = p - 1``.
``extrap_trim``: at the background side of a disocclusion the last ``extrap_trim`` px of the
surface (mixed foreground/background colours at a depth edge) are dropped before filling, for
views outside ``[0, 1]`` only (see :func:`.views.synthesize_views`).
Arrays are C-contiguous float32 ``(H, W, 3)`` / ``(H, W)``; rows run in parallel.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

__all__ = ["render_view_kernel"]


@njit(cache=True, error_model="numpy", fastmath=True, inline="always")
def _offer(buf, j, d, wt, r, g, b, z_tol):
    """Offer one sample to target ``j`` of the row z-buffer ``buf`` (see :func:`_warp_row`)."""
    row = buf[j]
    if row[6] == 0 or d > row[0] + z_tol:
        row[0] = d
        row[1] = wt * r
        row[2] = wt * g
        row[3] = wt * b
        row[4] = wt
        row[5] = wt * d
        row[6] = 1
    elif d >= row[0] - z_tol:
        if d > row[0]:
            row[0] = d
        row[1] += wt * r
        row[2] += wt * g
        row[3] += wt * b
        row[4] += wt
        row[5] += wt * d
        row[6] += 1


@njit(cache=True, error_model="numpy", fastmath=True)
def _warp_row(img, disp, weight, y, s, edge_tol, z_tol, buf):
    """Forward-warp row ``y`` of one source by ``s`` into the row z-buffer ``buf``.

    ``buf``: ``(W, 7)`` float32 per target column: nearest disparity, weighted colour sums (3),
    weight sum, weighted disparity sum, sample count (0 = hole). Each source pixel ``x`` offers
    its start cap ``[t - 0.5, t)``, the interior of the pair ``(x, x + 1)`` (connected pairs) and
    its end cap ``[t, t + 0.5)``. A sample more than ``z_tol`` nearer than the current one
    restarts the sums, within ``z_tol`` adds to them, farther is hidden.
    """
    w = disp.shape[1]
    buf[:, 6] = 0
    fw = np.float32(w)
    half = np.float32(0.5)
    floor_w = np.float32(1e-4)
    for x in range(w):
        d0 = disp[y, x]
        t0 = np.float32(x) - s * d0
        w0 = max(weight[y, x], floor_w)
        r0, g0, b0 = img[y, x, 0], img[y, x, 1], img[y, x, 2]
        start = x == 0 or abs(d0 - disp[y, x - 1]) > edge_tol
        end = x == w - 1 or abs(disp[y, x + 1] - d0) > edge_tol
        if start:
            j = np.ceil(t0 - half)
            if j < np.ceil(t0) and j >= 0 and j < fw:
                _offer(buf, int(j), d0, w0, r0, g0, b0, z_tol)
        if end:
            j = np.ceil(t0)
            if j < np.ceil(t0 + half) and j >= 0 and j < fw:
                _offer(buf, int(j), d0, w0, r0, g0, b0, z_tol)
            continue
        d1 = disp[y, x + 1]
        t1 = np.float32(x + 1) - s * d1
        lo = np.ceil(min(t0, t1))
        hi = np.ceil(max(t0, t1))
        if lo < 0:
            lo = np.float32(0.0)
        if hi > fw:
            hi = fw
        if hi <= lo:
            continue
        inv = np.float32(1.0) / (t1 - t0)
        w1 = max(weight[y, x + 1], floor_w)
        r1, g1, b1 = img[y, x + 1, 0], img[y, x + 1, 1], img[y, x + 1, 2]
        for jj in range(int(lo), int(hi)):
            a = (np.float32(jj) - t0) * inv
            _offer(
                buf,
                jj,
                d0 + a * (d1 - d0),
                w0 + a * (w1 - w0),
                r0 + a * (r1 - r0),
                g0 + a * (g1 - g0),
                b0 + a * (b1 - b0),
                z_tol,
            )


@njit(cache=True, parallel=True, error_model="numpy", fastmath=True)
def render_view_kernel(
    left, dl, wl, right, dr, wr, p, edge_tol, z_tol, agree_tol, blend_px, extrap_trim, out, holes, depth
):
    """Render the view at ``p`` into ``out`` ``(H, W, 3)``, ``holes`` ``(H, W)`` uint8 (0 seen,
    1 no source saw it, 2 trimmed edge pixel; 1 and 2 are filled) and ``depth`` ``(H, W)`` (warped
    disparity; the background-side value in filled pixels).
    """
    h, w = dl.shape
    wl0 = np.float32(min(max(1.0 - p, 0.0), 1.0))
    wr0 = np.float32(min(max(p, 0.0), 1.0))
    s_l = np.float32(p)
    s_r = np.float32(p - 1.0)
    fill = np.empty((h, w, 3), np.float32)  # background-side colour of hole pixels (before smoothing)
    for y in prange(h):
        bl = np.empty((w, 7), np.float32)
        br = np.empty((w, 7), np.float32)
        _warp_row(left, dl, wl, y, s_l, edge_tol, z_tol, bl)
        _warp_row(right, dr, wr, y, s_r, edge_tol, z_tol, br)
        any_hole = False
        for j in range(w):
            vl = bl[j, 6] > 0
            vr = br[j, 6] > 0
            if not (vl or vr):
                holes[y, j] = 1
                any_hole = True
                depth[y, j] = 0.0
                continue
            holes[y, j] = 0
            dlj = bl[j, 5] / bl[j, 4] if vl else np.float32(0.0)
            mwl = bl[j, 4] / bl[j, 6] if vl else np.float32(0.0)
            drj = br[j, 5] / br[j, 4] if vr else np.float32(0.0)
            mwr = br[j, 4] / br[j, 6] if vr else np.float32(0.0)
            fl = np.float32(0.0)
            fr = np.float32(0.0)
            if vl and vr:
                diff = dlj - drj
                if abs(diff) <= agree_tol:
                    a = wl0 * mwl
                    b = wr0 * mwr
                    if a + b <= 0:
                        a = wl0 + np.float32(1e-6)
                        b = wr0 + np.float32(1e-6)
                    tot = a + b
                    fl = a / tot
                    fr = b / tot
                elif diff > 0:
                    fl = np.float32(1.0)
                else:
                    fr = np.float32(1.0)
            elif vl:
                fl = np.float32(1.0)
            else:
                fr = np.float32(1.0)
            dd = np.float32(0.0)
            for c in range(3):
                v = np.float32(0.0)
                if fl > 0:
                    v += fl * (bl[j, 1 + c] / bl[j, 4])
                if fr > 0:
                    v += fr * (br[j, 1 + c] / br[j, 4])
                out[y, j, c] = v
            if fl > 0:
                dd += fl * dlj
            if fr > 0:
                dd += fr * drj
            depth[y, j] = dd
        if not any_hole:
            continue
        if extrap_trim > 0:  # drop the mixed edge pixels on the background side of each hole run
            j = 0
            while j < w:
                if holes[y, j] == 0:
                    j += 1
                    continue
                k = j
                while k < w and holes[y, k] != 0:
                    k += 1
                # run [j, k): the background side is the neighbour with the smaller disparity
                if j > 0 and k < w:
                    if depth[y, j - 1] <= depth[y, k]:
                        lo_t = max(0, j - extrap_trim)
                        for m in range(lo_t, j):
                            if depth[y, m] < depth[y, k] - edge_tol:
                                holes[y, m] = 2
                    else:
                        hi_t = min(w, k + extrap_trim)
                        for m in range(k, hi_t):
                            if depth[y, m] < depth[y, j - 1] - edge_tol:
                                holes[y, m] = 2
                j = k
        # background-side fill along the row
        last = -1
        nxt = np.empty(w, np.int32)
        nk = w
        for j in range(w - 1, -1, -1):
            if holes[y, j] == 0:
                nk = j
            nxt[j] = nk
        for j in range(w):
            if holes[y, j] == 0:
                last = j
                continue
            r = nxt[j]
            has_l = last >= 0
            has_r = r < w
            if has_l and (not has_r or depth[y, last] <= depth[y, r]):
                src = last
            elif has_r:
                src = r
            else:
                src = -1
            if src >= 0:
                for c in range(3):
                    out[y, j, c] = out[y, src, c]
                depth[y, j] = depth[y, src]
            else:
                for c in range(3):
                    out[y, j, c] = 0.0
            for c in range(3):
                fill[y, j, c] = out[y, j, c]
    if blend_px > 0:
        for y in prange(h):
            for j in range(w):
                if holes[y, j] == 0:
                    continue
                n = 0
                s0 = np.float32(0.0)
                s1 = np.float32(0.0)
                s2 = np.float32(0.0)
                for yy in range(max(0, y - blend_px), min(h, y + blend_px + 1)):
                    if holes[yy, j] != 0:
                        s0 += fill[yy, j, 0]
                        s1 += fill[yy, j, 1]
                        s2 += fill[yy, j, 2]
                        n += 1
                out[y, j, 0] = s0 / n
                out[y, j, 1] = s1 / n
                out[y, j, 2] = s2 / n

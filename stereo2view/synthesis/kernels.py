"""Compiled scanline kernels of the view synthesizer (numba): warp both views, blend, fill holes.

The same model as the numpy reference in :mod:`.warp`, :mod:`.blend` and :mod:`.holes`, done one
row at a time for all views of a frame in one call (the source rows stay in cache and the threads
start once per frame, not once per view):

* **Warp** (per source row, shift ``s``): a source pixel at ``x`` lands at ``t = x - s * d(x)``.
  Two neighbours whose disparities differ by at most ``edge_tol`` are one surface: the integer
  targets in ``[ceil(min(t0, t1)), ceil(max(t0, t1)))`` get the linear interpolation of their
  disparity, weight and *source coordinate*; surface ends also cover half a pixel beyond
  themselves. The row z-buffer holds only geometry (5 floats: nearest ``d``, weight sum,
  weighted ``d`` and source-``x`` sums, sample count): it keeps the nearest sample (largest
  ``d``) and averages, weighted, the samples within ``z_tol`` of it (the soft z-buffer of
  :func:`.warp.warp_prepared`, done online: a sample more than ``z_tol`` nearer restarts the
  average). Averaging source coordinates instead of colours differs only where samples from
  distant source pixels meet within ``z_tol`` (a fold); on the dev scenes the views are the same
  to 0.0001 dB (a check that refused such averages cost a third of the time and changed nothing).
* **Colour fetch**: once the pixel's source coordinate is known, its colour is read once with a
  linear interpolation along the source row (what splatting colours computed per sample).
* **Blend** as :func:`.blend.blend_warps`: same surface (warped disparities within
  ``agree_tol``) -> mixed by position times source weight; else the nearer one.
* **Holes** as :func:`.holes.fill_holes` ``"background"``: copy the row neighbour on the
  background (smaller ``d``) side, then a vertical mean over the filled pixels of
  ``2 * blend + 1`` rows (filled pixels only).

Convention: ``d = x_L - x_R`` px (larger = nearer); position ``p``: 0 left, 1 right; the left
view warps with ``s = p``, the right one (its right-referenced map) with ``s = p - 1``.
``trims[v]``: at the background side of a disocclusion the last ``trims[v]`` px of the surface
(mixed foreground/background colours at a depth edge) are dropped before filling (see
:func:`.views.synthesize_views`). Arrays are C-contiguous float32 ``(H, W, 3)`` / ``(H, W)``;
outputs ``(V, H, W, 3)`` / ``(V, H, W)``; rows run in parallel.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

__all__ = ["render_views_kernel"]

_BLOCK = 128  # columns per task of the vertical hole blend


@njit(cache=True, error_model="numpy", fastmath=True, inline="always")
def _offer(buf, j, d, wt, xs, z_tol):
    """Offer one sample (disparity ``d``, weight ``wt``, source column ``xs``) to target ``j``."""
    row = buf[j]
    if row[4] == 0 or d > row[0] + z_tol:
        row[0] = d
        row[1] = wt
        row[2] = wt * d
        row[3] = wt * xs
        row[4] = 1
    elif d >= row[0] - z_tol:
        if d > row[0]:
            row[0] = d
        row[1] += wt
        row[2] += wt * d
        row[3] += wt * xs
        row[4] += 1


@njit(cache=True, error_model="numpy", fastmath=True)
def _warp_row(drow, wrow, brk, s, z_tol, buf, t, ct):
    """Forward-warp one source row (disparity ``drow``, weight ``wrow`` floored, ``brk[x]``: the
    pair ``(x, x + 1)`` is not one surface) by ``s`` into the row z-buffer ``buf`` ``(W, 5)``.

    Each source pixel ``x`` offers its start cap ``[t - 0.5, t)`` (at a surface start), the
    interior of the pair ``(x, x + 1)`` (connected pairs) and its end cap ``[t, t + 0.5)``.
    ``t``, ``ct``: ``(W,)`` scratch for the targets ``x - s * d`` and their ceilings.
    """
    w = drow.shape[0]
    buf[:, 4] = 0
    half = np.float32(0.5)
    for x in range(w):  # vectorised: targets and their ceilings
        t[x] = np.float32(x) - s * drow[x]
        ct[x] = np.int32(np.ceil(t[x]))
    for x in range(w):
        t0 = t[x]
        c0 = ct[x]
        if x == 0 or brk[x - 1]:
            j = int(np.ceil(t0 - half))
            if j < c0 and j >= 0 and j < w:
                _offer(buf, j, drow[x], wrow[x], np.float32(x), z_tol)
        if brk[x]:
            if c0 >= 0 and c0 < w and c0 < np.ceil(t0 + half):
                _offer(buf, c0, drow[x], wrow[x], np.float32(x), z_tol)
            continue
        c1 = ct[x + 1]
        lo = max(min(c0, c1), 0)
        hi = min(max(c0, c1), w)
        if hi <= lo:
            continue
        d0 = drow[x]
        w0 = wrow[x]
        inv = np.float32(1.0) / (t[x + 1] - t0)
        dd = drow[x + 1] - d0
        dw = wrow[x + 1] - w0
        xf = np.float32(x)
        for jj in range(lo, hi):
            a = (np.float32(jj) - t0) * inv
            _offer(buf, jj, d0 + a * dd, w0 + a * dw, xf + a, z_tol)


@njit(cache=True, error_model="numpy", fastmath=True, inline="always")
def _fetch(img, y, xs, c):
    """Channel ``c`` of source row ``y`` at fractional column ``xs`` (linear)."""
    w = img.shape[1]
    i0 = int(np.floor(xs))
    if i0 < 0:
        return img[y, 0, c]
    if i0 >= w - 1:
        return img[y, w - 1, c]
    a = xs - np.float32(i0)
    return img[y, i0, c] + a * (img[y, i0 + 1, c] - img[y, i0, c])


@njit(cache=True, error_model="numpy", fastmath=True)
def _row_prep(disp, weight, y, edge_tol, drow, wrow, brk):
    """Row ``y`` of one source, shared by every view: disparity, floored weight, surface breaks."""
    w = drow.shape[0]
    floor_w = np.float32(1e-4)
    for x in range(w):
        drow[x] = disp[y, x]
        wrow[x] = max(weight[y, x], floor_w)
    for x in range(w - 1):
        brk[x] = abs(drow[x + 1] - drow[x]) > edge_tol
    brk[w - 1] = True


@njit(cache=True, error_model="numpy", fastmath=True)
def _blend_fill_row(left, right, y, p, bl, br, agree_tol, trim, edge_tol, out, holes, dep, nxt):
    """Blend the two row z-buffers of view ``p`` into ``out`` ``(W, 3)``, mark ``holes`` ``(W,)``
    (0 seen, 1 no source saw it, 2 trimmed edge pixel) and fill them from the background side;
    ``dep`` ``(W,)``: warped disparity (background-side value in filled pixels)."""
    w = out.shape[0]
    wl0 = np.float32(min(max(1.0 - p, 0.0), 1.0))
    wr0 = np.float32(min(max(p, 0.0), 1.0))
    any_hole = False
    for j in range(w):
        vl = bl[j, 4] > 0
        vr = br[j, 4] > 0
        if not (vl or vr):
            holes[j] = 1
            any_hole = True
            dep[j] = 0.0
            continue
        holes[j] = 0
        fl = np.float32(0.0)
        fr = np.float32(0.0)
        dlj = np.float32(0.0)
        drj = np.float32(0.0)
        if vl:
            dlj = bl[j, 2] / bl[j, 1]
        if vr:
            drj = br[j, 2] / br[j, 1]
        if vl and vr:
            diff = dlj - drj
            if abs(diff) <= agree_tol:
                a = wl0 * (bl[j, 1] / bl[j, 4])
                b = wr0 * (br[j, 1] / br[j, 4])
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
        if fr == 0:
            xs = bl[j, 3] / bl[j, 1]
            for c in range(3):
                out[j, c] = _fetch(left, y, xs, c)
            dep[j] = dlj
        elif fl == 0:
            xs = br[j, 3] / br[j, 1]
            for c in range(3):
                out[j, c] = _fetch(right, y, xs, c)
            dep[j] = drj
        else:
            xl = bl[j, 3] / bl[j, 1]
            xr = br[j, 3] / br[j, 1]
            for c in range(3):
                out[j, c] = fl * _fetch(left, y, xl, c) + fr * _fetch(right, y, xr, c)
            dep[j] = fl * dlj + fr * drj
    if not any_hole:
        return
    if trim > 0:  # drop the mixed edge pixels on the background side of each hole run
        j = 0
        while j < w:
            if holes[j] == 0:
                j += 1
                continue
            k = j
            while k < w and holes[k] != 0:
                k += 1
            if j > 0 and k < w:  # run [j, k): the background side has the smaller disparity
                if dep[j - 1] <= dep[k]:
                    for m in range(max(0, j - trim), j):
                        if dep[m] < dep[k] - edge_tol:
                            holes[m] = 2
                else:
                    for m in range(k, min(w, k + trim)):
                        if dep[m] < dep[j - 1] - edge_tol:
                            holes[m] = 2
            j = k
    nk = w
    for j in range(w - 1, -1, -1):
        if holes[j] == 0:
            nk = j
        nxt[j] = nk
    last = -1
    for j in range(w):
        if holes[j] == 0:
            last = j
            continue
        r = nxt[j]
        if last >= 0 and (r >= w or dep[last] <= dep[r]):
            src = last
        elif r < w:
            src = r
        else:
            src = -1
        if src >= 0:
            for c in range(3):
                out[j, c] = out[src, c]
            dep[j] = dep[src]
        else:
            for c in range(3):
                out[j, c] = 0.0


@njit(cache=True, parallel=True, nogil=True, error_model="numpy", fastmath=True)
def render_views_kernel(
    left, dl, wl, right, dr, wr, positions, trims, edge_tol, z_tol, agree_tol, blend_px, out, holes, depth
):
    """Render the views at ``positions`` ``(V,)`` into ``out`` ``(V, H, W, 3)`` and ``holes``
    ``(V, H, W)`` uint8 (0 seen, 1 no source saw it, 2 trimmed edge pixel; 1 and 2 are filled).
    ``depth``: ``(V, H, W)`` warped disparity (background-side value in filled pixels), or a
    ``(0, 0, 0)`` array when not wanted.
    """
    h, w = dl.shape
    nv = positions.shape[0]
    want_depth = depth.shape[0] == nv
    for y in prange(h):
        bl = np.empty((w, 5), np.float32)
        br = np.empty((w, 5), np.float32)
        dlr = np.empty(w, np.float32)
        wlr = np.empty(w, np.float32)
        blk = np.empty(w, np.bool_)
        drr = np.empty(w, np.float32)
        wrr = np.empty(w, np.float32)
        brk = np.empty(w, np.bool_)
        dep = np.empty(w, np.float32)
        nxt = np.empty(w, np.int32)
        tt = np.empty(w, np.float32)
        ct = np.empty(w, np.int32)
        _row_prep(dl, wl, y, edge_tol, dlr, wlr, blk)
        _row_prep(dr, wr, y, edge_tol, drr, wrr, brk)
        for v in range(nv):
            p = positions[v]
            _warp_row(dlr, wlr, blk, np.float32(p), z_tol, bl, tt, ct)
            _warp_row(drr, wrr, brk, np.float32(p - 1.0), z_tol, br, tt, ct)
            orow = out[v, y]
            hrow = holes[v, y]
            _blend_fill_row(left, right, y, p, bl, br, agree_tol, trims[v], edge_tol, orow, hrow, dep, nxt)
            if want_depth:
                depth[v, y, :] = dep
    if blend_px > 0:
        _blend_holes_vertically(out, holes, blend_px)


@njit(cache=True, parallel=True, nogil=True, error_model="numpy", fastmath=True)
def _blend_holes_vertically(out, holes, blend_px):
    """Replace each filled pixel of ``out`` ``(V, H, W, 3)`` by the mean of the filled pixels
    (``holes != 0``) within ``blend_px`` rows of the same column, from the values before this pass.

    Blocks of ``_BLOCK`` columns run in parallel; each keeps the original values of the
    ``2 * blend_px + 1`` rows around the current one in a small ring, so no frame-size copy.
    """
    nv, h, w = holes.shape
    m = 2 * blend_px + 1
    nblk = (w + _BLOCK - 1) // _BLOCK
    for k in prange(nv * nblk):
        v = k // nblk
        j0 = (k - v * nblk) * _BLOCK
        j1 = min(w, j0 + _BLOCK)
        hv = holes[v]
        ov = out[v]
        ring = np.empty((m, _BLOCK, 3), np.float32)
        for yy in range(min(blend_px, h)):
            for j in range(j0, j1):
                if hv[yy, j] != 0:
                    for c in range(3):
                        ring[yy % m, j - j0, c] = ov[yy, j, c]
        for y in range(h):
            ya = y + blend_px
            if ya < h:  # rows below y are still the originals
                for j in range(j0, j1):
                    if hv[ya, j] != 0:
                        for c in range(3):
                            ring[ya % m, j - j0, c] = ov[ya, j, c]
            for j in range(j0, j1):
                if hv[y, j] == 0:
                    continue
                n = 0
                s0 = np.float32(0.0)
                s1 = np.float32(0.0)
                s2 = np.float32(0.0)
                for yy in range(max(0, y - blend_px), min(h, y + blend_px + 1)):
                    if hv[yy, j] != 0:
                        r = ring[yy % m, j - j0]
                        s0 += r[0]
                        s1 += r[1]
                        s2 += r[2]
                        n += 1
                ov[y, j, 0] = s0 / n
                ov[y, j, 1] = s1 / n
                ov[y, j, 2] = s2 / n

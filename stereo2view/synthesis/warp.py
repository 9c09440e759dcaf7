"""Forward warping of one view along its disparity, with a z-buffer where nearer pixels win.

Convention: ``d = x_L - x_R`` in px at input resolution, larger ``d`` = nearer whatever its sign.
A source pixel at column ``x`` moves to ``x - shift * d(x)`` on the same row:

* left view to position ``p`` (0 = left, 1 = right): ``shift = p`` with the left-referenced map;
* right view to position ``p``: ``shift = p - 1`` with the right-referenced map
  (``x_R + (1 - p) * d_right``).

Splatting without cracks: two horizontally adjacent source pixels whose disparities differ by at
most ``edge_tol`` are one surface; the target interval between their warped positions is covered
by linear interpolation of colour, disparity and weight (so stretched surfaces get no cracks and
a constant integer shift is an exact copy). The end pixels of a surface also cover half a pixel
beyond themselves. Where several surfaces land on a target pixel, the samples within ``z_tol`` of
the largest disparity are averaged (a soft z-buffer) and the rest are hidden.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from ..errors import S2VError

logger = logging.getLogger(__name__)

__all__ = ["WarpResult", "forward_warp"]


@dataclass(frozen=True)
class WarpResult:
    """One warped view, all ``(H, W[, 3])`` at the source size.

    ``image``: float32 colour (0 at holes). ``weight``: float32 mean source weight of the visible
    samples in ``(0, 1]``, 0 at holes. ``depth_key``: float32 warped disparity of the visible
    surface (px, same convention as the source map), 0 at holes. ``holes``: bool, True where no
    source pixel landed.
    """

    image: np.ndarray
    weight: np.ndarray
    depth_key: np.ndarray
    holes: np.ndarray


def _integers_in(lo: np.ndarray, hi: np.ndarray, width: int) -> tuple[np.ndarray, np.ndarray]:
    """All integers ``j`` with ``lo[k] <= j < hi[k]`` and ``0 <= j < width``.

    Returns ``(j, k)``: the integers and the index of the interval each came from.
    """
    start = np.maximum(np.ceil(lo), 0).astype(np.int64)
    stop = np.minimum(np.ceil(hi), width).astype(np.int64)
    cnt = np.maximum(stop - start, 0)
    k = np.repeat(np.arange(cnt.size), cnt)
    first = np.cumsum(cnt) - cnt
    j = start[k] + (np.arange(k.size) - first[k])
    return j, k


def forward_warp(
    image: np.ndarray,
    disparity: np.ndarray,
    shift: float,
    weight: np.ndarray | None = None,
    edge_tol: float = 1.0,
    z_tol: float = 0.5,
) -> WarpResult:
    """Forward-warp ``image`` so that column ``x`` lands at ``x - shift * disparity(x)``.

    Args:
        image: ``(H, W, 3)`` float32 source view.
        disparity: ``(H, W)`` float32 dense disparity referenced to this view, px
            (``d = x_L - x_R``; larger = nearer, whatever its sign). Must be finite.
        shift: signed warp factor (``p`` for the left view, ``p - 1`` for the right view).
        weight: optional ``(H, W)`` float32 per-source-pixel reliability in ``(0, 1]``
            (e.g. low on depth edges); default 1.
        edge_tol: neighbours whose disparities differ by more than this (px) are different
            surfaces (no interpolation across them).
        z_tol: samples within this (px of disparity) of the nearest one at a target pixel are
            averaged; farther ones are occluded.

    Returns:
        :class:`WarpResult` at the source size.
    """
    if not isinstance(image, np.ndarray) or image.ndim != 3 or image.shape[2] != 3:
        raise S2VError(f"image must be (H, W, 3), got {getattr(image, 'shape', None)}")
    h, w = image.shape[:2]
    if not isinstance(disparity, np.ndarray) or disparity.shape != (h, w):
        raise S2VError(f"disparity must be {(h, w)}, got {getattr(disparity, 'shape', None)}")
    if not np.isfinite(disparity).all():
        raise S2VError("disparity for warping must be dense and finite (fill holes first)")
    if not np.isfinite(shift):
        raise S2VError(f"warp shift must be finite, got {shift}")
    if weight is None:
        weight = np.ones((h, w), np.float32)
    elif weight.shape != (h, w):
        raise S2VError(f"weight must be {(h, w)}, got {weight.shape}")
    if edge_tol < 0 or z_tol < 0:
        raise S2VError(f"edge_tol and z_tol must be >= 0, got {edge_tol}, {z_tol}")

    d = disparity.astype(np.float64)
    t = np.arange(w, dtype=np.float64)[None, :] - float(shift) * d  # (H, W) target columns
    conn = np.abs(np.diff(d, axis=1)) <= edge_tol  # (H, W-1): x and x+1 on one surface

    # Interior intervals between connected neighbours, linearly interpolated.
    ys, xs = np.nonzero(conn)
    t0, t1 = t[ys, xs], t[ys, xs + 1]
    j_in, k = _integers_in(np.minimum(t0, t1), np.maximum(t0, t1), w)
    span = t1[k] - t0[k]
    alpha = np.where(span != 0, (j_in - t0[k]) / np.where(span != 0, span, 1.0), 0.0)
    y_in, x_in = ys[k], xs[k]

    # Surface end caps: a start pixel covers [t - 0.5, t), an end pixel [t, t + 0.5).
    start = np.ones((h, w), bool)
    start[:, 1:] = ~conn
    end = np.ones((h, w), bool)
    end[:, :-1] = ~conn
    ys_s, xs_s = np.nonzero(start)
    ts = t[ys_s, xs_s]
    j_s, k_s = _integers_in(ts - 0.5, ts, w)
    ys_e, xs_e = np.nonzero(end)
    te = t[ys_e, xs_e]
    j_e, k_e = _integers_in(te, te + 0.5, w)

    # All samples: row, column, source (x0, x1, alpha).
    y_all = np.concatenate([y_in, ys_s[k_s], ys_e[k_e]])
    j_all = np.concatenate([j_in, j_s, j_e])
    x0 = np.concatenate([x_in, xs_s[k_s], xs_e[k_e]])
    x1 = np.concatenate([x_in + 1, xs_s[k_s], xs_e[k_e]])
    a = np.concatenate([alpha, np.zeros(k_s.size), np.zeros(k_e.size)])[:, None]  # (N, 1)

    tgt = y_all * w + j_all  # (N,) flat target index
    s0, s1 = y_all * w + x0, y_all * w + x1  # (N,) flat source indices
    a32 = a.astype(np.float32)
    d_flat = d.ravel()
    depth = (1.0 - a[:, 0]) * d_flat[s0] + a[:, 0] * d_flat[s1]
    w_flat = weight.astype(np.float32).ravel()
    wgt = np.maximum((1.0 - a32[:, 0]) * w_flat[s0] + a32[:, 0] * w_flat[s1], 1e-4)
    im_flat = image.reshape(-1, 3)
    col = (1.0 - a32) * im_flat[s0] + a32 * im_flat[s1]  # (N, 3) float32
    zmax = np.full(h * w, -np.inf)
    np.maximum.at(zmax, tgt, depth)
    keep = depth >= zmax[tgt] - z_tol
    tgt, depth, wgt, col = tgt[keep], depth[keep], wgt[keep], col[keep]

    n = h * w
    wsum = np.bincount(tgt, weights=wgt, minlength=n)
    cnt = np.bincount(tgt, minlength=n)
    holes = cnt == 0
    safe = np.where(holes, 1.0, wsum)
    out = np.stack([np.bincount(tgt, weights=wgt * col[:, c], minlength=n) for c in range(3)], axis=1)
    out /= safe[:, None]
    dkey = np.bincount(tgt, weights=wgt * depth, minlength=n) / safe
    mean_w = wsum / np.maximum(cnt, 1)
    return WarpResult(
        image=out.reshape(h, w, 3).astype(np.float32),
        weight=mean_w.reshape(h, w).astype(np.float32),
        depth_key=np.where(holes, 0.0, dkey).reshape(h, w).astype(np.float32),
        holes=holes.reshape(h, w),
    )

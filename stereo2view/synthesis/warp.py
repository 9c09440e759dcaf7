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

Speed: everything that does not depend on the shift (surface connectivity, end caps, the colour
and weight table) is computed once by :func:`prepare_warp`; :func:`warp_prepared` then costs one
``(H, W-1)`` pass to place the samples, one scatter-max that yields both the nearest disparity
and its sample (a 64-bit key: sortable disparity bits, sample index) and a gather of the winning
sample's two source pixels. Only the few target pixels with several samples within ``z_tol``
are averaged explicitly.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import cv2
import numpy as np

from ..errors import S2VError

logger = logging.getLogger(__name__)

__all__ = ["PreparedWarp", "WarpResult", "forward_warp", "prepare_warp", "warp_prepared"]

_EMPTY_KEY = np.iinfo(np.int64).min
_LOW32 = np.int64(0xFFFFFFFF)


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


@dataclass(frozen=True)
class PreparedWarp:
    """Shift-independent part of a forward warp of one ``(H, W)`` view (see :func:`prepare_warp`).

    ``table``: ``(H*W + 1, 4)`` float32 rows ``(r, g, b, weight)`` and ``d_table``
    ``(H*W + 1,)`` the disparity, per flat source pixel plus one zero row (so ``s + 1`` is always
    a valid index). ``disparity``: ``(H, W)``
    float32. ``d_pos``: ``(H, W-1)`` float32 disparity minus the frame minimum plus 1 (>= 1, so
    its float bits sort like the values). ``d_step``: ``(H, W-1)`` float32 ``d(x+1) - d(x)``.
    ``conn``: ``(H, W-1)`` bool, x and x+1 on one surface. ``caps_start``/``caps_end``: flat
    indices of the surface start/end pixels. ``x_bits``: ``(H, W-1)`` int64 ``x << fbits``.
    """

    table: np.ndarray
    d_table: np.ndarray
    rgb: np.ndarray
    weight: np.ndarray
    y_map: np.ndarray
    disparity: np.ndarray
    d_pos: np.ndarray
    d_offset: float
    d_step: np.ndarray
    conn: np.ndarray
    no_conn: np.ndarray
    edge_tol: float
    caps_start: np.ndarray
    caps_end: np.ndarray
    x_bits: np.ndarray
    fbits: int

    @property
    def shape(self) -> tuple[int, int]:
        return self.disparity.shape  # type: ignore[return-value]


def _check(image: np.ndarray, disparity: np.ndarray, weight: np.ndarray | None, edge_tol: float) -> None:
    if not isinstance(image, np.ndarray) or image.ndim != 3 or image.shape[2] != 3:
        raise S2VError(f"image must be (H, W, 3), got {getattr(image, 'shape', None)}")
    h, w = image.shape[:2]
    if not isinstance(disparity, np.ndarray) or disparity.shape != (h, w):
        raise S2VError(f"disparity must be {(h, w)}, got {getattr(disparity, 'shape', None)}")
    if not np.isfinite(disparity).all():
        raise S2VError("disparity for warping must be dense and finite (fill holes first)")
    if weight is not None and weight.shape != (h, w):
        raise S2VError(f"weight must be {(h, w)}, got {weight.shape}")
    if edge_tol < 0:
        raise S2VError(f"edge_tol must be >= 0, got {edge_tol}")
    if w < 2 or 32 - int(w).bit_length() < 8:
        raise S2VError(f"cannot warp an image {w} px wide")


def prepare_warp(
    image: np.ndarray, disparity: np.ndarray, weight: np.ndarray | None = None, edge_tol: float = 1.0
) -> PreparedWarp:
    """Precompute what every :func:`warp_prepared` of this view shares (arguments as :func:`forward_warp`)."""
    _check(image, disparity, weight, edge_tol)
    h, w = disparity.shape
    n = h * w
    d = np.ascontiguousarray(disparity, dtype=np.float32)
    table = np.zeros((n + 1, 4), np.float32)
    table[:n, :3] = image.reshape(n, 3)
    table[:n, 3] = 1.0 if weight is None else weight.reshape(n)
    d_offset = float(d.min()) - 1.0
    d_step = d[:, 1:] - d[:, :-1]  # (H, W-1)
    conn = np.abs(d_step) <= edge_tol  # (H, W-1): x and x+1 on one surface
    start = np.ones((h, w), bool)
    start[:, 1:] = ~conn
    end = np.ones((h, w), bool)
    end[:, :-1] = ~conn
    fbits = 32 - int(w).bit_length()  # fraction bits of the source position in a z-buffer key
    x_bits = np.broadcast_to(np.arange(w - 1, dtype=np.int64) << fbits, (h, w - 1))
    return PreparedWarp(
        table=table,
        d_table=np.concatenate([d.ravel(), np.zeros(1, np.float32)]),
        rgb=np.ascontiguousarray(image, dtype=np.float32),
        weight=np.ascontiguousarray(table[:n, 3].reshape(h, w)),
        y_map=np.repeat(np.arange(h, dtype=np.float32)[:, None], w, axis=1),
        disparity=d,
        d_pos=d[:, :-1] - np.float32(d_offset),
        d_offset=d_offset,
        d_step=d_step,
        conn=conn,
        no_conn=~conn,
        edge_tol=float(edge_tol),
        caps_start=np.flatnonzero(start),
        caps_end=np.flatnonzero(end),
        x_bits=x_bits,
        fbits=fbits,
    )


def _keys(d_pos: np.ndarray, x_bits: np.ndarray, alpha: np.ndarray, fbits: int) -> np.ndarray:
    """64-bit z-buffer keys: disparity bits (high 32), source position ``x + alpha`` (low 32).

    ``d_pos`` >= 1 (offset disparity), so its float32 bits sort like its values; the maximum key
    is the nearest sample (ties: the larger source position). The low bits hold ``x + alpha`` in
    fixed point with ``fbits`` fraction bits (alpha to < 1e-6), so the winner needs no
    sample-index gather. ``+=`` rather than ``|=``: alpha = 1 carries into ``x + 1``.
    """
    key = d_pos.view(np.int32).astype(np.int64)
    key <<= 32
    key += x_bits
    key += np.rint(alpha * np.float32(1 << fbits)).astype(np.int64)
    return key


def warp_prepared(prep: PreparedWarp, shift: float, z_tol: float = 0.5) -> WarpResult:
    """Forward-warp a prepared view so that column ``x`` lands at ``x - shift * disparity(x)``.

    Same result as :func:`forward_warp` (see there); ``prep`` comes from :func:`prepare_warp`.
    """
    if not np.isfinite(shift):
        raise S2VError(f"warp shift must be finite, got {shift}")
    if z_tol < 0:
        raise S2VError(f"z_tol must be >= 0, got {z_tol}")
    h, w = prep.shape
    n = h * w
    fb = prep.fbits
    d = prep.disparity
    s32 = np.float32(shift)
    t = np.arange(w, dtype=np.float32)[None, :] - s32 * d  # (H, W) target columns
    rowbase = np.arange(h, dtype=np.int64)[:, None] * w  # (H, 1)

    # Interior: the integers in [min(t0, t1), max(t0, t1)) of each connected pair (x, x+1).
    t0 = t[:, :-1]  # (H, W-1)
    span = np.float32(1.0) - s32 * prep.d_step  # t1 - t0
    if abs(shift) * prep.edge_tol < 1.0:  # connected pairs never fold over: t1 > t0
        c = np.ceil(t)
        np.clip(c, 0, w, out=c)
        lo, hi = c[:, :-1], c[:, 1:]
    else:
        t1 = t[:, 1:]
        lo = np.ceil(np.minimum(t0, t1))
        np.maximum(lo, 0, out=lo)
        hi = np.ceil(np.maximum(t0, t1))
        np.minimum(hi, w, out=hi)
    count = hi - lo
    bad = count < 0.5
    bad |= prep.no_conn
    span[span == 0] = 1.0  # only where count == 0
    alpha = lo - t0
    alpha /= span
    key = _keys(prep.d_pos + alpha * prep.d_step, prep.x_bits, alpha, fb)  # (H, W-1)
    np.copyto(key, _EMPTY_KEY, where=bad)
    tgt = np.minimum(lo, w - 1).astype(np.int64)
    tgt += rowbase
    groups = [(tgt.ravel(), key.ravel())]
    # Stretched pairs cover more than one integer (at most ~1 + |shift| * edge_tol).
    m = 1
    more = np.flatnonzero((count > m + 0.5) & prep.conn)
    while more.size:
        xm = more % (w - 1)
        jm = lo.ravel()[more] + m
        am = (jm - t0.ravel()[more]) / span.ravel()[more]
        dm = prep.d_pos.ravel()[more] + am * prep.d_step.ravel()[more]
        groups.append((more // (w - 1) * w + jm.astype(np.int64), _keys(dm, xm << fb, am, fb)))
        m += 1
        more = more[count.ravel()[more] > m + 0.5]
    # End caps: a start pixel covers [t - 0.5, t), an end pixel [t, t + 0.5) (at most one integer).
    t_flat = t.ravel()
    for caps, a, b in ((prep.caps_start, -0.5, 0.0), (prep.caps_end, 0.0, 0.5)):
        tc = t_flat[caps]
        c_lo = np.maximum(np.ceil(tc + np.float32(a)), 0)
        c_ok = np.minimum(np.ceil(tc + np.float32(b)), w) > c_lo
        xc = caps % w
        dc = d.ravel()[caps] - np.float32(prep.d_offset)
        kc = _keys(dc, xc << fb, np.zeros(caps.size, np.float32), fb)
        kc[~c_ok] = _EMPTY_KEY
        groups.append((caps - xc + np.minimum(c_lo, w - 1).astype(np.int64), kc))

    # Z-buffer: one scatter-max of the keys.
    zkey = np.full(n, _EMPTY_KEY, np.int64)
    for tgt, key in groups:
        np.maximum.at(zkey, tgt, key)
    holes = zkey == _EMPTY_KEY
    image, wd = _resample(prep, zkey.reshape(h, w), holes.reshape(h, w), fb)
    weight = np.maximum(wd[0], np.float32(1e-4))  # (H, W)
    weight[holes.reshape(h, w)] = 0.0
    depth = wd[1]  # (H, W)

    # Soft z-buffer: other samples within z_tol of the winner are averaged with it. Candidates:
    # the samples that are not the winner of their target (few: occluded ones, duplicates).
    thr_f = (depth.ravel() - np.float32(prep.d_offset + z_tol)).astype(np.float32)
    extra_t, extra_k = [], []
    for tgt, key in groups:
        cand = np.flatnonzero(key != zkey[tgt])
        kc, tc = key[cand], tgt[cand]
        e = (kc != _EMPTY_KEY) & ((kc >> 32).astype(np.int32).view(np.float32) >= thr_f[tc])
        if e.any():
            extra_t.append(tc[e])
            extra_k.append(kc[e])
    if extra_t:
        _average_extras(prep, image.reshape(n, 3), weight.reshape(n), depth.reshape(n),
                        np.concatenate(extra_t), np.concatenate(extra_k))
    return WarpResult(image=image, weight=weight, depth_key=depth, holes=holes.reshape(h, w))


def _resample(
    prep: PreparedWarp, key: np.ndarray, holes: np.ndarray, fbits: int
) -> tuple[np.ndarray, list[np.ndarray]]:
    """Colour ``(H, W, 3)`` and ``[weight, disparity]`` ``(H, W)`` of the winner keys of a map.

    One row resampling: target pixel ``(y, j)`` reads source row ``y`` at ``x + alpha``
    (linear; OpenCV's remap quantises alpha to 1/32, i.e. errors below 1/64 of a neighbour
    difference; 0 and 1/2 are exact, so integer and half-pixel shifts stay exact). Holes read
    outside the image and get 0.
    """
    h, w = prep.shape
    pos = (key & _LOW32).astype(np.float32)
    pos *= np.float32(1.0 / (1 << fbits))  # x + alpha (float32 holds it to ~1e-4 px at 2k)
    pos[holes] = -8.0
    args = (pos, prep.y_map, cv2.INTER_LINEAR)
    image = cv2.remap(prep.rgb, *args, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    maps = (prep.weight, prep.disparity)  # one channel each: OpenCV keeps these exact-ish
    wd = [cv2.remap(m, *args, borderMode=cv2.BORDER_CONSTANT, borderValue=0) for m in maps]
    return image, wd


def _decode(prep: PreparedWarp, key: np.ndarray, rowbase, fbits: int) -> tuple[np.ndarray, np.ndarray]:
    """``(..., 4)`` float32 ``(r, g, b, weight)`` and ``(...)`` disparity of the samples behind ``key``.

    ``rowbase``: the flat index of the first pixel of each key's row (broadcast to ``key``).
    """
    low = key & _LOW32
    src = low >> fbits
    src += rowbase
    alpha = (low & ((1 << fbits) - 1)).astype(np.float32)
    alpha *= np.float32(1.0 / (1 << fbits))
    np.clip(src, 0, prep.table.shape[0] - 2, out=src)
    rows = prep.table.view(np.complex64)  # (n + 1, 2): (r, g), (b, weight) as one item each
    dflat = prep.d_table
    c0 = np.stack([np.take(rows[:, 0], src), np.take(rows[:, 1], src)], axis=-1).view(np.float32)
    d0 = np.take(dflat, src)
    src += 1
    c1 = np.stack([np.take(rows[:, 0], src), np.take(rows[:, 1], src)], axis=-1).view(np.float32)
    d1 = np.take(dflat, src)
    c1 -= c0
    c1 *= alpha[..., None]
    c1 += c0
    d1 -= d0
    d1 *= alpha
    d1 += d0
    return c1, d1


def _average_extras(prep, rgb, weight, depth, tgt, key):
    """Weighted means over the winner and the extra samples of the targets that have extras."""
    w = prep.shape[1]
    u, inv = np.unique(tgt, return_inverse=True)
    v, dv = _decode(prep, key, tgt - tgt % w, prep.fbits)  # (E, 4), (E,)
    wgt = np.maximum(v[:, 3], 1e-4)
    k = u.size
    w_win = weight[u]
    wsum = w_win + np.bincount(inv, weights=wgt, minlength=k)
    cnt = 1.0 + np.bincount(inv, minlength=k)
    for c in range(3):
        rgb[u, c] = (rgb[u, c] * w_win + np.bincount(inv, weights=wgt * v[:, c], minlength=k)) / wsum
    depth[u] = (depth[u] * w_win + np.bincount(inv, weights=wgt * dv, minlength=k)) / wsum
    weight[u] = wsum / cnt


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

    Several shifts of one view: :func:`prepare_warp` once, then :func:`warp_prepared` per shift.
    """
    if not np.isfinite(shift):
        raise S2VError(f"warp shift must be finite, got {shift}")
    if edge_tol < 0 or z_tol < 0:
        raise S2VError(f"edge_tol and z_tol must be >= 0, got {edge_tol}, {z_tol}")
    return warp_prepared(prepare_warp(image, disparity, weight, edge_tol), shift, z_tol)

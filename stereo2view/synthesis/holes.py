"""Fill disocclusion holes from the background side.

Convention: ``depth`` is the warped disparity (``d = x_L - x_R``, larger = nearer) of the pixels
around the holes; the background side of a hole run is the side with the smaller ``d``. Foreground
is never smeared over background.
"""

from __future__ import annotations

import logging

import cv2
import numpy as np

from ..errors import S2VError

logger = logging.getLogger(__name__)

__all__ = ["HOLE_FILL_METHODS", "background_side", "fill_holes"]

HOLE_FILL_METHODS = ("background", "inpaint")


def background_side(holes: np.ndarray, depth: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each hole pixel, the row neighbour to copy from.

    Returns ``(src_col, has_src, fg_mask)``, all ``(H, W)``: ``src_col`` the column of the
    bordering non-hole pixel on the background side of the pixel's run (the one neighbour for runs
    touching the frame border), ``has_src`` False on rows that are all holes, and ``fg_mask`` True
    on the non-hole pixels that border a run on its foreground side.
    """
    h, w = holes.shape
    cols = np.arange(w)
    known = ~holes
    li = np.maximum.accumulate(np.where(known, cols[None, :], -1), axis=1)
    ri = np.minimum.accumulate(np.where(known, cols[None, :], w)[:, ::-1], axis=1)[:, ::-1]
    rows = np.arange(h)[:, None]
    has_l, has_r = li >= 0, ri < w
    dl = np.where(has_l, depth[rows, np.clip(li, 0, w - 1)], np.inf)
    dr = np.where(has_r, depth[rows, np.clip(ri, 0, w - 1)], np.inf)
    take_left = has_l & (dl <= dr)
    src = np.where(take_left, li, ri)
    has_src = holes & (has_l | has_r)
    src = np.where(holes & has_src, src, cols[None, :])
    fg = np.zeros((h, w), bool)
    both = holes & has_l & has_r
    fg_col = np.where(take_left, ri, li)
    yy, xx = np.nonzero(both)
    fg[yy, fg_col[yy, xx]] = True
    return src, has_src | known, fg


def fill_holes(
    image: np.ndarray,
    holes: np.ndarray,
    depth: np.ndarray,
    method: str = "background",
    blend_px: int = 2,
    inpaint_radius: float = 3.0,
) -> np.ndarray:
    """Fill ``holes`` in ``image`` from the background side of each hole run along a row.

    Args:
        image: ``(H, W, 3)`` float32 colour; values under ``holes`` are ignored.
        holes: ``(H, W)`` bool, True where the pixel must be filled.
        depth: ``(H, W)`` float32 disparity of the non-hole pixels, px (larger = nearer).
        method: ``"background"``: copy the background-side pixel along the row, then smooth the
            filled pixels vertically over ``2 * blend_px + 1`` rows (filled pixels only);
            ``"inpaint"``: OpenCV Telea inpainting with the foreground-side neighbours of each
            run masked out too, so only background texture is propagated.
        blend_px: vertical smoothing half-size for ``"background"`` (0 = off).
        inpaint_radius: Telea radius, px.

    Returns:
        ``(H, W, 3)`` float32 with the holes filled (other pixels unchanged). Rows that are all
        holes take the column-wise nearest filled value.
    """
    if image.ndim != 3 or image.shape[2] != 3 or holes.shape != image.shape[:2]:
        raise S2VError(f"image {image.shape} and holes {holes.shape} do not match")
    if depth.shape != holes.shape:
        raise S2VError(f"depth {depth.shape} and holes {holes.shape} do not match")
    if method not in HOLE_FILL_METHODS:
        raise S2VError(f"unknown hole-fill method {method!r}; choose one of {', '.join(HOLE_FILL_METHODS)}")
    if not holes.any():
        return image.astype(np.float32, copy=True)
    h, w = holes.shape
    if holes.all():
        logger.warning("view has no visible pixel; filling with black")
        return np.zeros_like(image, dtype=np.float32)
    if method == "background":
        return _fill_background(image, holes, depth, blend_px)
    src, has_src, fg = background_side(holes, depth)
    out = image.astype(np.float32, copy=True)
    out[holes] = 0.0
    if method == "inpaint":
        # Mask a band of foreground beside each run so Telea propagates background only.
        band = int(np.ceil(inpaint_radius)) + 1
        fg = cv2.dilate(fg.astype(np.uint8), np.ones((1, 2 * band + 1), np.uint8)).astype(bool)
        mask = (holes | fg).astype(np.uint8)
        # Telea on float32 input overshoots; run it on 16-bit channels (one at a time).
        hi = max(1.0, float(out[~holes].max()))
        u16 = np.clip(out / hi * 65535.0 + 0.5, 0, 65535).astype(np.uint16)
        filled = np.stack(
            [
                cv2.inpaint(np.ascontiguousarray(u16[..., c]), mask, inpaint_radius, cv2.INPAINT_TELEA)
                for c in range(3)
            ],
            axis=-1,
        ).astype(np.float32) * (hi / 65535.0)
        out[holes] = filled[holes]
        return out
    raise AssertionError(method)  # unreachable: checked above


def _fill_background(image: np.ndarray, holes: np.ndarray, depth: np.ndarray, blend_px: int) -> np.ndarray:
    """The ``"background"`` method of :func:`fill_holes`, computed at the hole pixels only."""
    h, w = holes.shape
    cols = np.arange(w, dtype=np.int32)
    known = ~holes
    li = np.where(known, cols, np.int32(-1))
    np.maximum.accumulate(li, axis=1, out=li)  # (H, W) last known column at or left of x
    ri = np.where(known, cols, np.int32(w))[:, ::-1]
    ri = np.minimum.accumulate(ri, axis=1)[:, ::-1]  # (H, W) first known column at or right of x
    hf = np.flatnonzero(holes)  # (K,) flat hole pixels
    base = hf - hf % w  # (K,) flat index of the row start
    lh, rh = li.ravel()[hf].astype(np.int64), ri.ravel()[hf].astype(np.int64)
    has_l, has_r = lh >= 0, rh < w
    d_flat = depth.reshape(-1)
    dl = np.where(has_l, d_flat[base + np.clip(lh, 0, w - 1)], np.inf)
    dr = np.where(has_r, d_flat[base + np.clip(rh, 0, w - 1)], np.inf)
    src = base + np.where(has_l & (dl <= dr), lh, rh)  # (K,) background-side neighbour
    has = has_l | has_r
    out = image.astype(np.float32, copy=True)
    flat = out.reshape(-1, 3)
    flat[hf[has]] = flat[src[has]]
    empty_rows = ~known.any(axis=1)
    if empty_rows.any():
        flat[hf[~has]] = 0.0
        good = np.nonzero(~empty_rows)[0]
        nearest = good[np.clip(np.searchsorted(good, np.arange(h)), 0, good.size - 1)]
        prev = good[np.clip(np.searchsorted(good, np.arange(h)) - 1, 0, good.size - 1)]
        pick = np.where(np.abs(prev - np.arange(h)) < np.abs(nearest - np.arange(h)), prev, nearest)
        out[empty_rows] = out[pick[empty_rows]]
    if blend_px > 0:
        # Vertical box mean over the filled pixels only, evaluated at the filled pixels.
        k = 2 * blend_px + 1
        filled = np.zeros_like(out)
        filled.reshape(-1, 3)[hf] = flat[hf]
        num = cv2.boxFilter(filled, -1, (1, k), normalize=False)
        den = cv2.boxFilter(holes.astype(np.float32), -1, (1, k), normalize=False)
        flat[hf] = num.reshape(-1, 3)[hf] / np.maximum(den.reshape(-1)[hf], 1e-6)[:, None]
    return out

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
    src, has_src, fg = background_side(holes, depth)
    rows = np.arange(h)[:, None]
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
    copy = out[rows, src]  # (H, W, 3)
    out = np.where(holes[..., None], copy, out)
    empty_rows = ~has_src.all(axis=1)
    if empty_rows.any():
        good = np.nonzero(~empty_rows)[0]
        nearest = good[np.clip(np.searchsorted(good, np.arange(h)), 0, good.size - 1)]
        prev = good[np.clip(np.searchsorted(good, np.arange(h)) - 1, 0, good.size - 1)]
        pick = np.where(np.abs(prev - np.arange(h)) < np.abs(nearest - np.arange(h)), prev, nearest)
        out[empty_rows] = out[pick[empty_rows]]
    if blend_px > 0:
        k = 2 * blend_px + 1
        m = holes.astype(np.float32)
        num = cv2.boxFilter(out * m[..., None], -1, (1, k), normalize=False)
        den = cv2.boxFilter(m, -1, (1, k), normalize=False)
        sm = num / np.maximum(den, 1e-6)[..., None]
        out = np.where(holes[..., None], sm, out)
    return out.astype(np.float32)

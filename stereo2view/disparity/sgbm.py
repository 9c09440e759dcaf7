"""Classical backend: OpenCV semi-global block matching over any signed disparity range.

Convention: ``d = x_L - x_R`` in px at input resolution (left map) and
``d_right(x_R) = x_L - x_R`` (right map, same sign). Larger ``d`` is nearer.

OpenCV searches ``[minDisparity, minDisparity + numDisparities)`` with ``numDisparities`` a
positive multiple of 16, and gives no answer for the first ``minDisparity + numDisparities``
columns and the last ``-minDisparity`` columns. To search any signed range over the whole frame,
both views are placed on a wider canvas with an integer offset between them so that the canvas
disparity ``d - floor(dmin)`` is in ``[0, N)``; the offset is added back afterwards. Matches that
fall outside the real right view, values outside the requested range and OpenCV's invalid code
are invalid; the left-right check (:func:`~.postprocess.lr_check`) then sets the valid masks and
:func:`~.postprocess.fill_from_background` the dense maps.
"""

from __future__ import annotations

import logging
import math

import cv2
import numpy as np

from ..errors import S2VError
from ..types import Disparity, DisparityRange, StereoPair
from .base import register_backend
from .edge_median import edge_weighted_median_views
from .postprocess import confidence_from_lr, fill_from_background, lr_check
from .propagation import channel_mean
from .subpixel import polish_views
from .vertical import RowAlignment, RowOffset, estimate_on_aligned_rows

logger = logging.getLogger(__name__)

__all__ = ["SGBMBackend", "to_uint8"]


def to_uint8(left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Both ``(H, W, 3)`` float32 RGB views to uint8 BGR with one shared scale.

    Integer sources are in ``[0, 1]``; float (EXR) sources may exceed 1, so both views are divided
    by ``max(1, 99.9th percentile)`` of the pair before clipping.
    """
    hi = float(np.percentile(np.concatenate([left.ravel(), right.ravel()]), 99.9))
    scale = 255.0 / max(1.0, hi) if np.isfinite(hi) else 255.0
    out = []
    for img in (left, right):
        u8 = np.clip(np.nan_to_num(img, nan=0.0) * scale + 0.5, 0, 255).astype(np.uint8)
        out.append(np.ascontiguousarray(u8[:, :, ::-1]))
    return out[0], out[1]


SPECKLE_WINDOW = 100  # px: smaller regions that stand out are speckles (the learned backends too)
SPECKLE_RANGE = 2  # px: the largest step inside a speckle region


@register_backend("sgbm")
class SGBMBackend:
    """OpenCV StereoSGBM with signed-range support, left-right check and background filling.

    Args:
        block_size: odd matching block size, px (at the matching resolution).
        p1, p2: SGM smoothness penalties; default ``8*3*bs^2`` and ``32*3*bs^2``.
        uniqueness: OpenCV uniqueness ratio, percent.
        speckle_window: OpenCV speckle filter region size, px (0 = off).
        speckle_range: largest disparity variation inside a speckle region, px.
        mode: an OpenCV ``STEREO_SGBM_MODE_*`` constant.
        lr_tol: left-right check tolerance, px at input resolution.
        downscale: integer factor to match at a lower resolution (1 = full); maps are returned
            at input resolution, in input pixels.
        edge_median: window radius of the colour-guided weighted median at the filled maps'
            depth edges (:mod:`.edge_median`, the learned backend's last step); 0 (the default,
            OpenCV's matcher with our check and fill: the baseline) is off. On the dev scenes 3
            lowered dense bad-2 on all five sets (Middlebury 2006 10.70 -> 10.27 %).
        subpixel, smooth: the learned backend's sub-pixel polish of the filled maps, last
            (:func:`.subpixel.polish_views`: a parabola fit on textured windows, a range-bilateral
            smoothing of ``smooth`` px); off by default (the baseline). With ``edge_median=3``,
            ``subpixel=true`` and ``smooth=3`` the dev bad-2 fell on all five sets (Middlebury
            2006 10.16 %, KITTI D1 2.10 against 2.59) and view3 rose to 35.81 dB (35.62).
        align_rows: undo the right view's vertical misalignment first (:mod:`.vertical`, as the
            learned backend does by default); off by default (the baseline).
    """

    name = "sgbm"
    version = f"opencv-{cv2.__version__}"

    def __init__(
        self,
        block_size: int = 5,
        p1: int | None = None,
        p2: int | None = None,
        uniqueness: int = 10,
        speckle_window: int = SPECKLE_WINDOW,
        speckle_range: int = SPECKLE_RANGE,
        mode: int = cv2.STEREO_SGBM_MODE_SGBM_3WAY,
        lr_tol: float = 1.0,
        downscale: int = 1,
        edge_median: int = 0,
        subpixel: bool = False,
        smooth: float = 0.0,
        align_rows: bool = False,
    ) -> None:
        self.rows = RowAlignment(align_rows)
        if block_size < 1 or block_size % 2 == 0:
            raise S2VError(f"sgbm block_size must be a positive odd number, got {block_size}")
        if int(downscale) != downscale or downscale < 1:
            raise S2VError(f"sgbm downscale must be an integer >= 1, got {downscale}")
        if not lr_tol > 0:
            raise S2VError(f"sgbm lr_tol must be > 0, got {lr_tol}")
        self.block_size = int(block_size)
        self.p1 = int(p1) if p1 is not None else 8 * 3 * block_size**2
        self.p2 = int(p2) if p2 is not None else 32 * 3 * block_size**2
        if not 0 <= self.p1 < self.p2:
            raise S2VError(f"sgbm needs 0 <= p1 < p2, got p1={self.p1}, p2={self.p2}")
        self.uniqueness = int(uniqueness)
        self.speckle_window = int(speckle_window)
        self.speckle_range = int(speckle_range)
        self.mode = int(mode)
        self.lr_tol = float(lr_tol)
        self.downscale = int(downscale)
        if int(edge_median) != edge_median or edge_median < 0:
            raise S2VError(f"sgbm edge_median must be a window radius >= 0, got {edge_median}")
        self.edge_median = int(edge_median)
        if not smooth >= 0:
            raise S2VError(f"sgbm smooth must be a disparity sigma in px >= 0 (0: off), got {smooth}")
        self.subpixel, self.smooth = bool(subpixel), float(smooth)

    # -- one direction -------------------------------------------------------------------------
    def _match(self, ref: np.ndarray, other: np.ndarray, dmin: float, dmax: float) -> np.ndarray:
        """Raw disparity of ``ref`` against ``other`` (uint8 BGR, same shape), NaN = no answer.

        ``d = x_ref - x_other``, searched over ``[dmin, dmax]`` (px at this resolution).
        """
        h, w = ref.shape[:2]
        off = math.floor(dmin)
        n = max(16, int(math.ceil((math.ceil(dmax) - off + 1) / 16.0)) * 16)
        # Canvas: ref at column a, other at column b = a + off, so canvas d_c = d - off in [0, n).
        # OpenCV answers canvas columns >= n only, hence a >= n (plus margin for the block).
        margin = self.block_size // 2 + 1
        a = n + margin + max(0, -off)
        b = a + off
        wc = max(a, b) + w + margin
        # Replicate the views' borders into the canvas so the cost near the frame edge is sane;
        # matches landing there are invalidated below anyway.
        canvas_ref = cv2.copyMakeBorder(ref, 0, 0, a, wc - a - w, cv2.BORDER_REPLICATE)
        canvas_oth = cv2.copyMakeBorder(other, 0, 0, b, wc - b - w, cv2.BORDER_REPLICATE)
        matcher = cv2.StereoSGBM_create(  # type: ignore[attr-defined]
            minDisparity=0,
            numDisparities=n,
            blockSize=self.block_size,
            P1=self.p1,
            P2=self.p2,
            disp12MaxDiff=-1,
            preFilterCap=63,
            uniquenessRatio=self.uniqueness,
            speckleWindowSize=self.speckle_window,
            speckleRange=self.speckle_range,
            mode=self.mode,
        )
        raw = matcher.compute(canvas_ref, canvas_oth)[:, a : a + w]  # (H, W) int16, 16 * d_c
        d = raw.astype(np.float32) / 16.0 + off
        bad = raw < 0  # OpenCV's invalid code is (minDisparity - 1) * 16 = -16
        x = np.arange(w, dtype=np.float32)[None, :]
        x_other = x - d
        bad |= (d < dmin) | (d > dmax) | (x_other < -0.5) | (x_other > w - 0.5)
        d[bad] = np.nan
        return d

    def _estimate_raw(self, left: np.ndarray, right: np.ndarray, drange: DisparityRange):
        """Left and right raw maps at input resolution, NaN = no answer."""
        h, w = left.shape[:2]
        s = self.downscale
        if s > 1:
            size = (max(1, round(w / s)), max(1, round(h / s)))
            left = cv2.resize(left, size, interpolation=cv2.INTER_AREA)
            right = cv2.resize(right, size, interpolation=cv2.INTER_AREA)
        sx = left.shape[1] / w  # exact horizontal scale of the matching resolution
        dmin, dmax = drange.dmin * sx, drange.dmax * sx
        d_left = self._match(left, right, dmin, dmax)
        # Flipped (R, L): flipped "left" column u = W-1-x_R, "right" u' = W-1-x_L, so
        # u - u' = x_L - x_R = d: the same sign and range; flip the answer back to x_R.
        d_right = self._match(right[:, ::-1].copy(), left[:, ::-1].copy(), dmin, dmax)[:, ::-1]
        if s > 1:
            d_left = cv2.resize(d_left, (w, h), interpolation=cv2.INTER_NEAREST) / sx
            d_right = cv2.resize(d_right, (w, h), interpolation=cv2.INTER_NEAREST) / sx
        return d_left.astype(np.float32), np.ascontiguousarray(d_right, dtype=np.float32)

    def fix_row_offset(self, offset: RowOffset | None) -> None:
        """Undo ``offset`` on every later pair instead of fitting each (``align_rows``; video)."""
        self.rows.fix(offset)

    def estimate(self, pair: StereoPair, drange: DisparityRange) -> Disparity:
        """Estimate left- and right-referenced disparity for ``pair`` over the signed ``drange``.

        Returns dense maps (``d = x_L - x_R``, px at input resolution, float32 ``(H, W)``), the
        valid masks (finite, in range, passing the left-right check within ``lr_tol``) and a
        confidence in ``[0, 1]`` from the left-right disagreement.
        """
        drange.check_fits(pair.width)
        return estimate_on_aligned_rows(lambda p: self._estimate(p, drange), pair, self.rows.offset_for(pair))

    def _estimate(self, pair: StereoPair, drange: DisparityRange) -> Disparity:
        """:meth:`estimate` of a pair whose rows match."""
        left, right = to_uint8(pair.left, pair.right)
        d_left, d_right = self._estimate_raw(left, right, drange)
        valid_l, valid_r = lr_check(d_left, d_right, tol=self.lr_tol)
        conf_l, conf_r = confidence_from_lr(d_left, d_right, (valid_l, valid_r), tol=self.lr_tol)  # type: ignore[arg-type]
        logger.debug(
            "sgbm frame %d: %.1f%% left / %.1f%% right valid",
            pair.index,
            100 * valid_l.mean(),
            100 * valid_r.mean(),
        )
        filled = fill_from_background(d_left, valid_l), fill_from_background(d_right, valid_r)
        if self.edge_median:
            filled = edge_weighted_median_views(*filled, pair.left, pair.right, self.edge_median)
        if self.subpixel or self.smooth:
            g_l, g_r = (channel_mean(v) for v in (pair.left, pair.right)) if self.subpixel else (None, None)
            polished = polish_views(*filled, g_l, g_r, self.subpixel, self.smooth)
            filled = tuple(np.clip(d, drange.dmin, drange.dmax) for d in polished)
        return Disparity(
            left=filled[0],
            right=filled[1],
            confidence=conf_l,
            valid=valid_l,
            confidence_right=conf_r,
            valid_right=valid_r,
            range=drange,
            backend=self.name,
            version=self.version,
        )

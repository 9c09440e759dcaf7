"""Estimating at a lower working resolution: the pair, the signed range and the temporal prior
go down, the maps come back up.

Disparity ``d = x_left - x_right`` in px at the resolution of the maps it belongs to: a map made
at a working width ``ws`` of an input ``w`` px wide holds ``d * ws / w``, so it is divided by
that factor on the way up (and the range and the prior multiplied by it on the way down). Signs
and reference views are unchanged. The maps come up by nearest neighbour (no made-up values
between a near and a far surface); the backend then moves their depth edges onto the
full-resolution colour edges and refits the sub-pixel values (:mod:`.edge_median`,
:mod:`.subpixel`).
"""

from __future__ import annotations

import math
from dataclasses import replace

import cv2
import numpy as np

from ..temporal_prior import TemporalPrior
from ..types import DisparityRange, StereoPair

__all__ = [
    "downscale_pair",
    "downscale_prior",
    "downscale_range",
    "upscale_map",
    "work_scale_for",
    "work_size",
]

MIN_WORK_SIDE = 32  # px: the smallest working height or width (the networks pad to 16)


def work_scale_for(height: int, width: int, scale: float = 1.0, max_pixels: int = 0) -> float:
    """The scale to estimate a ``height x width`` frame at: ``scale`` (0 < scale <= 1), lowered
    so that the working frame holds at most ``max_pixels`` pixels (0: no such cap)."""
    if not 0.0 < scale <= 1.0:
        raise ValueError(f"work scale must be in (0, 1], got {scale}")
    if max_pixels < 0 or int(max_pixels) != max_pixels:
        raise ValueError(f"work pixels must be an integer >= 0 (0: no cap), got {max_pixels}")
    if max_pixels and height * width > max_pixels:
        return min(scale, math.sqrt(max_pixels / (height * width)))
    return scale


def work_size(height: int, width: int, scale: float) -> tuple[int, int]:
    """``(hs, ws)``: the working size of an input ``height x width`` at ``scale`` (0 < scale <= 1),
    at least :data:`MIN_WORK_SIDE` px a side (never above the input's)."""
    if not 0.0 < scale <= 1.0:
        raise ValueError(f"work scale must be in (0, 1], got {scale}")
    return (
        min(height, max(MIN_WORK_SIDE, round(height * scale))),
        min(width, max(MIN_WORK_SIDE, round(width * scale))),
    )


def downscale_pair(pair: StereoPair, hs: int, ws: int) -> StereoPair:
    """Both views resampled to ``hs x ws`` (area averaging: no aliasing of fine texture)."""
    left, right = (
        cv2.resize(np.ascontiguousarray(v), (ws, hs), interpolation=cv2.INTER_AREA)
        for v in (pair.left, pair.right)
    )
    return replace(pair, left=left, right=right)


def downscale_range(drange: DisparityRange, sx: float) -> DisparityRange:
    """The range in working px (``sx`` = working width / input width), rounded outwards."""
    return DisparityRange(math.floor(drange.dmin * sx), math.ceil(drange.dmax * sx))


def downscale_prior(prior: TemporalPrior, hs: int, ws: int, sx: float) -> TemporalPrior:
    """The prior's maps at ``hs x ws`` (nearest: its NaN holes stay holes) in working px."""

    def down(d: np.ndarray) -> np.ndarray:
        return cv2.resize(
            np.ascontiguousarray(d, np.float32), (ws, hs), interpolation=cv2.INTER_NEAREST
        ) * np.float32(sx)

    return TemporalPrior(down(prior.left), down(prior.right))


def upscale_map(m: np.ndarray, height: int, width: int, sx: float | None = None) -> np.ndarray:
    """An ``(hs, ws)`` working map at ``height x width`` by nearest neighbour. ``sx``: a
    disparity map's factor (working width / input width): its values are divided by it; ``None``
    for other maps (confidence, masks), which keep their values and dtype."""
    is_mask = m.dtype == np.bool_
    src = m.astype(np.uint8) if is_mask else np.ascontiguousarray(m)
    up = cv2.resize(src, (width, height), interpolation=cv2.INTER_NEAREST)
    if is_mask:
        return up.astype(bool)
    return up / np.float32(sx) if sx is not None else up

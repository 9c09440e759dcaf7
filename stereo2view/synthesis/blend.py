"""Blend the left and right warps at a view position.

Convention: position ``p`` (0 = left view, 1 = right view, outside [0, 1] extrapolates); warped
disparities follow ``d = x_L - x_R`` with larger ``d`` = nearer.
"""

from __future__ import annotations

import logging

import numpy as np

from ..errors import S2VError
from .warp import WarpResult

logger = logging.getLogger(__name__)

__all__ = ["blend_warps"]


def blend_warps(
    left: WarpResult, right: WarpResult, position: float, agree_tol: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Combine the two warps into one view.

    Args:
        left: the left view warped to ``position``.
        right: the right view warped to ``position``.
        position: view position ``p``; the left warp is weighted by ``clip(1 - p, 0, 1)`` and the
            right one by ``clip(p, 0, 1)``, each times its per-pixel source weight.
        agree_tol: warped disparities within this (px) are the same surface and are mixed
            (:attr:`.views.SynthesisConfig.agree_tol`);
            otherwise the nearer (larger ``d``) surface is taken.

    Returns:
        ``(image, holes, depth)``: ``(H, W, 3)`` float32 colour, ``(H, W)`` bool True where
        neither warp has a sample, ``(H, W)`` float32 disparity of the chosen surface (0 at holes).
        A pixel seen by one warp only takes that warp.
    """
    if left.image.shape != right.image.shape:
        raise S2VError(f"warps differ in shape: {left.image.shape} vs {right.image.shape}")
    if not np.isfinite(position):
        raise S2VError(f"view position must be finite, got {position}")
    wl0 = np.float32(np.clip(1.0 - position, 0.0, 1.0))
    wr0 = np.float32(np.clip(position, 0.0, 1.0))
    vl, vr = ~left.holes, ~right.holes
    dl, dr = left.depth_key, right.depth_key
    both = vl & vr
    diff = dl - dr
    agree = both & (np.abs(diff) <= agree_tol)
    only_l = vl & ~(vr & (agree | (diff <= 0)))  # left only, or both and the left is nearer
    only_r = vr & ~(vl & (agree | (diff > 0)))

    a = wl0 * left.weight
    b = wr0 * right.weight
    tot = a + b
    # Weight 0 on both (e.g. extrapolating with an edge-weighted sample): fall back to positions.
    fallback = agree & (tot <= 0)
    if fallback.any():
        a[fallback] = wl0 + np.float32(1e-6)
        b[fallback] = wr0 + np.float32(1e-6)
        tot[fallback] = a[fallback] + b[fallback]
    tot[~agree] = 1.0
    a /= tot
    b /= tot
    fl = np.where(agree, a, only_l).astype(np.float32, copy=False)  # (H, W)
    fr = np.where(agree, b, only_r).astype(np.float32, copy=False)
    image = fl[..., None] * left.image
    image += fr[..., None] * right.image
    depth = fl * dl
    depth += fr * dr
    holes = ~(vl | vr)
    return image.astype(np.float32, copy=False), holes, depth.astype(np.float32, copy=False)

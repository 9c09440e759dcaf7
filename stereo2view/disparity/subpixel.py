"""Sub-pixel polish of dense disparity maps: a photometric parabola fit, then a range-bilateral
smoothing.

The maps of the learned chain are right to the pixel far more often than sgbm's but less often
to half a pixel (dev Middlebury 2006, non-occluded: 20.8 % of the pixels off by more than 0.5 px
against sgbm's 17.2 %): the propagation and the medians pick values from a few candidates, so
a surface is a patchwork of slightly different values. A novel view shows that as wobbling
texture. Two classic steps fix much of it:

* :func:`refine_subpixel`: the windowed squared difference between the reference view and the
  other view sampled along the map (``x + sign * (d + o)``), at offsets ``o = -step, 0, +step``
  of the whole window, and the vertex of the parabola through the three costs (as sgbm's
  sub-pixel step, but on the map's own shape, so slanted surfaces keep their slant). Only where
  the window has texture: on a flat area the costs are noise.
* :func:`smooth_disparity`: a bilateral filter over the map's own values: a pixel averages the
  neighbours within a few px of disparity, so the patchwork evens out and steps of more than
  that (depth edges) stay.

Disparity ``d = x_left - x_right`` in input px; left reference: ``sign = -1`` (the match of ``x``
is ``x - d``), right reference ``+1``. Both are shift-invariant: adding a constant to ``d`` and
shifting the other view by it gives the same result, so the signed range stays free.
"""

from __future__ import annotations

import cv2
import numpy as np

from ..threads import in_parallel

__all__ = ["polish_views", "refine_subpixel", "smooth_disparity"]

# Defaults, measured on the dev scenes (the learned chain's final maps, Middlebury 2006 views):
SUBPIXEL_WINDOW = 7  # px, side of the cost window
SUBPIXEL_STEP = 0.5  # px, the offsets of the parabola (and the largest move)
# Mean squared horizontal grey gradient over the window ([0, 1] grey, per px) below which the
# window is flat: 1e-3 is a mean step of about 8 grey levels of 255 per px.
MIN_TEXTURE = 1e-3
SMOOTH_SIGMA = 3.0  # px of disparity: a neighbour this far off in value weighs exp(-1/2) of an equal one
SMOOTH_DIAMETER = 9  # px, the filter's window
SMOOTH_SPACE = 3.0  # px, its spatial sigma


def _check(d: np.ndarray, name: str = "d") -> np.ndarray:
    if d.ndim != 2:
        raise ValueError(f"{name} must be an (H, W) map, got shape {d.shape}")
    out = np.ascontiguousarray(d, dtype=np.float32)
    if not np.isfinite(out).all():
        raise ValueError(f"{name} must be finite (a dense map)")
    return out


def refine_subpixel(
    d: np.ndarray,
    ref_grey: np.ndarray,
    other_grey: np.ndarray,
    sign: int,
    window: int = SUBPIXEL_WINDOW,
    step: float = SUBPIXEL_STEP,
    min_texture: float = MIN_TEXTURE,
    engine: str = "compiled",
) -> np.ndarray:
    """``(H, W)`` float32 map ``d`` moved by at most ``step`` px per pixel to the photometric
    optimum of its window (module doc).

    ``ref_grey``: ``(H, W)`` grey of the map's reference view, ``other_grey`` of the other view
    (values in ``[0, 1]``; NaN/inf read as 0). ``sign``: ``-1`` for a left-referenced map, ``+1``
    for a right-referenced one. Pixels whose window leaves the other view, is flat (mean squared
    horizontal gradient ``<= min_texture``) or has no convex cost are left as they are.
    ``engine``: ``"compiled"`` (:mod:`.subpixel_kernel`, one pass over the rows; 1080p: about 5x
    faster) or ``"opencv"`` (the reference, whole-image passes); the same values to the order of
    float64 sums.
    """
    if sign not in (-1, 1):
        raise ValueError(f"sign must be -1 (left reference) or +1 (right reference), got {sign}")
    if window < 1 or window % 2 == 0 or step <= 0 or min_texture < 0:
        raise ValueError(
            f"need an odd window >= 1, step > 0 and min_texture >= 0, got {window}, {step}, {min_texture}"
        )
    if engine not in ("compiled", "opencv"):
        raise ValueError(f"engine must be 'compiled' or 'opencv', got {engine!r}")
    d = _check(d)
    a, b = (_check_grey(g, d.shape) for g in (ref_grey, other_grey))
    h, w = d.shape
    if engine == "compiled" and min(h, w) >= window:
        from .subpixel_kernel import subpixel_kernel  # numba: compiled (or cached) on first use

        out = np.empty_like(d)
        subpixel_kernel(d, a, b, sign, window, float(step), float(min_texture), out)
        return out
    ksize = (window, window)
    grid_y = np.ascontiguousarray(np.broadcast_to(np.arange(h, dtype=np.float32)[:, None], (h, w)))
    base = np.arange(w, dtype=np.float32)[None, :] + np.float32(sign) * d  # where x matches at d
    costs = []
    for o in (-step, 0.0, step):
        warped = cv2.remap(
            b, base + np.float32(sign * o), grid_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
        )
        cv2.subtract(a, warped, dst=warped)
        costs.append(cv2.boxFilter(cv2.multiply(warped, warped), -1, ksize))
    c_minus, c_zero, c_plus = costs
    curv = c_minus + c_plus
    curv -= 2.0 * c_zero
    grad = cv2.Sobel(a, cv2.CV_32F, 1, 0, ksize=1, scale=0.5)  # central difference, px^-1
    texture = cv2.boxFilter(cv2.multiply(grad, grad), -1, ksize)
    # every sample of the window, at both offsets, inside the other view
    inside = ((base >= step) & (base <= w - 1 - step)).view(np.uint8)
    all_inside = cv2.erode(inside, np.ones(ksize, np.uint8), borderType=cv2.BORDER_REPLICATE) > 0
    ok = (curv > 1e-7) & (texture > min_texture) & all_inside
    delta = np.zeros_like(d)
    np.divide((c_minus - c_plus) * np.float32(step), 2.0 * curv, out=delta, where=ok)
    np.clip(delta, -step, step, out=delta)
    return d + delta


def _check_grey(g: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """``g`` as contiguous float32, NaN and inf as 0."""
    if g.shape != shape:
        raise ValueError(f"grey image {g.shape} does not match the map {shape}")
    g = np.ascontiguousarray(g, dtype=np.float32)
    return g if np.isfinite(g).all() else np.nan_to_num(g, posinf=0.0, neginf=0.0)


def smooth_disparity(
    d: np.ndarray,
    sigma: float = SMOOTH_SIGMA,
    diameter: int = SMOOTH_DIAMETER,
    sigma_space: float = SMOOTH_SPACE,
) -> np.ndarray:
    """``(H, W)`` float32 map after a bilateral filter over its own values (``sigma`` px of
    disparity, ``diameter`` px window, ``sigma_space`` px; OpenCV's, borders reflected)."""
    if sigma <= 0 or diameter < 1 or sigma_space <= 0:
        raise ValueError(
            f"need sigma > 0, diameter >= 1 and sigma_space > 0, got {sigma}, {diameter}, {sigma_space}"
        )
    return cv2.bilateralFilter(_check(d), int(diameter), float(sigma), float(sigma_space))


def polish_views(
    d_left: np.ndarray,
    d_right: np.ndarray,
    grey_left: np.ndarray | None,
    grey_right: np.ndarray | None,
    subpixel: bool = True,
    smooth: float = SMOOTH_SIGMA,
) -> tuple[np.ndarray, np.ndarray]:
    """Both ``(H, W)`` maps of a pair (left- and right-referenced, px) after
    :func:`refine_subpixel` (when ``subpixel``; ``grey_left``/``grey_right``: the views' ``(H, W)``
    greys, which only it needs) and :func:`smooth_disparity` (``smooth``: its disparity sigma,
    0 = off)."""
    if smooth < 0:
        raise ValueError(f"smooth must be a disparity sigma in px >= 0 (0: off), got {smooth}")
    if subpixel and (grey_left is None or grey_right is None):
        raise ValueError("the sub-pixel fit needs the greys of both views")

    def one(d: np.ndarray, ref: np.ndarray | None, other: np.ndarray | None, sign: int) -> np.ndarray:
        if subpixel:
            assert ref is not None and other is not None  # checked above
            d = refine_subpixel(d, ref, other, sign)
        return smooth_disparity(d, smooth) if smooth else d

    left, right = in_parallel(  # the two maps side by side (the kernels release the GIL)
        lambda: one(d_left, grey_left, grey_right, -1), lambda: one(d_right, grey_right, grey_left, +1)
    )
    return left, right

"""Novel views from a stereo pair and its disparity maps.

Convention: position ``p`` = 0 is the left view, 1 the right view; values in between interpolate
and values outside extrapolate. ``d = x_L - x_R`` (px, input resolution, larger = nearer). A
point at ``x_L`` in the left view appears at ``x_L - p * d`` in view ``p``; a point at ``x_R`` in
the right view at ``x_R + (1 - p) * d_right``.

Steps: per-source reliability weights (low on depth edges, where pixels mix foreground and
background colours), forward warp of both views (:mod:`.warp`), blend (:mod:`.blend`), fill the
remaining holes from the background side (:mod:`.holes`).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from ..errors import S2VError
from ..types import Disparity, StereoPair, View
from .blend import blend_warps
from .holes import HOLE_FILL_METHODS, fill_holes
from .warp import PreparedWarp, prepare_warp, warp_prepared

logger = logging.getLogger(__name__)

__all__ = [
    "SynthesisConfig",
    "source_weights",
    "evenly_spaced_positions",
    "synthesize_view",
    "synthesize_views",
]


@dataclass(frozen=True)
class SynthesisConfig:
    """Settings of the view synthesizer (all distances in px at input resolution).

    * ``edge_tol``: disparity step above which neighbours are different surfaces (no crack
      filling across, and the step is a depth edge).
    * ``edge_dilate``: pixels within this distance of a depth edge get ``edge_weight``.
    * ``edge_weight``: source weight of those pixels in ``(0, 1]`` (1 = no edge handling); the other
      view wins where it sees the same surface with a better weight.
    * ``z_tol``: soft z-buffer tolerance, px of disparity.
    * ``agree_tol``: warped disparities of the two views within this are mixed, else nearer wins.
    * ``hole_fill``: ``"background"`` or ``"inpaint"`` (see :func:`.holes.fill_holes`).
    * ``hole_blend``: vertical smoothing half-size of background-filled holes.
    * ``confidence_floor``: the disparity confidence scales the source weight, floored at this
      value (1 = ignore the confidence), so where both views see a surface the better-estimated
      one dominates. Off by default: neutral on the dev set (GT and sgbm disparities).
    """

    edge_tol: float = 1.0
    edge_dilate: int = 1
    edge_weight: float = 0.05
    z_tol: float = 0.5
    agree_tol: float = 1.0
    hole_fill: str = "background"
    hole_blend: int = 2
    confidence_floor: float = 1.0

    def __post_init__(self) -> None:
        if self.edge_tol < 0 or self.z_tol < 0 or self.agree_tol < 0:
            raise S2VError("synthesis tolerances must be >= 0")
        if self.edge_dilate < 0 or self.hole_blend < 0:
            raise S2VError("synthesis edge_dilate and hole_blend must be >= 0")
        if not 0 < self.confidence_floor <= 1:
            raise S2VError(f"synthesis confidence_floor must be in (0, 1], got {self.confidence_floor}")
        if not 0 < self.edge_weight <= 1:
            raise S2VError(f"synthesis edge_weight must be in (0, 1], got {self.edge_weight}")
        if self.hole_fill not in HOLE_FILL_METHODS:
            raise S2VError(
                f"unknown hole-fill method {self.hole_fill!r}; choose one of {', '.join(HOLE_FILL_METHODS)}"
            )


def source_weights(disparity: np.ndarray, confidence: np.ndarray | None, cfg: SynthesisConfig) -> np.ndarray:
    """Per-pixel source weight ``(H, W)`` float32 in ``(0, 1]``.

    ``cfg.edge_weight`` near depth edges (see below), else 1, times
    ``max(confidence, cfg.confidence_floor)`` when a confidence map is given.
    A depth edge is a horizontal or vertical step of ``disparity`` (px) larger than
    ``cfg.edge_tol``; both pixels of the step and those within ``cfg.edge_dilate`` px are marked.
    """
    w = np.ones(disparity.shape, np.float32)
    if confidence is not None and cfg.confidence_floor < 1.0:
        w = np.clip(confidence, cfg.confidence_floor, 1.0).astype(np.float32)
    if cfg.edge_weight >= 1.0:
        return w
    edge = np.zeros(disparity.shape, bool)
    dx = np.abs(np.diff(disparity, axis=1)) > cfg.edge_tol
    dy = np.abs(np.diff(disparity, axis=0)) > cfg.edge_tol
    edge[:, 1:] |= dx
    edge[:, :-1] |= dx
    edge[1:, :] |= dy
    edge[:-1, :] |= dy
    if cfg.edge_dilate > 0:
        k = 2 * cfg.edge_dilate + 1
        edge = cv2.dilate(edge.astype(np.uint8), np.ones((k, k), np.uint8)).astype(bool)
    w[edge] *= cfg.edge_weight
    return w


def evenly_spaced_positions(k: int) -> list[float]:
    """``k >= 2`` evenly spaced view positions from 0 (left) to 1 (right), both included."""
    if int(k) != k or k < 2:
        raise S2VError(f"number of views must be an integer >= 2, got {k}")
    return [i / (k - 1) for i in range(int(k))]


def synthesize_view(
    pair: StereoPair, disp: Disparity, position: float, cfg: SynthesisConfig | None = None
) -> View:
    """Synthesize the view at ``position`` from both views and their dense disparity maps.

    Args:
        pair: the stereo frame, ``(H, W, 3)`` float32 views.
        disp: dense ``left`` (``d = x_L - x_R``) and ``right`` (``d_right(x_R) = x_L - x_R``)
            maps for ``pair``, px at input resolution.
        position: 0 = left view, 1 = right view; in between interpolates, outside extrapolates.
        cfg: synthesizer settings (default :class:`SynthesisConfig`).

    Returns:
        :class:`~stereo2view.types.View` with a ``(H, W, 3)`` float32 image and the ``(H, W)``
        mask of pixels that neither view saw (filled from the background). Positions 0 and 1
        return copies of the source views.
    """
    return synthesize_views(pair, disp, [position], cfg)[0]


@dataclass(frozen=True)
class _FrameSources:
    """Per-frame, position-independent warp preparation of both views."""

    left: PreparedWarp
    right: PreparedWarp


def _prepare(pair: StereoPair, disp: Disparity, cfg: SynthesisConfig) -> _FrameSources:
    left = prepare_warp(pair.left, disp.left, source_weights(disp.left, disp.confidence, cfg), cfg.edge_tol)
    right = prepare_warp(
        pair.right, disp.right, source_weights(disp.right, disp.confidence_right, cfg), cfg.edge_tol
    )
    return _FrameSources(left, right)


def _render(pair: StereoPair, src: _FrameSources | None, position: float, cfg: SynthesisConfig) -> View:
    if position in (0.0, 1.0):
        image = pair.left if position == 0.0 else pair.right
        return View(image=image.copy(), holes=np.zeros(image.shape[:2], bool), position=position)
    assert src is not None
    wl = warp_prepared(src.left, position, cfg.z_tol)
    wr = warp_prepared(src.right, position - 1.0, cfg.z_tol)
    image, holes, depth = blend_warps(wl, wr, position, cfg.agree_tol)
    image = fill_holes(image, holes, depth, cfg.hole_fill, cfg.hole_blend)
    logger.debug("view %.3f: %.2f%% holes filled", position, 100.0 * holes.mean())
    return View(image=image, holes=holes, position=position)


def synthesize_views(
    pair: StereoPair, disp: Disparity, positions: Sequence[float], cfg: SynthesisConfig | None = None
) -> list[View]:
    """:func:`synthesize_view` for each of ``positions``, in order.

    The position-independent work (edge weights, surface connectivity of both views) is done once
    for the frame, so each further view costs only its two warps, the blend and the hole filling.
    """
    cfg = cfg or SynthesisConfig()
    positions = [float(p) for p in positions]
    for p in positions:
        if not np.isfinite(p):
            raise S2VError(f"view position must be finite, got {p}")
    if disp.shape != (pair.height, pair.width):
        raise S2VError(
            f"disparity is {disp.shape[1]}x{disp.shape[0]} but the frame is {pair.width}x{pair.height}"
        )
    src = _prepare(pair, disp, cfg) if any(p not in (0.0, 1.0) for p in positions) else None
    return [_render(pair, src, p, cfg) for p in positions]

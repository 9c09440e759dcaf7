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

#: Synthesis implementations (see :attr:`SynthesisConfig.engine`).
ENGINES = ("compiled", "numpy")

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
      view dominates where it sees the same surface with a better weight.
    * ``z_tol``: soft z-buffer tolerance, px of disparity.
    * ``agree_tol``: warped disparities of the two views within this are mixed, else nearer wins.
      ``agree_tol`` 2 and ``edge_weight`` 0.2 (from 1 and 0.05; fourteenth session): the two
      views' samples of a surface are averaged more often, which evens out the maps' sub-pixel
      noise. On the dev scenes (Middlebury 2006, views at -0.25, 0.25, 0.5, 0.75, 1.25) every
      position gained with every source: GT +0.01..+0.20 dB, sgbm +0.01..+0.12, learned
      +0.07..+0.19 (view3: sgbm 35.62 -> 35.68, learned 35.77 -> 35.88); the gain is flat over
      2-4 px and 0.1-0.3, so neither value is a fine tuning.
    * ``hole_fill``: ``"background"`` or ``"inpaint"`` (see :func:`.holes.fill_holes`).
    * ``hole_blend``: vertical smoothing half-size of background-filled holes (4: on the dev
      scenes +0.03 dB at -0.25 / 1.25 against 2, the middle view unchanged to 0.001 dB).
    * ``confidence_floor``: the disparity confidence scales the source weight, floored at this
      value (1 = ignore the confidence), so where both views see a surface the better-estimated
      one dominates. Off by default: neutral on the dev set (GT and sgbm disparities).
    * ``extrap_trim``: for views outside ``[0, 1]``, this many px of background beside each
      disocclusion (mixed foreground/background colour at the depth edge: the light outline) are
      dropped before the hole is filled, so the fill does not copy the mixed colour across the
      hole. 1 px with ``hole_blend`` 4, on the dev scenes at -0.25 / 1.25: +0.19 / +0.29 dB with
      GT disparities, +0.04 / -0.05 dB with sgbm; 2 px loses (docs/gallery.md). The numpy
      reference engine does not trim.
    * ``engine``: ``"compiled"`` (numba scanline kernels, :mod:`.kernels`) or ``"numpy"`` (the
      reference implementation in :mod:`.warp`, :mod:`.blend`, :mod:`.holes`).
    """

    edge_tol: float = 1.0
    edge_dilate: int = 1
    edge_weight: float = 0.2
    z_tol: float = 0.5
    agree_tol: float = 2.0
    hole_fill: str = "background"
    hole_blend: int = 4
    confidence_floor: float = 1.0
    extrap_trim: int = 1
    engine: str = "compiled"

    def __post_init__(self) -> None:
        if self.edge_tol < 0 or self.z_tol < 0 or self.agree_tol < 0:
            raise S2VError("synthesis tolerances must be >= 0")
        if self.engine not in ENGINES:
            raise S2VError(f"unknown synthesis engine {self.engine!r}; choose one of {', '.join(ENGINES)}")
        if self.extrap_trim < 0:
            raise S2VError(f"synthesis extrap_trim must be >= 0, got {self.extrap_trim}")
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
    """Per-frame, position-independent preparation of both views (shared by every view)."""

    left: PreparedWarp | None = None
    right: PreparedWarp | None = None
    arrays: tuple[np.ndarray, ...] = ()  # compiled engine: (left, dl, wl, right, dr, wr), contiguous


def _c32(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float32)


def _prepare(pair: StereoPair, disp: Disparity, cfg: SynthesisConfig) -> _FrameSources:
    wl = source_weights(disp.left, disp.confidence, cfg)
    wr = source_weights(disp.right, disp.confidence_right, cfg)
    if cfg.engine == "compiled":
        arrays = (pair.left, disp.left, wl, pair.right, disp.right, wr)
        return _FrameSources(arrays=tuple(_c32(a) for a in arrays))
    left = prepare_warp(pair.left, disp.left, wl, cfg.edge_tol)
    right = prepare_warp(pair.right, disp.right, wr, cfg.edge_tol)
    return _FrameSources(left, right)


def _render_compiled(
    src: _FrameSources, positions: list[float], cfg: SynthesisConfig
) -> list[tuple[np.ndarray, np.ndarray]]:
    """All ``positions`` in one kernel call: ``(image, holes)`` per view (``"inpaint"`` holes
    refilled here). The images are views into one ``(V, H, W, 3)`` array."""
    from .kernels import render_views_kernel

    left = src.arrays[0]
    h, w = left.shape[:2]
    nv = len(positions)
    images = np.empty((nv, h, w, 3), np.float32)
    state = np.empty((nv, h, w), np.uint8)
    inpaint = cfg.hole_fill == "inpaint"
    depth = np.empty((nv, h, w) if inpaint else (0, 0, 0), np.float32)
    trims = np.array([cfg.extrap_trim if not 0.0 <= p <= 1.0 else 0 for p in positions], np.int32)
    render_views_kernel(  # type: ignore[call-arg]
        *src.arrays,
        np.asarray(positions, np.float32),
        trims,
        np.float32(cfg.edge_tol),
        np.float32(cfg.z_tol),
        np.float32(cfg.agree_tol),
        int(cfg.hole_blend),
        images,
        state,
        depth,
    )
    out = []
    for v in range(nv):
        image, holes = images[v], state[v] == 1
        empty = holes.all(axis=1)
        if empty.any():  # rows no source saw: the nearest row that has pixels (as fill_holes does)
            good = np.flatnonzero(~empty)
            if good.size == 0:
                logger.warning("view has no visible pixel; filling with black")
                image[:] = 0.0
            else:
                rows = np.flatnonzero(empty)
                pick = good[np.abs(good[None, :] - rows[:, None]).argmin(axis=1)]
                image[rows] = image[pick]
        if inpaint and holes.any():
            image = fill_holes(image, state[v] > 0, depth[v], "inpaint", cfg.hole_blend)
        out.append((image, holes))
    return out


def _copy_view(pair: StereoPair, position: float) -> View:
    image = pair.left if position == 0.0 else pair.right
    return View(image=image.copy(), holes=np.zeros(image.shape[:2], bool), position=position)


def _render_numpy(src: _FrameSources, position: float, cfg: SynthesisConfig) -> View:
    assert src.left is not None and src.right is not None
    wl = warp_prepared(src.left, position, cfg.z_tol)
    wr = warp_prepared(src.right, position - 1.0, cfg.z_tol)
    image, holes, depth = blend_warps(wl, wr, position, cfg.agree_tol)
    image = fill_holes(image, holes, depth, cfg.hole_fill, cfg.hole_blend)
    return View(image=image, holes=holes, position=position)


def synthesize_views(
    pair: StereoPair, disp: Disparity, positions: Sequence[float], cfg: SynthesisConfig | None = None
) -> list[View]:
    """:func:`synthesize_view` for each of ``positions``, in order.

    The position-independent work (edge weights, surface connectivity of both views) is done once
    for the frame, so each further view costs only its two warps, the blend and the hole filling;
    the compiled engine renders all views of the frame in one parallel pass over the rows.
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
    novel = [p for p in positions if p not in (0.0, 1.0)]
    rendered: dict[float, View] = {}
    if novel:
        src = _prepare(pair, disp, cfg)
        if cfg.engine == "compiled":
            uniq = list(dict.fromkeys(novel))
            for p, (image, holes) in zip(uniq, _render_compiled(src, uniq, cfg), strict=True):
                rendered[p] = View(image=image, holes=holes, position=p)
        else:
            for p in dict.fromkeys(novel):
                rendered[p] = _render_numpy(src, p, cfg)
        for p, v in rendered.items():
            logger.debug("view %.3f: %.2f%% holes filled", p, 100.0 * v.holes.mean())
    out, seen = [], set()
    for p in positions:
        if p in (0.0, 1.0):
            out.append(_copy_view(pair, p))
        elif p in seen:  # a repeated position gets its own copy
            v = rendered[p]
            out.append(View(image=v.image.copy(), holes=v.holes.copy(), position=p))
        else:
            seen.add(p)
            out.append(rendered[p])
    return out

"""Temporal filtering of per-frame disparities: static content stops flickering.

:class:`TemporalFilter` keeps, for the left and the right map, a filtered disparity ``D`` and an
accumulated history weight ``Hw`` per pixel. For each new estimate ``d`` with confidence ``c``::

    s     = exp(-(dI / change)^2 / 2)         # dI: blurred colour change since the last frame
                                              # (max over RGB), dilated 5x5 so moving edges are
                                              # not smoothed (optionally also a disparity jump)
    H     = s * Hw_prev                       # history forgotten where the image changed
    D     = (H * D_prev + c' * d) / (H + c')  # c' = max(c, 0.05): both frames' confidence count
    Hw    = min(H + c', memory)

so a static, confidently estimated pixel is an exponential moving average with new-frame weight
``1 / (1 + memory)``, while pixels whose image changed take the new estimate at once. A frame
whose mean change exceeds ``cut`` (a shot cut, a flash) drops the whole history.

Camera motion (``flow``, on by default): the history is motion-compensated with dense optical flow
(OpenCV DIS, preset FAST, computed on the left view at most ``_FLOW_MAX_WIDTH`` px wide) from the
new frame to the previous one; the right map uses the same flow. Per pixel, the compensated
history is used only where it matches the new image better than the uncompensated one by the
factor ``flow_select`` (7x7 mean of the colour residual), so static content keeps its history
unresampled and flow noise cannot blur it; the change test above then gates what remains, so a
misregistered moving edge forgets its history instead of smearing. On the generated clips
(``benchmarks/temporal_stability.py``, sgbm) a 1.5 px/frame pan flickers 0.36x the unfiltered
estimate (0.70x without flow) for +0.27 pp bad-2, and a static camera as without flow.

Convention: ``d = x_L - x_R`` px (both maps, see :class:`stereo2view.types.Disparity`); the
confidence and valid masks are passed through unchanged (they describe the new frame's estimate).
The filter is causal and restarts cleanly with :meth:`TemporalFilter.reset` (the pipeline resets
it at shot cuts and at every output segment boundary, so resumed runs are bit-identical).
"""

from __future__ import annotations

import logging
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from typing import Any

import cv2
import numpy as np

from .config import TemporalConfig
from .types import Disparity, StereoPair

log = logging.getLogger(__name__)

__all__ = [
    "TemporalFilter",
    "flow_to_previous",
    "intensity_change",
    "local_residual",
    "mean_grey",
    "new_flow_estimator",
]

_CONF_FLOOR = np.float32(0.05)
_DILATE = np.ones((5, 5), np.uint8)
_FLOW_MAX_WIDTH = 960  # px: wider frames get their flow from a downscaled copy (1080p: 15 ms, not 80)


def _grey(img: np.ndarray, blur: float) -> np.ndarray:
    """``(H, W, 3)`` float32 RGB Gaussian-blurred with sigma ``blur`` px (colour is kept: a grey
    difference misses colour edges of equal brightness)."""
    return cv2.GaussianBlur(img, (0, 0), blur) if blur > 0 else img


def _absdiff_max(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``(H, W)`` largest channel of ``|a - b|`` for ``(H, W, 3)`` float32 images (an element-wise
    maximum of the channel views: 5x faster at 1080p than ``cv2.split`` and ``cv2.max``, and
    numpy's ``max(axis=2)`` is slower still); ``|a - b|`` itself for ``(H, W)`` grey images."""
    d = cv2.absdiff(a, b)
    return d if d.ndim == 2 else np.maximum(np.maximum(d[..., 0], d[..., 1]), d[..., 2])


def _change(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``(H, W)`` max over channels of |a - b|, dilated 5x5."""
    return cv2.dilate(_absdiff_max(a, b), _DILATE)


def local_residual(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``(H, W)`` local (7x7 box) mean of the per-pixel largest channel change ``|a - b|``
    (``(H, W, 3)`` or ``(H, W)`` images)."""
    return cv2.blur(_absdiff_max(a, b), (7, 7))


def mean_grey(img: np.ndarray) -> np.ndarray:
    """``(H, W)`` float32 mean of the three channels."""
    return cv2.transform(img, np.full((1, 3), 1.0 / 3.0, np.float32))


def intensity_change(prev: np.ndarray, cur: np.ndarray, blur: float = 1.0) -> np.ndarray:
    """``(H, W)`` largest per-channel change of two blurred ``(H, W, 3)`` (or grey ``(H, W)``)
    images, dilated 5x5; ``blur = 0``: as they are."""
    return _change(_grey(cur, blur), _grey(prev, blur))


def new_flow_estimator() -> Any:
    """The dense optical flow :func:`flow_to_previous` uses (OpenCV DIS, preset FAST)."""
    return cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_FAST)  # type: ignore[attr-defined]


def flow_to_previous(dis: Any, cur: np.ndarray, prev: np.ndarray) -> np.ndarray:
    """``(H, W, 2)`` float32 map for ``cv2.remap``: each pixel of ``cur`` -> its position in
    ``prev`` (both ``(H, W)`` float32 grey in [0, 1]); ``dis`` from :func:`new_flow_estimator`.
    Frames wider than ``_FLOW_MAX_WIDTH`` get their flow from a downscaled copy."""
    if cur.shape != prev.shape:
        raise ValueError(f"frames {cur.shape} and {prev.shape} differ")
    h, w = cur.shape
    k = max(1, int(np.ceil(w / _FLOW_MAX_WIDTH)))  # flow on a k-times smaller copy (cost)
    small = (w // k, h // k)
    a, b = (
        np.clip((cv2.resize(g, small, interpolation=cv2.INTER_AREA) if k > 1 else g) * 255, 0, 255).astype(
            np.uint8
        )
        for g in (cur, prev)
    )
    f = dis.calc(a, b, None)  # (h/k, w/k, 2): cur(x) ~ prev(x + f)
    if k > 1:
        f = cv2.resize(f, (w, h), interpolation=cv2.INTER_LINEAR) * np.float32(w / small[0])
    xx, yy = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    return np.dstack([xx + f[..., 0], yy + f[..., 1]])


class _Side:
    """State of one map (left or right): blurred grey image, filtered disparity, history weight."""

    def __init__(self) -> None:
        self.grey: np.ndarray | None = None
        self.d: np.ndarray | None = None
        self.w: np.ndarray | None = None

    def step(
        self,
        grey: np.ndarray,
        d: np.ndarray,
        conf: np.ndarray,
        cfg: TemporalConfig,
        cut: bool,
        flow: np.ndarray | None,
        warped_grey: np.ndarray | None = None,
    ) -> np.ndarray:
        """The filtered map of this frame (module docstring); ``warped_grey``: the previous
        ``grey`` already remapped by ``flow``, when the caller has it."""
        c = np.maximum(conf, _CONF_FLOOR)
        if cut or self.grey is None or self.grey.shape != grey.shape:
            self.grey, self.d, self.w = grey, d.copy(), np.minimum(c, cfg.memory)
            return d
        g_prev, d_prev, w_prev = self.grey, self.d, self.w
        assert d_prev is not None and w_prev is not None  # set together with self.grey
        if flow is not None:  # history warped onto the new frame's pixels
            g_f = (
                warped_grey
                if warped_grey is not None
                else cv2.remap(g_prev, flow, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            )
            d_f = cv2.remap(d_prev, flow, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            w_f = cv2.remap(
                w_prev, flow, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0
            )
            if cfg.flow_select:
                # Per pixel, the history that matches the new image better: motion-compensated or
                # as it was (static content keeps its unresampled history; flow noise cannot blur it).
                r0 = local_residual(grey, g_prev)
                rf = local_residual(grey, g_f)
                keep = (rf * np.float32(cfg.flow_select) >= r0).view(np.uint8)
                # The warped arrays are this frame's own: the history as it was goes into them
                # where it matches better (the previous state is never written).
                for src, dst in ((g_prev, g_f), (d_prev, d_f), (w_prev, w_f)):
                    cv2.copyTo(src, keep, dst)
                g_prev, d_prev, w_prev = g_f, d_f, w_f
            else:
                g_prev, d_prev, w_prev = g_f, d_f, w_f
        change = _change(grey, g_prev)
        z = np.square(change * np.float32(1.0 / cfg.change))
        if cfg.jump > 0:  # a disparity step the image did not show (low contrast edge): trust it
            jump = cv2.medianBlur(np.ascontiguousarray(d - d_prev, np.float32), 5)  # isolated outliers pass
            z += np.square(jump * np.float32(1.0 / cfg.jump))
        s = np.exp(np.float32(-0.5) * z)
        h = s * w_prev
        out = ((h * d_prev + c * d) / (h + c)).astype(np.float32)
        self.grey, self.d, self.w = grey, out, np.minimum(h + c, np.float32(cfg.memory))
        return out


class TemporalFilter:
    """Causal, confidence-weighted temporal filter of :class:`Disparity` values (module docstring).

    Call it once per frame in order: ``disp = filt(pair, disp)``. :meth:`reset` starts afresh.
    ``cuts``: how many frames were detected as cuts (history dropped).
    """

    def __init__(self, cfg: TemporalConfig | None = None) -> None:
        self.cfg = cfg or TemporalConfig(mode="on")
        self._left, self._right = _Side(), _Side()
        self._prev_left: np.ndarray | None = None
        self._dis: Any = None  # cv2 DIS optical flow, created on first use
        self.cuts = 0

    def reset(self) -> None:
        """Forget the history (the next frame is passed through unchanged)."""
        self._left, self._right = _Side(), _Side()
        self._prev_left = None

    def _flow(self, cur: np.ndarray) -> np.ndarray | None:
        """``(H, W, 2)`` float32 map: new-frame pixel -> its position in the previous frame."""
        if not self.cfg.flow or self._prev_left is None or self._prev_left.shape != cur.shape:
            return None
        if self._dis is None:
            self._dis = new_flow_estimator()
        return flow_to_previous(self._dis, cur, self._prev_left)

    def __call__(self, pair: StereoPair, disp: Disparity) -> Disparity:
        if disp.shape != (pair.height, pair.width):
            raise ValueError(f"disparity {disp.shape} does not match the pair {pair.height}x{pair.width}")
        cfg = self.cfg
        gl, gr = _grey(pair.left, cfg.blur), _grey(pair.right, cfg.blur)
        cur_grey = mean_grey(pair.left)
        flow = self._flow(cur_grey)
        cut = False
        warped = None
        if self._left.grey is not None and self._left.grey.shape == gl.shape:
            prev = self._left.grey
            if flow is not None:
                prev = cv2.remap(prev, flow, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
                warped = prev
            mean_change = cv2.norm(gl, prev, cv2.NORM_L1) / gl.size
            cut = mean_change > cfg.cut
            if cut:
                self.cuts += 1
                log.debug(
                    "frame %d: cut (mean change %.3f), temporal history dropped", pair.index, mean_change
                )
        # The two maps side by side (OpenCV and numpy release the GIL on arrays this large). The
        # right map's flow is taken as the left one's (same motion, shifted by the disparity).
        with ThreadPoolExecutor(2) as pool:
            job = pool.submit(self._right.step, gr, disp.right, disp.confidence_right, cfg, cut, flow)
            left = self._left.step(gl, disp.left, disp.confidence, cfg, cut, flow, warped)
            right = job.result()
        self._prev_left = cur_grey
        return replace(disp, left=left, right=right)

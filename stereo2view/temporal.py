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
(OpenCV DIS, preset FAST, computed on the left view's blurred channel mean at most
``_FLOW_MAX_WIDTH`` px wide) from the new frame to the previous one; the right map uses the same
flow. :class:`MotionTracker` computes it once a frame (:class:`Motion`), and the pipeline hands
that to the filter, its warm-up copies and the learned backends' prior chain alike. Per pixel, the compensated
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

import functools
import logging
from dataclasses import dataclass, replace
from typing import Any

import cv2
import numpy as np

from .config import TemporalConfig
from .threads import in_parallel
from .types import Disparity, StereoPair

log = logging.getLogger(__name__)

__all__ = [
    "Motion",
    "MotionTracker",
    "TemporalFilter",
    "blurred_grey",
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


def blurred_grey(img: np.ndarray) -> np.ndarray:
    """``(H, W)`` float32 channel mean of an ``(H, W, 3)`` image, blurred with sigma 1 px: what
    the dense flow and the prior chain's change test read (grain matters less to them)."""
    return cv2.GaussianBlur(mean_grey(np.ascontiguousarray(img, np.float32)), (0, 0), 1.0)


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
        f = cv2.resize(f, (w, h), interpolation=cv2.INTER_LINEAR)
        f *= np.float32(w / small[0])
    else:
        f = np.asarray(f, np.float32)  # a new array each call
    f += _pixel_grid(h, w)
    return f


@functools.lru_cache(maxsize=2)
def _pixel_grid(h: int, w: int) -> np.ndarray:
    """``(H, W, 2)`` float32 ``(x, y)`` of every pixel (read only: shared by the flows)."""
    xx, yy = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    grid = np.dstack([xx, yy])
    grid.flags.writeable = False
    return grid


@dataclass(frozen=True)
class Motion:
    """The dense flow of frame number ``seq`` of a :class:`MotionTracker` to the frame it saw
    before (``previous``; ``None``: none, or another size): ``flow`` ``(H, W, 2)`` float32, a
    :func:`flow_to_previous` map, ``None`` with ``previous``, or when the tracker's flow is off.
    ``grey``: the frame's left :func:`blurred_grey` (the flow's input; ``None`` where not known)."""

    seq: int
    previous: int | None
    flow: np.ndarray | None
    grey: np.ndarray | None = None


class MotionTracker:
    """One dense flow per frame for every consumer (the temporal filter, its warm-up copies and
    :class:`~stereo2view.temporal_prior.PriorChain`): ``motion = tracker.step(pair)`` once per
    frame, in order, then hand ``motion`` to each. ``flow=False``: no flow (``Motion.flow`` None).
    The flow is that of the left view's :func:`blurred_grey`, new frame -> previous one."""

    def __init__(self, flow: bool = True) -> None:
        self.flow = flow
        self._dis: Any = None
        self._prev: np.ndarray | None = None
        self._seq = -1

    def step(self, pair: StereoPair) -> Motion:
        grey = blurred_grey(pair.left)
        prev, self._prev = self._prev, grey
        self._seq += 1
        if prev is None or prev.shape != grey.shape:
            return Motion(self._seq, None, None, grey)
        flow = None
        if self.flow:
            if self._dis is None:
                self._dis = new_flow_estimator()
            flow = flow_to_previous(self._dis, grey, prev)
        return Motion(self._seq, self._seq - 1, flow, grey)


_State = tuple[np.ndarray, np.ndarray, np.ndarray]  # a map's grey image, filtered map, history weight


def _step(
    state: _State,
    image: np.ndarray,
    d: np.ndarray,
    conf: np.ndarray,
    cfg: TemporalConfig,
    flow: np.ndarray | None,
    compiled: bool,
) -> tuple[np.ndarray, _State, float]:
    """One map's filtered estimate (module docstring) from its view ``image``, its new state, and
    the L1 norm of the new blurred image against the (motion-compensated) previous one, which the
    cut test reads.
    ``compiled``: the last step, the blend, by :func:`.temporal_kernel.blend` (one pass; numpy's
    dozen passes are the reference), except with the disparity-jump test."""
    g_prev, d_prev, w_prev = state
    grey = _grey(image, cfg.blur)
    if flow is not None:  # history warped onto the new frame's pixels
        g_f = cv2.remap(g_prev, flow, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        d_f = cv2.remap(d_prev, flow, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        w_f = cv2.remap(w_prev, flow, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        l1 = cv2.norm(grey, g_f, cv2.NORM_L1)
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
        l1 = cv2.norm(grey, g_prev, cv2.NORM_L1)
    change = _change(grey, g_prev)
    if compiled and cfg.jump == 0:
        from .temporal_kernel import blend

        h, w = d.shape
        d, conf = (np.ascontiguousarray(a, np.float32) for a in (d, conf))
        out, w_new = np.empty((h, w), np.float32), np.empty((h, w), np.float32)
        blend(change, d, conf, d_prev, w_prev, 1.0 / cfg.change, _CONF_FLOOR, cfg.memory, 0, h, out, w_new)
        return out, (grey, out, w_new), float(l1)
    c = np.maximum(conf, _CONF_FLOOR)
    z = np.square(change * np.float32(1.0 / cfg.change))
    if cfg.jump > 0:  # a disparity step the image did not show (low contrast edge): trust it
        jump = cv2.medianBlur(np.ascontiguousarray(d - d_prev, np.float32), 5)  # isolated outliers pass
        z += np.square(jump * np.float32(1.0 / cfg.jump))
    s = np.exp(np.float32(-0.5) * z)
    h = s * w_prev
    out = ((h * d_prev + c * d) / (h + c)).astype(np.float32)
    return out, (grey, out, np.minimum(h + c, np.float32(cfg.memory))), float(l1)


class TemporalFilter:
    """Causal, confidence-weighted temporal filter of :class:`Disparity` values (module docstring).

    Call it once per frame in order: ``disp = filt(pair, disp)``. :meth:`reset` starts afresh.
    ``cuts``: how many frames were detected as cuts (history dropped). ``engine``: ``"auto"``
    (the blend compiled, :mod:`.temporal_kernel`) or ``"numpy"`` (the reference).
    """

    def __init__(self, cfg: TemporalConfig | None = None, engine: str = "auto") -> None:
        if engine not in ("auto", "numpy"):
            raise ValueError(f"engine must be 'auto' or 'numpy', got {engine!r}")
        self.cfg = cfg or TemporalConfig(mode="on")
        self.engine = engine
        self._tracker = MotionTracker(self.cfg.flow)  # used when the caller hands no motion
        self.cuts = 0
        self.reset()

    def reset(self) -> None:
        """Forget the history (the next frame is passed through unchanged)."""
        self._states: tuple[_State, _State] | None = None  # the left map's, the right map's
        self._seq: int | None = None  # the motion number of the last frame (its history's frame)

    def __call__(self, pair: StereoPair, disp: Disparity, motion: Motion | None = None) -> Disparity:
        """The filtered ``disp`` of ``pair``. ``motion``: this frame's from a
        :class:`MotionTracker` that sees every frame (the pipeline's: one flow per frame for all
        its consumers); ``None``: the filter tracks the frames it is given itself. A motion whose
        previous frame is not this filter's last one is used without its flow."""
        if disp.shape != (pair.height, pair.width):
            raise ValueError(f"disparity {disp.shape} does not match the pair {pair.height}x{pair.width}")
        if motion is None:
            motion = self._tracker.step(pair)
        cfg = self.cfg
        states = self._states
        history = states is not None and states[0][0].shape == pair.left.shape
        consecutive = self._seq is not None and motion.previous == self._seq
        self._seq = motion.seq
        if history and self.cfg.flow and not consecutive:
            log.debug(
                "frame %d: no flow to the filter's last frame; history not motion-compensated", pair.index
            )
        flow = motion.flow if consecutive and self.cfg.flow else None
        if not history:  # this frame starts the history
            self._states = (
                _start(_grey(pair.left, cfg.blur), disp.left, disp.confidence, cfg),
                _start(_grey(pair.right, cfg.blur), disp.right, disp.confidence_right, cfg),
            )
            return disp
        assert states is not None
        compiled = self.engine == "auto"
        # The two maps side by side (OpenCV, numpy and the kernels release the GIL); the right
        # map's flow is taken as the left one's (same motion, shifted by the disparity). The cut
        # test reads the left view's change, known after both ran.
        (left, left_state, l1), (right, right_state, _) = in_parallel(
            lambda: _step(states[0], pair.left, disp.left, disp.confidence, cfg, flow, compiled),
            lambda: _step(states[1], pair.right, disp.right, disp.confidence_right, cfg, flow, compiled),
        )
        mean_change = l1 / pair.left.size
        if mean_change > cfg.cut:  # a cut: this frame starts the history (its greys made above)
            self.cuts += 1
            log.debug("frame %d: cut (mean change %.3f), temporal history dropped", pair.index, mean_change)
            self._states = (
                _start(left_state[0], disp.left, disp.confidence, cfg),
                _start(right_state[0], disp.right, disp.confidence_right, cfg),
            )
            return disp
        self._states = (left_state, right_state)
        return replace(disp, left=left, right=right)


def _start(grey: np.ndarray, d: np.ndarray, conf: np.ndarray, cfg: TemporalConfig) -> _State:
    """A map's state from its first frame: the estimate as it is, weighted by its confidence."""
    return grey, d.copy(), np.minimum(np.maximum(conf, _CONF_FLOOR), np.float32(cfg.memory))

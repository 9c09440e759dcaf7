"""The previous frame's disparities as a candidate for the next: learned maps that stay put.

A learned network regresses a new continuous value at every pixel of every frame, so sensor
grain and moving objects nearby change its output at static scene points (twice sgbm's
frame-to-frame change, whose integer-cost matching keeps most values). :class:`PriorChain`
carries the maps a backend hands on for the previous frame (the learned ones: after their
propagation, before the occlusion fill and the median, so that those run once on each frame's
maps; carried final maps were median-filtered again and again where held, which flattened
slanted surfaces into cells over a few dozen frames) onto the new frame's pixels:
motion-compensated with the
temporal filter's dense flow (:func:`stereo2view.temporal.flow_to_previous`, left view's flow
for both maps), unresampled where the unmoved previous image matches better (static content),
and NaN where the image changed by more than ``change`` (grey, blurred, dilated 5x5), so a
moving or newly visible surface gets no prior. The backend then keeps the prior's value unless
its new value matches the other view clearly better
(:func:`stereo2view.disparity.propagation.propagate_views` ``prior``): a hysteresis on the
photometric evidence, not a blend, so a real change of depth passes at once where the image
shows it.

Convention: maps ``d = x_L - x_R`` px at input resolution; ``left`` left-referenced, ``right``
right-referenced, both on the new frame's pixels.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from .temporal import (
    Motion,
    blurred_grey,
    flow_to_previous,
    intensity_change,
    local_residual,
    new_flow_estimator,
)
from .threads import in_parallel
from .types import StereoPair

log = logging.getLogger(__name__)

__all__ = ["PRIOR_CHANGE", "PriorChain", "TemporalPrior"]

# Grey change (blurred, dilated 5x5, [0, 1] units) above which a pixel gets no prior: twice the
# temporal filter's ``change``, as the hysteresis itself still tests the match (grain of 0.015
# stays well under it).
PRIOR_CHANGE = 0.06
_SELECT = 1.5  # the unmoved previous image is kept where its residual < 1.5x the moved one's


@dataclass(frozen=True)
class TemporalPrior:
    """The previous frame's maps on this frame's pixels: ``left`` (left-referenced) and ``right``
    (right-referenced) ``(H, W)`` float32 px, ``d = x_L - x_R``, NaN where there is none."""

    left: np.ndarray
    right: np.ndarray

    def __post_init__(self) -> None:
        if self.left.ndim != 2 or self.left.shape != self.right.shape:
            raise ValueError(f"prior maps must be (H, W) alike, got {self.left.shape}, {self.right.shape}")

    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.left.shape[0]), int(self.left.shape[1]))

    @property
    def maps(self) -> tuple[np.ndarray, np.ndarray]:
        """``(left, right)`` as they are (``dataclasses.astuple`` would deep-copy them)."""
        return self.left, self.right

    def rows(self, y0: int, y1: int) -> TemporalPrior:
        """The rows ``[y0, y1)`` (a strip of the frame)."""
        return TemporalPrior(self.left[y0:y1], self.right[y0:y1])


class PriorChain:
    """Feed it every frame in order: ``prior = chain.prior(pair)`` (``None`` for the first frame
    or after :meth:`reset`), ``disp, carry = backend.estimate_with_carry(pair, drange, prior)``,
    then ``chain.update(pair, carry)`` (with the frame's ``motion`` in both where a
    :class:`~stereo2view.temporal.MotionTracker` makes it). Holds the
    previous frame's two grey views and two maps (32 MB at 1080p) until :meth:`prior` hands
    them on: a second ``prior()`` before the next ``update()`` gets ``None``. ``flow=False``: no motion
    compensation (the maps stay where they were; the change test drops what moved)."""

    def __init__(self, change: float = PRIOR_CHANGE, flow: bool = True) -> None:
        if change <= 0:
            raise ValueError(f"change must be > 0, got {change}")
        self.change, self.flow = change, flow
        self._dis: Any = None
        self.reset()

    def reset(self) -> None:
        """Forget the previous frame (the next one gets no prior)."""
        self._prev: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
        self._seq: int | None = None  # the motion number update() got with the previous frame
        self._greys: tuple[StereoPair, np.ndarray, np.ndarray] | None = None  # the last prior()'s

    def _greys_of(self, pair: StereoPair, motion: Motion | None) -> tuple[np.ndarray, np.ndarray]:
        """Both :func:`~stereo2view.temporal.blurred_grey` views of ``pair`` (made once for its
        prior() and update(); the left one is ``motion``'s where it has it)."""
        if self._greys is None or self._greys[0] is not pair:
            known = motion.grey if motion is not None else None
            left = (
                known if known is not None and known.shape == pair.left.shape[:2] else blurred_grey(pair.left)
            )
            self._greys = (pair, left, blurred_grey(pair.right))
        return self._greys[1], self._greys[2]

    def update(self, pair: StereoPair, carry: TemporalPrior, motion: Motion | None = None) -> None:
        """Keep ``pair``'s grey views and the maps the backend hands on for it (``carry``, on
        ``pair``'s pixels: :meth:`LearnedBackend.estimate_with_carry
        <stereo2view.disparity.learned.LearnedBackend.estimate_with_carry>`); ``motion``: the
        pair's, when the next :meth:`prior` gets the next frame's from the same tracker."""
        if carry.shape != (pair.height, pair.width):
            raise ValueError(f"maps {carry.shape} do not match the pair {pair.height}x{pair.width}")
        self._prev = (*self._greys_of(pair, motion), carry.left, carry.right)
        self._seq = None if motion is None else motion.seq
        self._greys = None

    def prior(self, pair: StereoPair, motion: Motion | None = None) -> TemporalPrior | None:
        """The previous maps carried onto ``pair``'s pixels, or ``None`` (no previous frame, or
        one of another size). ``motion``: the pair's from a
        :class:`~stereo2view.temporal.MotionTracker` (the pipeline's, whose flow the temporal
        filter uses too), used where its previous frame is the one :meth:`update` got with its
        motion; ``None``: the chain's own flow of its blurred left greys."""
        if self._prev is None or self._prev[0].shape != (pair.height, pair.width):
            return None
        g_l0, g_r0, d_l0, d_r0 = self._prev
        g_l, g_r = self._greys_of(pair, motion)
        flow = None
        if self.flow and motion is not None:
            if motion.previous is not None and motion.previous == self._seq:
                flow = motion.flow
            else:
                log.debug(
                    "frame %d: no flow to the chain's last frame; prior not motion-compensated", pair.index
                )
        elif self.flow:
            if self._dis is None:
                self._dis = new_flow_estimator()
            flow = flow_to_previous(self._dis, g_l, g_l0)

        def carried(g0: np.ndarray, g: np.ndarray, d0: np.ndarray) -> np.ndarray:
            if flow is None:
                g_f, d_f = g0, d0.copy()
            else:
                g_f = cv2.remap(g0, flow, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
                d_f = cv2.remap(d0, flow, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
                d_f[outside] = np.nan  # (a NaN border would also blank the last row and column)
                unmoved = (local_residual(g, g_f) * np.float32(_SELECT) >= local_residual(g, g0)).view(
                    np.uint8
                )
                cv2.copyTo(g0, unmoved, g_f)
                cv2.copyTo(d0, unmoved, d_f)
            changed = intensity_change(g_f, g, blur=0.0) > self.change
            d_f[changed] = np.nan
            return d_f

        if flow is not None:  # pixels whose source lies outside the previous frame get no prior
            h, w = g_l.shape
            fx, fy = flow[..., 0], flow[..., 1]
            outside = (fx < -0.5) | (fx > w - 0.5) | (fy < -0.5) | (fy > h - 0.5)

        # The two maps side by side: OpenCV's calls release the GIL, and most of them run on one
        # thread at this size.
        left, right = in_parallel(lambda: carried(g_l0, g_l, d_l0), lambda: carried(g_r0, g_r, d_r0))
        prior = TemporalPrior(left, right)
        self._prev = None  # handed on: not held while the frame is estimated (peak memory)
        return prior

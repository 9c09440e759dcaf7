"""Convergence (horizontal image translation) and the depth budget, as a stereographer sets them.

Convention: disparity ``d = x_L - x_R`` (px, input resolution); a view at position ``p`` sees a
point at ``x_L - p * d``, so two views at ``a < b`` show it with parallax ``(b - a) * d``.

* **Convergence** ``c`` (``--convergence PX|auto``): every view is shifted horizontally by
  ``(p - 0.5) * c`` px, so the pair ``(a, b)`` shows parallax ``(b - a) * (d - c)``: points at
  ``d = c`` land on the screen plane, nearer ones in front, farther ones behind. ``auto``
  (:func:`auto_convergence`): the nearest large object goes to the screen.
* **Maximum parallax** ``N %`` (``--max-parallax N%``): the positions are narrowed about their
  centre by ``s = min(1, N% * W / max(|p1 - c|, |p99 - c|))`` (p1/p99 of the sampled ``d``), which
  scales every on-screen parallax by ``s`` (:func:`budget_positions`).

Pure functions on numbers and arrays; the pipeline samples the disparities and applies them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from .types import View

__all__ = ["auto_convergence", "budget_positions", "shift_view", "view_shift"]

#: ``auto``: a histogram peak counts as a "large object" when it holds this share of the values.
LARGE_OBJECT = 0.10


def auto_convergence(values: np.ndarray, large: float = LARGE_OBJECT) -> float:
    """The zero-parallax disparity (px) that puts the nearest large object at the screen.

    ``values``: sampled disparities ``d`` (px). Histogram in 1 px bins, smoothed over 5 px; the
    peaks (local maxima) whose ±4 px neighbourhood holds at least ``large`` of the values are the
    large objects; the one of largest ``d`` (nearest) is chosen, refined to the mean of its
    neighbourhood and rounded to 0.5 px. No such peak: the median. ``ValueError`` if empty.
    """
    d = np.asarray(values, np.float64).ravel()
    d = d[np.isfinite(d)]
    if d.size == 0:
        raise ValueError("no disparity values to choose a convergence from")
    lo, hi = math.floor(d.min()) - 5, math.ceil(d.max()) + 6
    counts, edges = np.histogram(d, bins=hi - lo, range=(lo, hi))
    smooth = np.convolve(counts, np.ones(5) / 5.0, mode="same")
    mass = np.convolve(counts, np.ones(9), mode="same") / d.size  # share within +-4 px
    peaks = [
        i
        for i in range(1, len(smooth) - 1)
        if smooth[i] >= smooth[i - 1] and smooth[i] > smooth[i + 1] and mass[i] >= large
    ]
    if not peaks:
        return round(float(np.median(d)) * 2) / 2
    i = max(peaks)
    centre = edges[i] + 0.5
    near = d[np.abs(d - centre) <= 4.5]
    return round(float(near.mean()) * 2) / 2


def budget_positions(
    positions: Sequence[float], values: np.ndarray, width: int, convergence: float, max_pct: float
) -> tuple[tuple[float, ...], float]:
    """``(positions, s)``: ``positions`` narrowed about their centre by ``s <= 1`` so that the
    widest pair's on-screen parallax at p1 and p99 of ``values`` (px, after ``convergence``) stays
    within ``max_pct`` % of ``width``. ``s`` is rounded down to 0.01 (at least 0.01)."""
    if not positions:
        return (), 1.0
    d = np.asarray(values, np.float64).ravel()
    d = d[np.isfinite(d)]
    span = max(positions) - min(positions)
    if d.size == 0 or span <= 0:
        return tuple(positions), 1.0
    p1, p99 = np.percentile(d, (1, 99))
    worst = span * max(abs(p1 - convergence), abs(p99 - convergence))
    limit = max_pct / 100.0 * width
    s = 1.0 if worst <= limit else max(0.01, math.floor(limit / worst * 100) / 100)
    mid = (max(positions) + min(positions)) / 2
    return tuple(round(mid + (p - mid) * s, 4) for p in positions), s


def view_shift(position: float, convergence: float) -> float:
    """Horizontal shift (px, + = right) of the view at ``position``: ``(position - 0.5) * c``."""
    return (position - 0.5) * convergence


def shift_view(view: View, shift: float) -> View:
    """``view`` translated ``shift`` px horizontally (sub-pixel, linear); the columns shifted in
    are black and marked as holes."""
    if shift == 0:
        return view
    import cv2

    h, w = view.holes.shape
    m = np.array([[1, 0, shift], [0, 1, 0]], np.float32)  # (2, 3) affine: x_new = x + shift
    img = cv2.warpAffine(view.image, m, (w, h), flags=cv2.INTER_LINEAR, borderValue=(0, 0, 0))
    if img.ndim == 2:
        img = img[:, :, None]
    holes = cv2.warpAffine(view.holes.astype(np.uint8), m, (w, h), flags=cv2.INTER_NEAREST, borderValue=1)
    return View(img, holes.astype(bool), view.position)

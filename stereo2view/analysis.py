"""Depth-budget analysis (``stereo2view analyze``): per-shot disparity distributions, a search
range and comfort positions.

Convention: ``d = x_left - x_right`` in px at input resolution (half-packed inputs: the stored
eye), larger ``d`` nearer whatever its sign; ``d < 0`` is behind the screen (positive parallax),
``d > 0`` in front of it (negative parallax). "% of width" is ``100 * d / eye_width``.

What :func:`analyze` does, streaming the source once (memory does not grow with its length
beyond a few thousand values per sampled frame):

1. **Cuts** on every decoded frame: a signature of the left eye (an HSV histogram and a 32x18
   grey thumbnail) is compared with the previous frame's, ``dist = 0.5 * Bhattacharyya +
   0.5 * min(1, 4 * mean |grey change|)`` in ``[0, 1]``. A frame starts a new shot when ``dist``
   exceeds ``max(cut_min, median + cut_k * 1.4826 * MAD)`` of the last ``window`` distances of
   the shot (an adaptive threshold: busy shots need a larger jump) and the shot has at least
   ``min_shot`` frames.
2. **Sampling**: the first frame of every shot and then every ``every``-th frame (default: one
   per second of video, 24 frames for other inputs, more often for short inputs so that at
   least ``min_samples`` frames are analysed).
3. **Fast estimate** on each sampled frame: sparse ORB matches
   (:func:`~stereo2view.disparity.autorange.match_disparities`) give the frame's span, then a
   coarse dense SGBM (at most ``max_width`` px wide, left-right checked) over that span widened
   by half of it on each side gives the distribution (its valid pixels).
4. **Per shot and overall**: min, max and p1/p5/p50/p95/p99 in px and in % of width; a
   suggested search range (p0.5..p99.5 of the pooled values, plus the autorange margin: 15 % of
   the span + 8 px, rounded outward); and **comfort positions**: the pair of view positions
   ``(0.5 - s/2, 0.5 + s/2)`` that scales every disparity by ``s`` (screen plane unchanged) with
   ``s = min(1, max_behind% * W / |p1| for p1 < 0, max_front% * W / p99 for p99 > 0)`` rounded
   down to 0.01, so the 1st/99th percentiles fall within the budget (default 2 % of the width
   behind the screen, 3 % in front). The overall positions take the smallest ``s`` of the shots.
5. **Vertical misalignment** per shot (QC of the rig or the rectification): the right view's
   row offset fitted to the shot's first :data:`VERTICAL_FRAMES` sampled frames
   (:func:`~stereo2view.disparity.vertical.fit_row_offset`), their median ``dy = offset + roll
   * u + scale * v`` px and its largest ``|dy|`` over the frame (px and % of the height).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field
from threading import Event

import cv2
import numpy as np

from ._text import plural
from .convergence import auto_convergence
from .disparity.autorange import (
    StereoEvidence,
    coarse_dense_disparities,
    match_disparities,
    range_with_margin,
)
from .disparity.vertical import RowOffset, fit_row_offset
from .errors import Cancelled, S2VError
from .types import StereoPair

log = logging.getLogger(__name__)

__all__ = [
    "AnalysisOptions",
    "FrameStats",
    "ShotStats",
    "AnalysisReport",
    "analyze",
    "CutDetector",
    "frame_disparities",
]

STAT_KEYS = ("min", "p1", "p5", "p50", "p95", "p99", "max")


@dataclass(frozen=True)
class AnalysisOptions:
    """Knobs of :func:`analyze` (see the module docstring for the rules)."""

    every: int | None = None  # sample every Nth decoded frame (None: ~1 per second, see above)
    min_samples: int = 8
    max_width: int = 480  # coarse dense estimate at most this wide
    max_behind: float = 2.0  # % of width, d < 0 (positive parallax)
    max_front: float = 3.0  # % of width, d > 0 (negative parallax)
    cut_min: float = 0.3
    cut_k: float = 6.0
    window: int = 24
    min_shot: int = 4
    values_per_frame: int = 4000

    def __post_init__(self) -> None:
        if self.every is not None and self.every < 1:
            raise S2VError(f"--every must be >= 1, got {self.every}")
        if not (self.max_behind > 0 and self.max_front > 0):
            raise S2VError("depth budgets (--max-behind, --max-front) must be > 0 % of the width")
        if self.max_width < 32:
            raise S2VError(f"--max-width must be >= 32, got {self.max_width}")


@dataclass
class FrameStats:
    """One sampled frame: source ``frame`` number, its ``shot``, stats in px, values counted."""

    frame: int
    shot: int
    stats: dict[str, float]
    n: int


@dataclass
class ShotStats:
    """One shot: frames ``start..end`` (source numbers, inclusive), decoded ``frames``, sampled
    ``samples``; ``disparity_px``/``disparity_pct`` (keys :data:`STAT_KEYS`); the suggested range;
    the budget used (``behind_pct``/``front_pct`` at p1/p99), the scale and comfort positions."""

    index: int
    start: int
    end: int
    frames: int
    samples: int
    disparity_px: dict[str, float] = field(default_factory=dict)
    disparity_pct: dict[str, float] = field(default_factory=dict)
    suggested_range: tuple[float, float] | None = None
    behind_pct: float = 0.0
    front_pct: float = 0.0
    scale: float = 1.0
    comfort_positions: tuple[float, float] = (0.0, 1.0)
    convergence: float | None = None  # --convergence auto's choice: the nearest large object
    max_parallax: float = 2.0  # suggested --max-parallax, % of width
    vertical: dict[str, float] | None = None  # the right view's row offset (:func:`_vertical`)


@dataclass
class AnalysisReport:
    """Everything :func:`analyze` found; :meth:`to_dict` is the ``--json`` report."""

    input: str
    eye_width: int
    eye_height: int
    frames_decoded: int
    frames_sampled: int
    every: int
    cuts: list[int]
    shots: list[ShotStats]
    overall: ShotStats
    samples: list[FrameStats]
    options: AnalysisOptions
    histogram: tuple[Sequence[float], Sequence[int]] = ((), ())  # bin edges (px), counts, all samples
    cut_distances: list[tuple[int, float]] = field(default_factory=list)
    stereo: StereoEvidence | None = None  # do the two eyes look like a stereo pair?

    def to_dict(self) -> dict:
        o = self.options
        return {
            "input": self.input,
            "eye_width": self.eye_width,
            "eye_height": self.eye_height,
            "frames_decoded": self.frames_decoded,
            "frames_sampled": self.frames_sampled,
            "sample_every": self.every,
            "cuts": self.cuts,
            "stereo": None
            if self.stereo is None
            else {
                "looks_like_stereo": self.stereo.stereo,
                "row_matches": self.stereo.row_matches,
                "matches": self.stereo.matches,
            },
            "suggested_range": list(self.overall.suggested_range or ()),
            "comfort_positions": list(self.overall.comfort_positions),
            "overall": _shot_dict(self.overall),
            "shots": [_shot_dict(s) for s in self.shots],
            "samples": [asdict(f) for f in self.samples],
            "rule": {
                "convention": "d = x_left - x_right, px at input resolution; d < 0 behind the screen",
                "budget_pct_of_width": {"behind": o.max_behind, "front": o.max_front},
                "positions": "(0.5 - s/2, 0.5 + s/2), s = min(1, behind*W/|p1|, front*W/p99), floor 0.01",
                "suggested_range": "p0.5..p99.5 of the pooled values, +-(15 % of span + 8 px), outward",
                "convergence": "nearest histogram peak holding >= 10 % of the values (--convergence auto)",
                "max_parallax": "the smaller of the behind/front budgets, % of width",
            },
        }


def _shot_dict(s: ShotStats) -> dict:
    d = asdict(s)
    d["suggested_range"] = list(s.suggested_range) if s.suggested_range else None
    d["comfort_positions"] = list(s.comfort_positions)
    return d


# ---------------------------------------------------------------------------------------------
# Cuts


class CutDetector:
    """Causal cut detector over consecutive frames (see the module docstring, step 1)."""

    def __init__(self, cut_min: float = 0.3, cut_k: float = 6.0, window: int = 24, min_shot: int = 4):
        self.cut_min, self.cut_k, self.window, self.min_shot = cut_min, cut_k, window, min_shot
        self._prev: tuple[np.ndarray, np.ndarray] | None = None
        self._dists: list[float] = []
        self._since = 0

    @staticmethod
    def signature(img: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(hist, thumb)`` of an ``(H, W, 3)`` float32 RGB image."""
        small = cv2.resize(img, (64, 36), interpolation=cv2.INTER_AREA)  # (36, 64, 3)
        u8 = (np.clip(small, 0, 1) * 255).astype(np.uint8)
        hsv = cv2.cvtColor(u8, cv2.COLOR_RGB2HSV)
        hist = cv2.calcHist([hsv], [0, 1, 2], None, [12, 4, 4], [0, 180, 0, 256, 0, 256])
        hist = (hist / max(1.0, float(hist.sum()))).astype(np.float32)
        thumb = cv2.resize(cv2.cvtColor(u8, cv2.COLOR_RGB2GRAY), (32, 18), interpolation=cv2.INTER_AREA)
        return hist, thumb.astype(np.float32) / 255.0

    def distance(self, a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray]) -> float:
        bh = float(cv2.compareHist(a[0], b[0], cv2.HISTCMP_BHATTACHARYYA))
        return 0.5 * min(1.0, bh) + 0.5 * min(1.0, 4.0 * float(np.abs(a[1] - b[1]).mean()))

    def update(self, img: np.ndarray) -> tuple[bool, float]:
        """Feed the next frame; ``(is_cut, distance to the previous frame)``."""
        sig = self.signature(img)
        prev, self._prev = self._prev, sig
        self._since += 1
        if prev is None:
            return False, 0.0
        dist = self.distance(prev, sig)
        recent = np.asarray(self._dists[-self.window :], np.float64)
        thr = self.cut_min
        if recent.size >= 3:
            med = float(np.median(recent))
            thr = max(thr, med + self.cut_k * 1.4826 * float(np.median(np.abs(recent - med))))
        if dist > thr and self._since > self.min_shot:
            self._dists, self._since = [], 1
            return True, dist
        self._dists.append(dist)
        return False, dist


# ---------------------------------------------------------------------------------------------
# Estimation and statistics


def frame_disparities(
    pair: StereoPair, max_width: int = 480, stats: list[tuple[int, int]] | None = None
) -> np.ndarray:
    """Disparity values of one frame, px at input resolution (step 3 of the module docstring):
    coarse dense SGBM over the sparse span widened by half; the sparse values when the dense
    estimate finds too little. ``stats``: the sparse match counts are appended to it
    (:func:`~stereo2view.disparity.autorange.match_disparities`)."""
    sparse = match_disparities(pair, stats=stats)
    if sparse.size >= 10:
        lo, hi = (float(v) for v in np.percentile(sparse, (0.5, 99.5)))
    else:
        lim = float(max(1, pair.width // 4))
        lo, hi = -lim, lim
    grow = max(0.5 * (hi - lo), 16.0)
    search = range_with_margin(lo - grow, hi + grow, pair.width, 0.0, 0.0)
    dense = coarse_dense_disparities(pair, search, max_width)
    return dense if dense.size >= max(50, sparse.size) else sparse


def _stats(values: np.ndarray) -> dict[str, float]:
    if values.size == 0:
        return {}
    qs = np.percentile(values, (0, 1, 5, 50, 95, 99, 100))
    return {k: round(float(v), 2) for k, v in zip(STAT_KEYS, qs, strict=True)}


def _comfort(stats: dict[str, float], width: int, o: AnalysisOptions) -> tuple[float, float, float, tuple]:
    """``(behind %, front %, s, positions)`` for the p1/p99 of ``stats`` (module docstring, step 4)."""
    if not stats:
        return 0.0, 0.0, 1.0, (0.0, 1.0)
    behind = max(0.0, -stats["p1"]) * 100.0 / width
    front = max(0.0, stats["p99"]) * 100.0 / width
    s = 1.0
    if behind > 0:
        s = min(s, o.max_behind / behind)
    if front > 0:
        s = min(s, o.max_front / front)
    s = max(0.01, math.floor(s * 100 + 1e-9) / 100)
    return round(behind, 3), round(front, 3), s, (round(0.5 - s / 2, 3), round(0.5 + s / 2, 3))


def _finish_shot(shot: ShotStats, values: list[np.ndarray], width: int, o: AnalysisOptions) -> None:
    v = np.concatenate(values) if values else np.zeros(0, np.float32)
    shot.disparity_px = _stats(v)
    shot.disparity_pct = {k: round(val * 100.0 / width, 3) for k, val in shot.disparity_px.items()}
    if v.size:
        lo, hi = np.percentile(v, (0.5, 99.5))
        r = range_with_margin(float(lo), float(hi), width)
        shot.suggested_range = (r.dmin, r.dmax)
        shot.convergence = auto_convergence(v)
    shot.max_parallax = min(o.max_behind, o.max_front)
    behind, front, scale, positions = _comfort(shot.disparity_px, width, o)
    shot.behind_pct, shot.front_pct, shot.scale, shot.comfort_positions = behind, front, scale, positions


VERTICAL_FRAMES = 3  # sampled frames of a shot its row offset is fitted to


def _vertical(fits: list[RowOffset], height: int) -> dict[str, float] | None:
    """The median row offset of ``fits`` (:mod:`.disparity.vertical`: ``dy = offset + roll * u +
    scale * v`` px, ``u``, ``v`` in -0.5..0.5 over the frame), its largest ``|dy|`` in px and in %
    of the height, and the frames fitted; ``None`` without a fit."""
    if not fits:
        return None
    a, b, c = (float(np.median([getattr(f, k) for f in fits])) for k in "abc")
    largest = RowOffset(a, b, c, fits[0].width, fits[0].height, 0, 0.0).largest
    return {
        "offset_px": round(a, 3),
        "roll_px": round(b, 3),
        "scale_px": round(c, 3),
        "max_px": round(largest, 3),
        "max_pct_of_height": round(100.0 * largest / height, 3),
        "frames": len(fits),
    }


def _default_every(fps: float | None, frame_count: int | None, min_samples: int) -> int:
    every = max(1, round(fps)) if fps else 24
    if frame_count:
        every = min(every, max(1, frame_count // max(1, min_samples)))
    return every


def analyze(
    pairs: Iterable[StereoPair],
    eye_width: int,
    eye_height: int,
    fps: float | None = None,
    frame_count: int | None = None,
    options: AnalysisOptions | None = None,
    name: str = "",
    progress: Callable[[int, int | None], None] | None = None,
    stop: Event | None = None,
) -> AnalysisReport:
    """Analyse a stream of pairs (one pass; see the module docstring).

    ``pairs``: the decoded frames in order (e.g. a :class:`~stereo2view.io.source.StereoSource`);
    ``fps``/``frame_count``: of that selection, to choose the sampling (either may be ``None``).
    ``progress(done, total)`` after each decoded frame; ``stop`` (an ``Event``) stops between
    frames with :class:`~stereo2view.errors.Cancelled`. Raises ``S2VError`` for an empty stream.
    """
    o = options or AnalysisOptions()
    every = o.every or _default_every(fps, frame_count, o.min_samples)
    rng = np.random.default_rng(0)
    cuts = CutDetector(o.cut_min, o.cut_k, o.window, o.min_shot)
    shots: list[ShotStats] = []
    shot_values: list[list[np.ndarray]] = []
    shot_rows: list[list[RowOffset]] = []  # row offsets fitted to a shot's first sampled frames
    samples: list[FrameStats] = []
    cut_frames: list[int] = []
    distances: list[tuple[int, float]] = []
    decoded = since_sample = 0
    match_stats: list[tuple[int, int]] = []
    for pair in pairs:
        if stop is not None and stop.is_set():
            raise Cancelled(f"interrupted after {plural(decoded, 'frame')}")
        is_cut, dist = cuts.update(pair.left)
        distances.append((pair.index, round(dist, 4)))
        if is_cut or not shots:
            if is_cut:
                cut_frames.append(pair.index)
                log.info("cut at frame %d (distance %.2f)", pair.index, dist)
            shots.append(ShotStats(len(shots), pair.index, pair.index, 0, 0))
            shot_values.append([])
            shot_rows.append([])
            since_sample = 0
        shot = shots[-1]
        shot.end, shot.frames = pair.index, shot.frames + 1
        if since_sample % every == 0:
            if len(shot_rows[-1]) < VERTICAL_FRAMES:
                fit = fit_row_offset([pair])
                if fit is not None:
                    shot_rows[-1].append(fit)
            v = frame_disparities(pair, o.max_width, match_stats)
            if v.size > o.values_per_frame:
                v = rng.choice(v, o.values_per_frame, replace=False)
            shot_values[-1].append(v)
            shot.samples += 1
            samples.append(FrameStats(pair.index, shot.index, _stats(v), int(v.size)))
        since_sample += 1
        decoded += 1
        if progress is not None:
            progress(decoded, frame_count)
    if decoded == 0:
        raise S2VError("no frames decoded (check --start/--frames against the input)")
    for shot, values, rows in zip(shots, shot_values, shot_rows, strict=True):
        _finish_shot(shot, values, eye_width, o)
        shot.vertical = _vertical(rows, eye_height)
    everything = [v for vs in shot_values for v in vs]
    overall = ShotStats(-1, shots[0].start, shots[-1].end, decoded, len(samples))
    _finish_shot(overall, everything, eye_width, o)
    overall.vertical = _vertical([r for rows in shot_rows for r in rows], eye_height)
    scales = [s.scale for s in shots if s.disparity_px]
    if scales:  # one pair of positions for the whole input: the most demanding shot decides
        overall.scale = min(scales)
        overall.comfort_positions = (round(0.5 - overall.scale / 2, 3), round(0.5 + overall.scale / 2, 3))
    pooled = np.concatenate(everything) if everything else np.zeros(0, np.float32)
    hist: tuple[list[float], list[int]] = ([], [])
    if pooled.size:
        lo, hi = math.floor(float(pooled.min())), math.ceil(float(pooled.max()))
        bins = max(1, min(120, hi - lo))
        counts, edges = np.histogram(pooled, bins=bins, range=(lo, max(hi, lo + 1)))
        hist = ([round(float(e), 3) for e in edges], [int(c) for c in counts])
    stereo = StereoEvidence(sum(r for r, _ in match_stats), sum(m for _, m in match_stats), len(samples))
    if not stereo.stereo:
        log.warning(
            "%s: the two eyes do not look like a stereo pair (%s): a 2D input, or the wrong --layout? "
            "The disparities below are then meaningless",
            name or "input",
            stereo.describe(),
        )
    return AnalysisReport(
        name,
        eye_width,
        eye_height,
        decoded,
        len(samples),
        every,
        cut_frames,
        shots,
        overall,
        samples,
        o,
        hist,
        distances,
        stereo,
    )

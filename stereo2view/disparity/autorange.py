"""Automatic search range from sparse feature matches (``--range auto``).

Convention: ``d = x_left - x_right`` in px at input resolution (for half-packed inputs the stored,
squeezed eye), larger ``d`` nearer whatever its sign. Inputs are rectified
:class:`~stereo2view.types.StereoPair` values (``(H, W, 3)`` float32).

Rule (:func:`estimate_range`): ORB features are detected on a grid of tiles of each (downscaled)
view, matched left->right with a ratio test and a mutual check, and kept where the rows agree
(``|y_L - y_R| <= max_dy`` px at input resolution) and ``|d| < W/2``. Over every kept match of
every pair, the robust percentiles ``p_low``/``p_high`` (default 0.5/99.5) give a core span
``[lo, hi]``; the range is ``[lo - m, hi + m]`` with ``m = margin * (hi - lo) + margin_px``
(default 15 % of the span + 8 px), rounded outward to integers and clamped to ``+-W/2``. With
fewer than ``min_matches`` matches it returns the ``fallback`` range and says so (a warning).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import ClassVar

import cv2
import numpy as np

from ..types import DisparityRange, StereoPair

log = logging.getLogger(__name__)

__all__ = [
    "DEFAULT_RANGE",
    "RangeEstimate",
    "match_disparities",
    "matched_points",
    "estimate_range",
    "default_range",
    "sample_selection",
]

#: Percentiles reported in :attr:`RangeEstimate.percentiles`.
REPORTED_PERCENTILES = (0.5, 1.0, 5.0, 50.0, 95.0, 99.0, 99.5)


@dataclass(frozen=True)
class RangeEstimate:
    """What :func:`estimate_range` chose.

    ``range``: the signed search range, px at input resolution. ``n_matches``: matches kept.
    ``percentiles``: ``{"p0.5": ..., "p50": ..., "min": ..., "max": ...}`` of the matched ``d``
    (empty when there were none). ``frames_used``: pairs that contributed. ``fallback``: True
    when too few matches were found and ``range`` is the fallback; ``reason`` then says why.
    """

    range: DisparityRange
    n_matches: int
    percentiles: dict[str, float] = field(default_factory=dict)
    frames_used: int = 0
    fallback: bool = False
    reason: str = ""

    def describe(self) -> str:
        """One line for logs: ``auto range: -38..22 px from 412 matches on 5 frames``."""
        frames = f"{self.frames_used} frame{'s' if self.frames_used != 1 else ''}"
        if self.fallback:
            return f"auto range: {self.range} px (fallback: {self.reason})"
        return f"auto range: {self.range} px from {self.n_matches} matches on {frames}"

    def announce(self) -> None:
        """Log the choice (info) on this module's logger, which the CLI always shows; a fallback
        was already logged as a warning by :func:`estimate_range`."""
        if not self.fallback:
            log.info("%s", self.describe())


#: The default search range (a 3D movie's signed range), used when the automatic range finds too
#: few feature matches; :func:`default_range` narrows it for narrow images.
DEFAULT_RANGE = (-100.0, 100.0)
#: Images narrower than ``NARROW_FACTOR * 100`` px get ``+-W/NARROW_FACTOR`` instead.
NARROW_FACTOR = 4


def default_range(image_width: int) -> DisparityRange:
    """:data:`DEFAULT_RANGE` narrowed to ``+-W/4`` for images narrower than 400 px (the one rule
    for the default range: the fallback of ``--range auto`` and of ``eval``)."""
    lo, hi = DEFAULT_RANGE
    limit = float(max(1, image_width // NARROW_FACTOR))
    return DisparityRange(max(lo, -limit), min(hi, limit))


def _gray_u8(img: np.ndarray, scale: float) -> np.ndarray:
    """``(H, W, 3)`` float32 RGB -> uint8 grey at ``scale``, each image stretched to its own
    1..99 % levels (float/HDR inputs and dark frames still give features)."""
    g = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)  # (H, W) float32
    if not np.isfinite(g).all():  # NaN or inf samples (EXR, damaged frames): as black
        g = np.nan_to_num(g, nan=0.0, posinf=0.0, neginf=0.0)
    if scale != 1.0:
        g = cv2.resize(g, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    lo, hi = np.percentile(g, (1.0, 99.0))
    if not hi > lo:
        hi = lo + 1e-6
    return np.clip((g - lo) * (255.0 / (hi - lo)), 0, 255).astype(np.uint8)


def _detect(orb: cv2.ORB, gray: np.ndarray, tiles: tuple[int, int], per_tile: int):
    """ORB keypoints and descriptors detected tile by tile (spread over the whole frame)."""
    # Mirror-pad the frame so points reach its borders (the nearest content is often the bottom
    # rows: a floor, a table); keypoints are kept only inside the frame.
    border = 20
    h, w = gray.shape
    gray = cv2.copyMakeBorder(gray, border, border, border, border, cv2.BORDER_REFLECT_101)
    cols, rows = tiles
    kps: list[cv2.KeyPoint] = []
    pad = 31  # ORB's patch size: detect on a padded tile, keep the points inside the tile
    for r in range(rows):
        for c in range(cols):
            x0, x1 = border + c * w // cols, border + (c + 1) * w // cols
            y0, y1 = border + r * h // rows, border + (r + 1) * h // rows
            ax0, ay0 = max(0, x0 - pad), max(0, y0 - pad)
            sub = gray[ay0 : y1 + pad, ax0 : x1 + pad]
            orb.setMaxFeatures(per_tile * 4)
            found = orb.detect(sub, None)
            inside = [k for k in found if x0 <= k.pt[0] + ax0 < x1 and y0 <= k.pt[1] + ay0 < y1]
            inside.sort(key=lambda k: -k.response)
            for k in inside[:per_tile]:
                kps.append(cv2.KeyPoint(k.pt[0] + ax0, k.pt[1] + ay0, k.size, k.angle, k.response, k.octave))
    if not kps:
        return [], None
    kps, desc = orb.compute(gray, kps)  # type: ignore[assignment]
    for k in kps:  # back to frame coordinates
        k.pt = (k.pt[0] - border, k.pt[1] - border)
    return kps, desc


def _mutual_matches(dl: np.ndarray, dr: np.ndarray, ratio: float) -> tuple[list[int], list[int]]:
    """Indices ``(left, right)`` of the matches that pass Lowe's ratio test and are mutual."""
    bf = cv2.BFMatcher(cv2.NORM_HAMMING)
    fwd = bf.knnMatch(dl, dr, k=2)
    back = {m.queryIdx: m.trainIdx for m in bf.match(dr, dl)}  # right -> best left
    ql, tr = [], []
    for m in fwd:
        if len(m) < 2 or m[0].distance >= ratio * m[1].distance:
            continue
        if back.get(m[0].trainIdx) != m[0].queryIdx:
            continue
        ql.append(m[0].queryIdx)
        tr.append(m[0].trainIdx)
    return ql, tr


def _banded_matches(
    dl: np.ndarray, dr: np.ndarray, yl: np.ndarray, yr: np.ndarray, band: int, reach: float, ratio: float
) -> tuple[list[int], list[int]]:
    """:func:`_mutual_matches` among the points of rows ``reach`` px apart at most: bands of
    ``band`` rows against their rows widened by ``reach`` (both ways, for the mutual check)."""
    fwd: dict[int, tuple[int, bool]] = {}  # left -> (best right, passes the ratio test)
    back: dict[int, int] = {}  # right -> best left
    bf = cv2.BFMatcher(cv2.NORM_HAMMING)
    top = float(max(yl.max(initial=0.0), yr.max(initial=0.0))) + 1.0
    for y0 in np.arange(0.0, top, band):
        y1 = y0 + band
        il = np.flatnonzero((yl >= y0) & (yl < y1))
        ir = np.flatnonzero((yr >= y0 - reach) & (yr < y1 + reach))
        if len(il) and len(ir) >= 2:
            for m in bf.knnMatch(dl[il], dr[ir], k=2):
                if len(m) == 2:
                    fwd[int(il[m[0].queryIdx])] = (
                        int(ir[m[0].trainIdx]),
                        m[0].distance < ratio * m[1].distance,
                    )
        jr = np.flatnonzero((yr >= y0) & (yr < y1))
        jl = np.flatnonzero((yl >= y0 - reach) & (yl < y1 + reach))
        if len(jr) and len(jl):
            for best in bf.match(dr[jr], dl[jl]):
                back[int(jr[best.queryIdx])] = int(jl[best.trainIdx])
    pairs = [(i, j) for i, (j, ok) in sorted(fwd.items()) if ok and back.get(j) == i]
    return [i for i, _ in pairs], [j for _, j in pairs]


def matched_points(
    pair: StereoPair,
    max_width: int = 1280,
    features: int = 4000,
    ratio: float = 0.8,
    max_dy: float | None = None,
    stats: list[tuple[int, int]] | None = None,
    row_band: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """Sparse matches of ``pair``: left and right points ``(N, 2)`` float32 ``(x, y)`` at input
    resolution.

    ``pair`` is matched at most ``max_width`` px wide (downscaled, positions scaled back); about
    ``features`` ORB points per view, spread over a grid of tiles; a match is kept when it passes
    Lowe's ratio test (``ratio``), is mutual, and its rows agree within ``max_dy`` px at input
    resolution (default ``max(1.5, H / 400)``; the pair must be rectified) with ``|d| < W / 2``.
    ``stats``: ``(kept, mutual matches)`` is appended to it. ``row_band`` > 0: each point is only
    compared with the other view's points within ``max_dy`` rows (bands of ``row_band`` rows of
    the working scale; several times faster; the ratio test then weighs those candidates only).
    """
    none = np.zeros((0, 2), np.float32)
    h, w = pair.height, pair.width
    scale = min(1.0, max_width / w)
    if max_dy is None:
        max_dy = max(1.5, h / 400.0)
    gl, gr = _gray_u8(pair.left, scale), _gray_u8(pair.right, scale)
    gh, gw = gl.shape
    cols = max(1, min(8, round(gw / 120)))
    rows = max(1, min(6, round(gh / 120)))
    per_tile = max(8, features // (cols * rows))
    orb = cv2.ORB_create(  # type: ignore[attr-defined]
        nfeatures=features, scaleFactor=1.2, nlevels=4, edgeThreshold=8, patchSize=31, fastThreshold=7
    )
    kl, dl = _detect(orb, gl, (cols, rows), per_tile)
    kr, dr = _detect(orb, gr, (cols, rows), per_tile)
    if dl is None or dr is None or len(kl) < 2 or len(kr) < 2:
        return none, none
    pl = np.array([k.pt for k in kl], np.float32)  # (Nl, 2) x, y at the working scale
    pr = np.array([k.pt for k in kr], np.float32)  # (Nr, 2)
    if row_band:
        ql, tr = _banded_matches(dl, dr, pl[:, 1], pr[:, 1], row_band, max_dy * scale, ratio)
    else:
        ql, tr = _mutual_matches(dl, dr, ratio)
    if not ql:
        return none, none
    a, b = pl[ql] / scale, pr[tr] / scale  # (N, 2) at input resolution
    keep = (np.abs(a[:, 1] - b[:, 1]) <= max_dy) & (np.abs(a[:, 0] - b[:, 0]) < w / 2)
    if stats is not None:
        stats.append((int(keep.sum()), len(ql)))
    return a[keep].astype(np.float32), b[keep].astype(np.float32)


def match_disparities(
    pair: StereoPair,
    max_width: int = 1280,
    features: int = 4000,
    ratio: float = 0.8,
    max_dy: float | None = None,
    stats: list[tuple[int, int]] | None = None,
) -> np.ndarray:
    """Signed disparities ``x_L - x_R`` (px at input resolution) of the sparse matches of
    :func:`matched_points` (same arguments), ``(N,)`` float32."""
    a, b = matched_points(pair, max_width, features, ratio, max_dy, stats)
    return (a[:, 0] - b[:, 0]).astype(np.float32)


@dataclass(frozen=True)
class StereoEvidence:
    """Whether two "eyes" look like a rectified stereo pair (:func:`stereo_evidence`).

    ``row_matches``: mutual, ratio-tested ORB matches whose rows agree (what a rectified pair
    gives); ``matches``: all mutual ratio-tested matches. Unrelated halves (a 2D frame cut in
    two) give few matches, and those few fall on random rows.
    """

    row_matches: int
    matches: int
    frames: int

    #: At least this many row-consistent matches (over all frames, like ``--range auto``) ...
    MIN_ROW_MATCHES: ClassVar[int] = 30
    #: ... and at least this share of all matches on agreeing rows (random rows: ~ 2 * max_dy / H;
    #: measured: rectified pairs 92-98 %, halves of 2D frames 0-2 %).
    MIN_ROW_SHARE: ClassVar[float] = 0.5

    @property
    def share(self) -> float:
        return self.row_matches / self.matches if self.matches else 0.0

    @property
    def stereo(self) -> bool:
        return self.row_matches >= self.MIN_ROW_MATCHES and self.share >= self.MIN_ROW_SHARE

    def describe(self) -> str:
        return (
            f"{self.row_matches} of {self.matches} feature matches on agreeing rows over "
            f"{self.frames} frame{'s' if self.frames != 1 else ''} ({100 * self.share:.0f} %)"
        )


def stereo_evidence(pairs: Iterable[StereoPair]) -> StereoEvidence:
    """Count the row-consistent sparse matches of ``pairs`` (:class:`StereoEvidence`)."""
    stats: list[tuple[int, int]] = []
    n = 0
    for pair in pairs:
        match_disparities(pair, stats=stats)
        n += 1
    return StereoEvidence(sum(r for r, _ in stats), sum(m for _, m in stats), n)


def _percentiles(d: np.ndarray) -> dict[str, float]:
    if d.size == 0:
        return {}
    vals = np.percentile(d, REPORTED_PERCENTILES)
    out = {f"p{p:g}": round(float(v), 2) for p, v in zip(REPORTED_PERCENTILES, vals, strict=True)}
    out["min"], out["max"] = round(float(d.min()), 2), round(float(d.max()), 2)
    return out


def range_with_margin(
    lo: float, hi: float, image_width: int, margin: float = 0.15, margin_px: float = 8.0
) -> DisparityRange:
    """``[lo - m, hi + m]``, ``m = margin * (hi - lo) + margin_px``, rounded outward to integers and
    clamped to ``+-W/2`` (always at least 2 px wide)."""
    m = margin * max(0.0, hi - lo) + margin_px
    limit = max(1.0, float(image_width // 2))
    dmin = max(-limit, float(math.floor(lo - m)))
    dmax = min(limit, float(math.ceil(hi + m)))
    if dmax - dmin < 2:  # everything clamped onto one side: keep a minimal range
        dmin, dmax = (dmax - 2, dmax) if dmax >= limit else (dmin, dmin + 2)
    return DisparityRange(dmin, dmax)


def coarse_dense_disparities(pair: StereoPair, search: DisparityRange, max_width: int = 400) -> np.ndarray:
    """Left-right-checked SGBM disparities of ``pair`` over ``search``, matched at most
    ``max_width`` px wide (an integer downscale), ``(N,)`` float32 px at input resolution."""
    from .base import create_backend

    k = max(1, math.ceil(pair.width / max_width))
    disp = create_backend("sgbm", downscale=k, speckle_window=0).estimate(pair, search)
    return disp.left[disp.valid].astype(np.float32)


def estimate_range(
    pairs: Iterable[StereoPair],
    margin: float = 0.15,
    margin_px: float = 8.0,
    p_low: float = 0.5,
    p_high: float = 99.5,
    min_matches: int = 30,
    fallback: DisparityRange | None = None,
    matcher: Callable[[StereoPair], np.ndarray] = match_disparities,
    dense_check: bool = True,
) -> RangeEstimate:
    """A signed search range covering the disparities of ``pairs`` (see the module docstring).

    ``pairs``: rectified stereo frames of one input (same size). ``margin``/``margin_px``: safety
    margin, a fraction of the matched span plus pixels. ``p_low``/``p_high``: percentiles of the
    matched ``d`` taken as the span (robust to a few wrong matches). Fewer than ``min_matches``
    matches (textureless or black frames, no pairs) -> ``fallback`` (default
    :func:`default_range` of the width) with ``fallback=True`` and a warning; never raises for
    such content.
    """
    ds: list[np.ndarray] = []
    width, used = None, 0
    pairs = list(pairs)
    for pair in pairs:
        width = pair.width if width is None else width
        d = matcher(pair)
        log.debug("auto range: frame %d: %d matches", pair.index, d.size)
        if d.size:
            ds.append(d)
            used += 1
    d = np.concatenate(ds) if ds else np.zeros(0, np.float32)
    if width is None:
        fb = fallback or DisparityRange(*DEFAULT_RANGE)
        est = RangeEstimate(fb, 0, {}, 0, True, "no frames to match")
        log.warning("%s", est.describe())
        return est
    fb = fallback or default_range(width)
    if d.size < min_matches:
        est = RangeEstimate(
            fb,
            int(d.size),
            _percentiles(d),
            used,
            True,
            f"only {d.size} feature match{'es' if d.size != 1 else ''} (need {min_matches})",
        )
        log.warning("%s", est.describe())
        return est
    lo, hi = (float(v) for v in np.percentile(d, (p_low, p_high)))
    if dense_check:
        # Textureless near/far regions (a floor at the bottom edge) give no feature matches:
        # a coarse dense match over the sparse span widened by half of it on each side
        # can only widen the span.
        grow = max(0.5 * (hi - lo), 16.0)
        search = range_with_margin(lo - grow, hi + grow, width, 0.0, 0.0)
        dense = np.concatenate([coarse_dense_disparities(p, search) for p in pairs])
        if dense.size >= min_matches:
            dlo, dhi = (float(v) for v in np.percentile(dense, (p_low, p_high)))
            log.debug("auto range: sparse %.1f..%.1f, dense %.1f..%.1f", lo, hi, dlo, dhi)
            lo, hi = min(lo, dlo), max(hi, dhi)
    rng = range_with_margin(lo, hi, width, margin, margin_px)
    return RangeEstimate(rng, int(d.size), _percentiles(d), used)


def sample_selection(
    frame_count: int | None,
    count: int = 5,
    is_video: bool = False,
    fps: float | None = None,
    max_video_seconds: float = 10.0,
) -> tuple[int, int, int]:
    """Where to take up to ``count`` pairs spread over a selection of ``frame_count`` frames:
    ``(offset, count, stride)`` in selected frames (the caller opens that sub-selection and
    passes the pairs to :func:`estimate_range`). Videos are decoded, not seeked, so their samples
    are spread over the first ``max_video_seconds`` only."""
    n = frame_count if frame_count is not None else count
    if is_video:
        n = min(n, max(count, int(round((fps or 24.0) * max_video_seconds))))
    count = max(1, min(count, n))
    stride = max(1, n // count)
    return (stride // 2 if count > 1 else 0), count, stride

"""Vertical misalignment of a nearly rectified pair: measured from sparse matches, undone by
resampling the right view's rows, and the right-referenced maps moved back onto its pixels.

Real pairs are rarely rectified to the pixel: a 3D rig's cameras sit a little apart in height or
roll, and benchmark pairs come with calibrations good to a fraction of a pixel at full size (or
worse). Every matcher compares rows, so a vertical offset of one pixel costs accuracy (dev scenes
with the right view moved down 1 px: the learned chain's bad-2 7.8 -> 17.1 % on Middlebury 2006,
sgbm's 10.7 -> 13.5 %). The row offset of the right view is modelled as an affine field
``dy(x, y) = a + b * u + c * v`` (``u = x / W - 0.5``, ``v = y / H - 0.5``: an offset, a roll and a
vertical scale, px at input resolution), fitted robustly to ORB matches refined to sub-pixel
precision by Lucas-Kanade (:func:`fit_row_offset`).

Convention: a left pixel ``(x, y)`` shows the point the right view shows at ``(x - d, y +
dy(x - d, y))``. The aligned right view ``R'(x, y) = R(x, y + dy(x, y))`` then matches along rows:
``d = x_L - x_R`` is unchanged (only rows move), the left-referenced maps need no change, and a
right-referenced map estimated on ``R'`` holds at ``R'``'s pixel ``(x, y)`` the value of ``R``'s
pixel ``(x, y + dy)``, so it is moved back (:func:`move_rows`).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from functools import cached_property

import cv2
import numpy as np

from ..threads import in_parallel
from ..types import Disparity, StereoPair
from .autorange import matched_points
from .row_kernel import lanczos_rows
from .work_scale import downscale_pair

log = logging.getLogger(__name__)

__all__ = [
    "RowAlignment",
    "RowOffset",
    "align_right_view",
    "estimate_on_aligned_rows",
    "fit_row_offset",
    "move_rows",
    "resample_rows",
    "right_maps_back",
]

MIN_OFFSET = 0.25  # px: a fitted field smaller than this everywhere is left alone (no resampling)
MAX_OFFSET = 8.0  # px: matches whose rows differ more are not this pair's misalignment
MIN_MATCHES = 40  # refined matches a fit needs
MAX_SPREAD = 0.5  # px: a fit whose matches scatter more than this around it is not used (seen: 0.03-0.27)
FIT_WIDTH = 1280  # px: matched and refined at most this wide (KITTI at 960: twice the spread)
# ORB points a view: with 4000 (half the matches) the fits of KITTI's pair and of its shifted copy
# differ by 0.1 px in the roll term, with 8000 by 0.01
FIT_FEATURES = 8000
ROW_BAND = 48  # rows a band of matching compares (against its rows widened by MAX_OFFSET)
LK_WINDOW = (21, 21)  # px, the Lucas-Kanade window that refines a match
FB_TOL = 0.1  # px: a refined match must come back to its left point this closely


@dataclass(frozen=True)
class RowOffset:
    """``dy(x, y) = a + b * (x / W - 0.5) + c * (y / H - 0.5)`` px (module docstring) of a
    ``width x height`` pair, fitted to ``n`` matches with a robust spread ``residual`` px."""

    a: float
    b: float
    c: float
    width: int
    height: int
    n: int
    residual: float

    @cached_property
    def field(self) -> np.ndarray:
        """``(H, W)`` float32 ``dy`` at every pixel (made once: a video's frames share it)."""
        u = (np.arange(self.width, dtype=np.float32) / self.width - 0.5)[None, :]
        v = (np.arange(self.height, dtype=np.float32) / self.height - 0.5)[:, None]
        return (np.float32(self.a) + np.float32(self.b) * u + np.float32(self.c) * v).astype(np.float32)

    @property
    def largest(self) -> float:
        """The largest ``|dy|`` over the frame (at its corners, the field being affine)."""
        return abs(self.a) + 0.5 * abs(self.b) + 0.5 * abs(self.c)

    def worth_undoing(self) -> bool:
        """Whether ``|dy|`` reaches :data:`MIN_OFFSET` anywhere (else the rows are left alone)."""
        return self.largest >= MIN_OFFSET

    def rows(self, sign: int) -> tuple[np.ndarray, np.ndarray]:
        """``cv2.remap`` grids reading each pixel ``(x, y)`` at ``(x, y + sign * dy(x, y))`` (made
        once a sign and read-only: every frame of a video moves its maps both ways with them)."""
        if sign not in (-1, 1):
            raise ValueError(f"sign must be -1 or +1, got {sign}")
        return self._columns, self._rows_down if sign > 0 else self._rows_up

    @cached_property
    def _columns(self) -> np.ndarray:
        xs = np.broadcast_to(np.arange(self.width, dtype=np.float32)[None, :], (self.height, self.width))
        return _frozen(np.ascontiguousarray(xs))

    @cached_property
    def _rows_down(self) -> np.ndarray:
        return _frozen(np.arange(self.height, dtype=np.float32)[:, None] + self.field)

    @cached_property
    def _rows_up(self) -> np.ndarray:
        return _frozen(np.arange(self.height, dtype=np.float32)[:, None] - self.field)

    def __str__(self) -> str:
        fit = f"{self.n} matches, spread {self.residual:.2f}"
        return f"dy = {self.a:+.2f} {self.b:+.2f} u {self.c:+.2f} v px ({fit})"


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def _grey(img: np.ndarray) -> np.ndarray:
    rgb = np.nan_to_num(img.astype(np.float32, copy=False))
    return np.ascontiguousarray(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY))


def _refine(g_l: np.ndarray, g_r: np.ndarray, pl: np.ndarray, pr: np.ndarray) -> np.ndarray:
    """Sub-pixel ``dy`` of each match (left point ``pl``, right point ``pr``, ``(N, 2)`` x, y):
    pyramidal Lucas-Kanade from the left point, started at the right one, then back; NaN where
    either fails or the two disagree by more than ``FB_TOL`` px."""
    # Each view's own histogram equalised: a gain or gamma between the views (which Lucas-Kanade's
    # constant brightness would read as motion) is a monotonic change of the levels, which this undoes.
    u8l, u8r = (cv2.equalizeHist(np.clip(g * 255, 0, 255).astype(np.uint8)) for g in (g_l, g_r))
    p0 = np.ascontiguousarray(pl, np.float32).reshape(-1, 1, 2)
    p1 = np.ascontiguousarray(pr, np.float32).reshape(-1, 1, 2).copy()
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)
    flags = cv2.OPTFLOW_USE_INITIAL_FLOW
    fwd, ok_f, _ = cv2.calcOpticalFlowPyrLK(
        u8l, u8r, p0, p1, winSize=LK_WINDOW, maxLevel=1, criteria=crit, flags=flags
    )
    back, ok_b, _ = cv2.calcOpticalFlowPyrLK(
        u8r, u8l, fwd, p0.copy(), winSize=LK_WINDOW, maxLevel=1, criteria=crit, flags=flags
    )
    fb = np.linalg.norm((back - p0).reshape(-1, 2), axis=1)
    ok = (ok_f.ravel() == 1) & (ok_b.ravel() == 1) & (fb < FB_TOL)
    ok &= np.abs(fwd.reshape(-1, 2) - pr).max(1) < 3.0  # stayed near the ORB match
    dy = (fwd.reshape(-1, 2)[:, 1] - pl[:, 1]).astype(np.float32)
    return np.where(ok, dy, np.float32(np.nan))


def fit_row_offset(
    pairs: Sequence[StereoPair], max_width: int = FIT_WIDTH, features: int = FIT_FEATURES
) -> RowOffset | None:
    """The row offset of the right views of ``pairs`` (one pair, or frames of one shot: one
    field for all; the same size), or ``None`` with fewer than :data:`MIN_MATCHES` usable
    matches (flat or unrelated views: nothing to measure) or a robust spread of the matches
    around the fit above :data:`MAX_SPREAD` (no one field explains them). Matches: ORB at
    most ``max_width`` px wide, about ``features`` a view (:func:`~.autorange.matched_points`),
    refined by :func:`_refine`."""
    if not pairs:
        raise ValueError("no pairs to fit a row offset to")
    h, w = pairs[0].height, pairs[0].width
    xs, ys, dys = [], [], []
    for pair in pairs:
        if (pair.height, pair.width) != (h, w):
            raise ValueError(f"pairs of one size needed, got {pair.width}x{pair.height} and {w}x{h}")
        scale = min(1.0, max_width / w)  # matched and refined at this scale, the fit at full size
        small = pair if scale == 1.0 else downscale_pair(pair, round(h * scale), round(w * scale))
        pl, pr = matched_points(
            small, max_width=max_width, features=features, max_dy=MAX_OFFSET * scale, row_band=ROW_BAND
        )
        if len(pl) == 0:
            continue
        dy = _refine(_grey(small.left), _grey(small.right), pl, pr)
        ok = np.isfinite(dy)
        xs.append(pr[ok, 0] / scale)
        ys.append(pr[ok, 1] / scale)
        dys.append(dy[ok] / scale)
    if sum(len(d) for d in dys) < MIN_MATCHES:
        return None
    x, y, dy = np.concatenate(xs), np.concatenate(ys), np.concatenate(dys).astype(np.float64)
    design = np.stack([np.ones_like(x), x / w - 0.5, y / h - 0.5], 1).astype(np.float64)
    keep = np.ones(len(dy), bool)
    coef = np.zeros(3)
    spread = 0.0
    for _ in range(4):  # least squares, then again without the matches far from the fit
        coef = np.linalg.lstsq(design[keep], dy[keep], rcond=None)[0]
        res = dy - design @ coef
        spread = float(1.4826 * np.median(np.abs(res[keep])))
        keep = np.abs(res) <= max(3.0 * spread, 0.1)
        if keep.sum() < MIN_MATCHES:
            return None
    if spread > MAX_SPREAD:  # the matches do not agree on one field: no offset to trust
        log.debug("row offset not fitted: the matches' spread is %.2f px", spread)
        return None
    return RowOffset(float(coef[0]), float(coef[1]), float(coef[2]), w, h, int(keep.sum()), spread)


def align_right_view(pair: StereoPair, offset: RowOffset) -> StereoPair:
    """``pair`` with the right view's rows resampled by ``offset`` (``R'(x, y) = R(x, y + dy)``,
    Lanczos over 8 rows, borders replicated: :func:`resample_rows`). The kernel keeps the fine
    texture that sub-pixel matching reads: on KITTI's pair, bad-2 6.32 % against 7.45 with cubic
    and 6.70 with linear interpolation (MiddEval3: 7.28 / 7.24 / 7.33)."""
    if (offset.height, offset.width) != (pair.height, pair.width):
        raise ValueError(f"offset for {offset.width}x{offset.height}, pair {pair.width}x{pair.height}")
    return replace(pair, right=resample_rows(pair.right, offset))


def resample_rows(img: np.ndarray, offset: RowOffset) -> np.ndarray:
    """``(H, W)`` or ``(H, W, C)`` float32 image read at ``(x, y + dy(x, y))``: bit for bit
    ``cv2.remap(img, *offset.rows(+1), cv2.INTER_LANCZOS4, borderMode=cv2.BORDER_REPLICATE)``
    (OpenCV's weights on its 1/32 px grid, summed in its order), in half its time, but for what
    OpenCV's other seven columns add at 1e-30 of the weight (an exact 0 beside a bright pixel
    stays 0; a NaN or inf does not reach the next columns): only rows
    move, so the 8x8 window's columns other than the pixel's own weigh nothing and are skipped
    (:mod:`.row_kernel`; the two halves of the frame side by side)."""
    src = np.ascontiguousarray(img, dtype=np.float32)
    if src.ndim == 2:
        return resample_rows(src[..., None], offset)[..., 0]
    h = src.shape[0]
    if src.ndim != 3 or (h, src.shape[1]) != (offset.height, offset.width):
        raise ValueError(f"image {img.shape} does not match the offset's {offset.height}x{offset.width}")
    out = np.empty_like(src)
    field = offset.field
    in_parallel(
        *(lambda y0=y0, y1=y1: lanczos_rows(src, field, y0, y1, out) for y0, y1 in ((0, h // 2), (h // 2, h)))
    )
    return out


def move_rows(maps: list[np.ndarray], offset: RowOffset, to_aligned: bool) -> list[np.ndarray]:
    """Right-referenced ``(H, W)`` maps moved between the right view's pixels and the aligned
    view's: ``to_aligned``: ``m'(x, y) = m(x, y + dy(x, y))`` (a prior going in), else
    ``m(x, y) = m'(x, y - dy(x, y))`` (maps made on the aligned view coming back). Nearest row:
    no value mixed across an edge; bool maps stay bool, NaN stays NaN."""
    h, w = offset.height, offset.width
    xs, ys = offset.rows(+1 if to_aligned else -1)
    out = []
    for m in maps:
        if m.shape != (h, w):
            raise ValueError(f"map {m.shape} does not match the offset's {h}x{w}")
        src = m.astype(np.uint8) if m.dtype == np.bool_ else np.ascontiguousarray(m)
        moved = cv2.remap(src, xs, ys, cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE)
        out.append(moved.astype(bool) if m.dtype == np.bool_ else moved)
    return out


class RowAlignment:
    """A backend's handling of the rows: off (``enabled=False``), a fit per pair (default), or
    one offset for every pair of a shot (:meth:`fix`: the pipeline fits the sampled frames once,
    so a video's maps do not change with a per-frame fit's noise)."""

    def __init__(self, enabled: bool = True) -> None:
        self.enabled = bool(enabled)
        self._fixed = False
        self._offset: RowOffset | None = None

    def fix(self, offset: RowOffset | None) -> None:
        """Use ``offset`` (``None``: leave the rows as they are) for every later pair."""
        self._fixed, self._offset = True, offset

    def offset_for(self, pair: StereoPair) -> RowOffset | None:
        """The offset to undo for ``pair``, ``None`` when its rows stay (off, unmeasurable, or
        under :data:`MIN_OFFSET` everywhere)."""
        if not self.enabled:
            return None
        offset = self._offset if self._fixed else fit_row_offset([pair])
        if offset is None or not offset.worth_undoing():
            return None
        if (offset.height, offset.width) != (pair.height, pair.width):
            raise ValueError(
                f"row offset for {offset.width}x{offset.height}, pair {pair.width}x{pair.height}"
            )
        log.debug("frame %d: the right view's rows realigned, %s", pair.index, offset)
        return offset


def estimate_on_aligned_rows(
    estimate: Callable[[StereoPair], Disparity], pair: StereoPair, offset: RowOffset | None
) -> Disparity:
    """``estimate(pair)`` made on the pair with the right view's rows aligned (``offset``;
    ``None``: as it is), its right-referenced maps back on the right view's pixels."""
    if offset is None:
        return estimate(pair)
    return right_maps_back(estimate(align_right_view(pair, offset)), offset)


def right_maps_back(disp: Disparity, offset: RowOffset) -> Disparity:
    """``disp`` made on the aligned pair, its right-referenced maps (disparity, confidence, valid
    mask) back on the right view's own pixels (:func:`move_rows`)."""
    right, conf, valid = move_rows([disp.right, disp.confidence_right, disp.valid_right], offset, False)
    return replace(disp, right=right, confidence_right=conf, valid_right=valid)

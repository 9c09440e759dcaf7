"""Hypothesis propagation: each pixel takes, among the disparities of its neighbours, the one whose
match in the other view looks most alike (census cost aggregated over a window).

A dense map from a 1/4-scale network is right in most places but fattened at depth edges (a
background pixel beside an object carries the object's disparity) and blocky in thin structures.
The right value is usually held by a pixel a few px away; photometric evidence tells which. This
is PatchMatch-style spatial propagation without random search: candidates are the current map at
fixed offsets, the cost is the Hamming distance of 5x5 census signatures (robust to gain and
exposure differences between the views), summed over a ``window`` box, and each round keeps the
cheapest candidate per pixel. Each round also proposes the pixel's own value moved by a few px
(PatchMatch's refinement step, without randomness so that a frame always gives the same map):
a 1/4-scale network is often off by 2-4 px on slanted and thin surfaces, where no neighbour holds
the right value. Rounds at half resolution reach twice as far; the full-resolution rounds then
settle the edges. Before the rounds, each pixel may take the value of a census block matching at
half resolution over the scene's range (:func:`block_match`, in steps of one full-resolution
px, left-right checked, with a larger margin): a structure a few px wide that no neighbour
holds. Otherwise no search range is involved (the caller clips the result to its own). The
choice step and the block matching run compiled (:mod:`.propagation_kernel`, one pass per row for
all candidates); numpy versions, one whole candidate map at a time, are kept as their reference
(``engine="numpy"``).

Convention: ``d = x_ref - x_other`` in px; the reference pixel ``x`` matches the other view at
``x - d``. A right-referenced map is handled as the mirrored problem (``flip(right)`` as the
reference, ``flip(left)`` as the other view), which has the same sign. Arrays are numpy
``(H, W)``: grey images float32 (any common scale), maps float32 px.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import partial
from typing import NamedTuple

import cv2
import numpy as np

from ..threads import in_parallel
from .postprocess import lr_check
from .propagation_kernel import block_match_kernel, census_kernel, choose_kernel


def channel_mean(img: np.ndarray) -> np.ndarray:
    """``(H, W)`` float32 ``(R + G + B) / 3`` of an ``(H, W, 3)`` image: bit for bit numpy's
    ``mean(-1)`` on float32 (the census greys: their ties must not move), five times faster at
    1080p."""
    out = np.add(img[..., 0], img[..., 1], dtype=np.float32)
    np.add(out, img[..., 2], out=out)
    return np.divide(out, np.float32(3.0), out=out)


CENSUS_RADIUS = 2  # 5x5 signatures: 24 bits
N_BITS = 4 * CENSUS_RADIUS * (CENSUS_RADIUS + 1)  # 24 bits a signature
OUTSIDE_BITS = N_BITS // 2  # cost of a match outside the other view (or in its flat margin)
# Horizontal offsets reach across a fattened band of up to 16 px (32 at half resolution); two
# vertical ones let a value travel along thin horizontal structures.
OFFSETS: tuple[tuple[int, int], ...] = (
    (0, 0),
    *((s * k, 0) for k in (2, 4, 8, 16) for s in (-1, 1)),
    (0, -4),
    (0, 4),
)
MARGIN = 0.5  # census bits per window pixel a neighbour's value must win by (hysteresis: near-ties
# keep the pixel's own value, so noise does not flip choices from frame to frame)
# Moves of the pixel's own value (px at the round's resolution, both signs) proposed each round:
# at half resolution they reach 4 px of the full map, the full-resolution step settles the last px.
STEPS_HALF = (1.0, 2.0)
STEPS_FULL = (1.0,)
STEP_MARGIN = 1.0  # bits per window pixel a moved value must win by: more than a neighbour's, as a
# value a little off always finds a slightly better match somewhere (flicker from frame to frame)
# Box sizes the census costs are summed over: 5x5 at half resolution (reach, low texture) and for
# the seeds; 3x3 at full resolution, where the last rounds place the edges (a 5x5 box fattens a
# near object by up to 2 px into its background: dev bad-2 0.2-0.3 pp worse on Middlebury scenes,
# KITTI's D1 0.1 pp better).
HALF_WINDOW = 5
SEED_WINDOW = 5
FULL_WINDOW = 3
# Block-matching seeds (``propagate_views(match_range=...)``): winner-take-all census matching at
# half resolution over the search range in steps of one full-resolution px (the other view's two
# phases, :func:`_odd_phase`), 5x5 boxes (10x10 px of the full image), left-right checked. In whole
# half-resolution px the seeds held only even disparities: a scene moved by an odd number of px
# matched worse (Lampshade1 6.6 / 7.5 / 6.4 / 7.1 % bad-2 moved by 0 / 1 / 2 / 3 px). A 1/4-scale
# network cannot hold a structure a few px wide; a full-search matcher at
# half resolution can, where its match is clearly better. Winner-take-all values carry no
# smoothness, so they must win by 2 bits a window pixel (4x a neighbour's margin; on the dev sets
# 0.5 and 1 let wrong matches on KITTI's road through: D1 3.0 and 2.8 % against 2.2 %).
MATCH_WINDOW = 5
MATCH_MARGIN = 2.0
MATCH_LR_TOL = 1.0  # half-resolution px
# Texture a block match needs: the grey level's standard deviation over its box (half resolution,
# grey in [0, 1]; 0.005 is about 1.3 of 255 levels). In flat and smoothly shaded areas every
# candidate costs about the same and winner-take-all lands on the range's ends (a CG clip's walls:
# 9 % of the pixels moved, the views' left-right agreement 91.5 -> 89.3 %; gated, 91.4 %).
MATCH_MIN_STD = 0.005
# The previous frame's value (``propagate_views(prior=...)``: its propagated map, before the fill
# and the median) is kept unless the new one matches better by 2 bits a window pixel (5x5, a
# block match's margin): a learned map's sub-pixel and few-px changes between frames at a static
# point carry no photometric evidence. Filtered flicker, px a frame (generated 320x192 clips with
# grain, four seeds, static / panning; the real clip at full size; sgbm 0.021 / 0.024 / 0.051):
# no prior 0.039 / 0.042 / 0.103, 2 bits 0.011 / 0.016 / 0.025 at the same bad-2; 1.5 bits a
# little more flicker (0.015 / 0.022 on three 48-frame clips against 0.012 / 0.020).
PRIOR_MARGIN = 2.0
# Half-resolution px of span (512 px, 513 half-step candidates): wider, no block matching (its time).
MATCH_MAX_CANDIDATES = 256


def census(grey: np.ndarray, radius: int = CENSUS_RADIUS) -> np.ndarray:
    """``(H, W)`` image -> ``(H, W)`` int32 census signatures: bit ``k`` set where the ``k``-th
    neighbour of the ``(2r+1)^2`` window (centre excluded, row-major) is brighter than the centre.
    Borders replicate. Compiled (:func:`.propagation_kernel.census_kernel`); :func:`_census_numpy`
    is its reference."""
    if (2 * radius + 1) ** 2 - 1 > 31:
        raise ValueError(f"census radius {radius} needs more than 31 bits")
    g = np.ascontiguousarray(grey, dtype=np.float32)
    out = np.empty(g.shape, np.int32)
    census_kernel(np.pad(g, radius, mode="edge"), radius, out)
    return out


def _census_numpy(grey: np.ndarray, radius: int = CENSUS_RADIUS) -> np.ndarray:
    """:func:`census` in whole-image numpy passes, one per bit (the compiled one's reference)."""
    g = np.ascontiguousarray(grey, dtype=np.float32)
    h, w = g.shape
    p = np.pad(g, radius, mode="edge")
    n_bits = (2 * radius + 1) ** 2 - 1
    parts = [np.zeros((h, w), np.uint8) for _ in range((n_bits + 7) // 8)]  # bytes: 4x less traffic
    brighter = np.empty((h, w), np.bool_)
    bit = 0
    for dy in range(-radius, radius + 1):
        for dx in range(-radius, radius + 1):
            if dy == 0 and dx == 0:
                continue
            np.greater(p[radius + dy : radius + dy + h, radius + dx : radius + dx + w], g, out=brighter)
            parts[bit // 8] |= brighter.view(np.uint8) << (bit % 8)
            bit += 1
    sig = np.zeros((h, w), np.int32)
    for i, part in enumerate(parts):
        sig |= part.astype(np.int32) << (8 * i)
    return sig


def propagate(
    c_ref: np.ndarray,
    c_other: np.ndarray,
    d: np.ndarray,
    window: int,
    rounds: int,
    margin: float = MARGIN,
    steps: tuple[float, ...] = (),
    step_margin: float = STEP_MARGIN,
    dead: int = 0,
    engine: str = "numba",
) -> np.ndarray:
    """The map ``d`` (reference view, px) after ``rounds`` rounds of hypothesis propagation;
    ``c_ref``/``c_other`` the :func:`census` signatures of the reference and the other view.
    Candidates: the neighbours' values (``OFFSETS``) and the pixel's own value plus and minus each
    of ``steps`` px. A candidate replaces the pixel's own value only when its window cost is lower
    by ``margin`` bits per window pixel (``step_margin`` for the moved values); a match outside the
    other view, or in its first ``dead`` columns (a flat margin, :mod:`.borders`), costs
    ``OUTSIDE_BITS`` a pixel, as much as a random match: a value there neither wins nor loses
    against one that matches by chance."""
    c_ref, other, d = _inputs(c_ref, c_other, d, window, dead)
    handicap = round(margin * window * window)
    extra = max(0, round(step_margin * window * window) - handicap)  # on top of the handicap
    # The pixel's own value first, the neighbours' values (edge-replicated shifts of the map), then
    # the moved values.
    cands = [(0, dx, dy, 0.0, 0) for dx, dy in OFFSETS]
    cands += [(0, 0, 0, sign * step, extra) for step in steps for sign in (-1.0, 1.0)]
    for _ in range(rounds):
        d = _choose(c_ref, other, d[None], cands, window, handicap, engine)
    return d


def adopt(
    c_ref: np.ndarray,
    c_other: np.ndarray,
    d: np.ndarray,
    seed: np.ndarray,
    window: int = 5,
    margin: float = MARGIN,
    dead: int = 0,
    engine: str = "numba",
) -> np.ndarray:
    """``d`` (reference view, px) where each pixel takes ``seed``'s value instead when that
    value's window cost is lower by ``margin`` bits per window pixel (the rule and costs of
    :func:`propagate`, with ``seed`` as the only candidate)."""
    if seed.shape != d.shape:
        raise ValueError(f"seed {seed.shape} and map {d.shape} differ")
    c_ref, other, d = _inputs(c_ref, c_other, d, window, dead)
    maps = np.stack([d, np.asarray(seed, np.float32)])
    cands: list[Candidate] = [(0, 0, 0, 0.0, 0), (1, 0, 0, 0.0, 0)]
    return _choose(c_ref, other, maps, cands, window, round(margin * window * window), engine)


def _inputs(
    c_ref: np.ndarray, c_other: np.ndarray, d: np.ndarray, window: int, dead: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Checked, contiguous inputs: reference signatures, the other view's signatures (int32) with
    the ``dead`` columns marked -1, the map."""
    if c_ref.shape != d.shape or c_other.shape != d.shape:
        raise ValueError(f"signatures {c_ref.shape}, {c_other.shape} and map {d.shape} differ")
    if window < 1 or window % 2 == 0:
        raise ValueError(f"window must be odd and >= 1, got {window}")
    other = _with_dead(c_other, dead)
    return np.ascontiguousarray(c_ref, dtype=np.int32), other, np.ascontiguousarray(d, dtype=np.float32)


def _with_dead(c_other: np.ndarray | tuple[np.ndarray, ...], dead: int) -> np.ndarray:
    """An int32 copy of the other view's signatures (``(H, W)``, or a tuple of them stacked to
    ``(P, H, W)``), its first ``dead`` columns -1: a match there reads as outside the view."""
    other = np.array(c_other, dtype=np.int32)
    other[..., : max(0, dead)] = -1
    return other


Candidate = tuple[int, int, int, float, int]
"""``(map index, dx, dy, delta px, extra handicap)``: the value ``maps[m][clamp(y + dy),
clamp(x + dx)] + delta`` at pixel ``(y, x)``, its box cost raised by ``extra`` bits."""


def _choose(
    c_ref: np.ndarray,
    other: np.ndarray,
    maps: np.ndarray,
    cands: list[Candidate],
    window: int,
    handicap: int,
    engine: str = "numba",
) -> np.ndarray:
    """Per pixel, the first of ``cands`` (the pixel's own value first, ``(0, 0, 0, 0.0, 0)``)
    whose window cost is below the bar: the own value's cost less ``handicap``, then the cost of
    the best other candidate so far (every other candidate carries the same handicap). Ties keep
    the earlier candidate. ``maps`` float32 ``(M, H, W)``; ``other`` the other view's signatures
    with -1 where a match counts as outside. ``engine``: ``"numba"``
    (:mod:`.propagation_kernel`, one pass per row) or ``"numpy"`` (the reference, one candidate
    map at a time); the results are identical."""
    if cands[0] != (0, 0, 0, 0.0, 0):
        raise ValueError(f"the first candidate must be the own value, got {cands[0]}")
    maps = np.ascontiguousarray(maps, dtype=np.float32)
    if engine == "numpy":
        return _choose_numpy(c_ref, other, maps, cands, window, handicap)
    if engine != "numba":
        raise ValueError(f"engine must be 'numba' or 'numpy', got {engine!r}")
    m, dx, dy, delta, extra = (np.array(col) for col in zip(*cands, strict=True))
    return choose_kernel(
        c_ref,
        other,
        maps,
        m.astype(np.int64),
        dx.astype(np.int64),
        dy.astype(np.int64),
        delta.astype(np.float32),
        extra.astype(np.int64),
        window,
        handicap,
        OUTSIDE_BITS,
    )


def _choose_numpy(
    c_ref: np.ndarray, other: np.ndarray, maps: np.ndarray, cands: list[Candidate], window: int, handicap: int
) -> np.ndarray:
    """:func:`_choose`, one whole candidate map at a time (remap, XOR, bit count, box filter)."""
    h, w = c_ref.shape
    other_u16 = other.view(np.uint16).reshape(h, w, 2)  # remap has no int32 type
    xs = np.arange(w, dtype=np.float32)[None, :]
    ys = np.repeat(np.arange(h, dtype=np.float32)[:, None], w, axis=1)
    mx = np.empty(c_ref.shape, np.float32)
    pad = max(max(abs(c[1]), abs(c[2])) for c in cands)
    padded = [np.pad(a, pad, mode="edge") for a in maps]

    def value(c: Candidate) -> np.ndarray:
        m, dx, dy, delta, _ = c
        v = padded[m][pad + dy : pad + dy + h, pad + dx : pad + dx + w]
        return v + np.float32(delta) if delta else v

    def box_cost(cand: np.ndarray) -> np.ndarray:
        np.subtract(xs, cand, out=mx)
        sig = cv2.remap(
            other_u16,
            mx,
            ys,
            cv2.INTER_NEAREST,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=(65535, 65535),
        ).view(np.int32)[..., 0]
        # A match outside the other view reads -1, never a signature (< 2^24); it costs
        # OUTSIDE_BITS, what a random match costs: no evidence either way.
        cost = np.bitwise_count(np.bitwise_xor(c_ref, sig).view(np.uint32))
        np.copyto(cost, np.uint8(OUTSIDE_BITS), where=sig == -1)
        return cv2.boxFilter(
            cost, cv2.CV_16U, (window, window), normalize=False, borderType=cv2.BORDER_REPLICATE
        ).astype(np.int32)

    best = np.array(maps[0], dtype=np.float32)
    bar = np.maximum(box_cost(best), handicap) - handicap
    for c in cands[1:]:
        cand = value(c)
        box = box_cost(cand) + c[4]
        take = box < bar
        np.copyto(best, cand, where=take)
        np.minimum(bar, box, out=bar)
    return best


def block_match(
    c_ref: np.ndarray,
    c_other: np.ndarray,
    dmin: int,
    dmax: int,
    window: int = MATCH_WINDOW,
    dead: int = 0,
    engine: str = "numba",
    c_other_odd: np.ndarray | None = None,
) -> np.ndarray:
    """Winner-take-all disparity ``(H, W)`` float32 px of the reference view over ``[dmin,
    dmax]``: per pixel the candidate whose :func:`census` cost, summed over a ``window`` box, is
    lowest (ties: the smaller candidate). A match outside the other view, or in its first ``dead``
    columns, costs ``OUTSIDE_BITS`` a pixel. Candidates are the integers, or with
    ``c_other_odd`` (the other view's signatures half a pixel to the left: its image at ``x -
    0.5``, :func:`_odd_phase`) the half steps ``dmin, dmin + 0.5, ..., dmax``. ``engine``:
    ``"numba"`` (:func:`.propagation_kernel.block_match_kernel`) or ``"numpy"`` (the reference,
    one candidate at a time over the whole image); the results are identical."""
    if c_ref.shape != c_other.shape or (c_other_odd is not None and c_other_odd.shape != c_ref.shape):
        raise ValueError(f"signatures {c_ref.shape} and {c_other.shape} differ")
    if dmin > dmax:
        raise ValueError(f"empty range {dmin}..{dmax}")
    if window < 1 or window % 2 == 0:
        raise ValueError(f"window must be odd and >= 1, got {window}")
    ref = np.ascontiguousarray(c_ref, dtype=np.int32)
    phases = (c_other,) if c_other_odd is None else (c_other, c_other_odd)
    others = _with_dead(phases, dead)  # (P, H, W): one copy
    umin, umax = len(phases) * int(dmin), len(phases) * int(dmax)
    if engine == "numba":
        return block_match_kernel(ref, others, umin, umax, window, OUTSIDE_BITS)
    if engine != "numpy":
        raise ValueError(f"engine must be 'numba' or 'numpy', got {engine!r}")
    return _block_match_numpy(ref, others, umin, umax, window)


def _block_match_numpy(ref: np.ndarray, others: np.ndarray, umin: int, umax: int, window: int) -> np.ndarray:
    """:func:`block_match`, one candidate disparity at a time over the whole image (XOR, bit
    count, box filter, compare); ``others`` and the candidates as in
    :func:`.propagation_kernel.block_match_kernel`."""
    h, w = ref.shape
    phases = others.shape[0]
    best = np.full((h, w), np.iinfo(np.uint16).max, np.uint16)  # box costs <= 24 * window^2
    arg = np.zeros((h, w), np.float32)
    cost = np.empty((h, w), np.uint8)
    for u in range(umin, umax + 1):
        d, other = u // phases, others[u % phases]  # whole px of the shift, the phase it reads
        cost.fill(OUTSIDE_BITS)
        lo, hi = max(d, 0), min(w + d, w)  # reference columns x whose match x - d is in the view
        if lo < hi:
            sig = other[:, lo - d : hi - d]
            part = np.bitwise_count(np.bitwise_xor(ref[:, lo:hi], sig).view(np.uint32))
            np.copyto(part, np.uint8(OUTSIDE_BITS), where=sig == -1)
            cost[:, lo:hi] = part
        box = cv2.boxFilter(
            cost, cv2.CV_16U, (window, window), normalize=False, borderType=cv2.BORDER_REPLICATE
        )
        take = box < best
        np.copyto(best, box, where=take)
        arg[take] = np.float32(u) / np.float32(phases)
    return arg


def _odd_phase(grey: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """:func:`census` of the full-resolution ``grey`` moved one px to the right and resized to
    ``size`` (``(w, h)``, area): at half resolution, the view half a pixel to the left of its own
    half image (column ``j`` covers columns ``2j - 1, 2j`` where the half image covers ``2j,
    2j + 1``)."""
    moved = np.empty_like(grey, dtype=np.float32)
    moved[:, 1:] = grey[:, :-1]
    moved[:, 0] = grey[:, 0]
    return census(cv2.resize(moved, size, interpolation=cv2.INTER_AREA))


def _matched_seeds(
    greys: tuple[np.ndarray, np.ndarray],
    sigs: _Signatures,
    dmin: int,
    dmax: int,
    margins: tuple[int, int],
    engine: str = "numba",
    odd: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`block_match` maps of both views (the right one as the mirrored problem) at the
    resolution of ``greys`` and their signatures ``sigs``, NaN where the two disagree by more
    than ``MATCH_LR_TOL`` and where the image is flatter than ``MATCH_MIN_STD`` over the box.
    ``odd``: the other views' odd phases (:func:`_odd_phase` of the right view and of the mirrored
    left one): candidates in half steps."""
    odd_r, odd_ml = (None, None) if odd is None else odd
    match = partial(block_match, dmin=dmin, dmax=dmax, window=MATCH_WINDOW, engine=engine)
    mirrored = sigs.mirrored_right, sigs.mirrored_left
    m_l, m_r = in_parallel(
        lambda: match(sigs.left, sigs.right, dead=margins[1], c_other_odd=odd_r),
        lambda: match(*mirrored, dead=margins[0], c_other_odd=odd_ml),
    )
    m_r = np.ascontiguousarray(m_r[:, ::-1])
    ok_l, ok_r = lr_check(m_l, m_r, MATCH_LR_TOL)
    box = (MATCH_WINDOW, MATCH_WINDOW)
    out = []
    for m, ok, g in ((m_l, ok_l, greys[0]), (m_r, ok_r, greys[1])):
        var = cv2.blur(g * g, box) - np.square(cv2.blur(g, box))
        out.append(np.where(ok & (var >= MATCH_MIN_STD**2), m, np.nan).astype(np.float32))
    return out[0], out[1]


class _Signatures(NamedTuple):
    """:func:`census` of both views, and mirrored (the right view's problem: ``flip(right)`` as the
    reference, ``flip(left)`` as the other view; mirroring permutes the census bits of both views
    alike, which leaves every Hamming distance unchanged)."""

    left: np.ndarray
    right: np.ndarray
    mirrored_right: np.ndarray
    mirrored_left: np.ndarray


def _signatures(g_l: np.ndarray, g_r: np.ndarray) -> _Signatures:
    """:func:`census` of both grey views, side by side, and their mirrored copies (made once for
    every step that uses them)."""
    c_l, c_r = in_parallel(lambda: census(g_l), lambda: census(g_r))
    return _Signatures(c_l, c_r, c_r[:, ::-1].copy(), c_l[:, ::-1].copy())


def _both(
    sigs: _Signatures,
    d_l: np.ndarray,
    d_r: np.ndarray,
    fn: Callable[..., np.ndarray],
    margins: tuple[int, int],
    seeds: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``fn(c_ref, c_other, d[, seed], dead=...)`` (:func:`propagate` or :func:`adopt`) on both
    views, ``sigs`` their :func:`_signatures`: the right one as the mirrored problem."""
    # The kernels run one core per call; the two views are independent, so they run side by side
    # (numba, numpy and OpenCV release the GIL).
    extra_l = (seeds[0],) if seeds is not None else ()
    extra_r = (seeds[1][:, ::-1].copy(),) if seeds is not None else ()
    flip = sigs.mirrored_right, sigs.mirrored_left, d_r[:, ::-1].copy(), *extra_r
    left, right = in_parallel(
        lambda: fn(sigs.left, sigs.right, d_l, *extra_l, dead=margins[1]),
        lambda: fn(*flip, dead=margins[0]),
    )
    return left, np.ascontiguousarray(right[:, ::-1])


def _or_own(m: np.ndarray, d: np.ndarray) -> np.ndarray:
    """``m`` with ``d``'s value where ``m`` is NaN (no candidate there: the own value, which
    cannot win)."""
    return np.where(np.isnan(m), d, m).astype(np.float32, copy=False)


def _take_matches(
    sigs: _Signatures,
    d_l: np.ndarray,
    d_r: np.ndarray,
    matched: tuple[np.ndarray, np.ndarray],
    margins: tuple[int, int],
    engine: str,
) -> tuple[np.ndarray, np.ndarray]:
    """Both maps where each pixel takes its block-matching value (``matched``, at the maps'
    resolution, NaN where none) if that matches better by ``MATCH_MARGIN`` bits a pixel."""
    take = partial(adopt, window=SEED_WINDOW, margin=MATCH_MARGIN, engine=engine)
    return _both(sigs, d_l, d_r, take, margins, (_or_own(matched[0], d_l), _or_own(matched[1], d_r)))


def propagate_views(
    left: np.ndarray,
    right: np.ndarray,
    d_left: np.ndarray,
    d_right: np.ndarray,
    half_rounds: int = 3,
    full_rounds: int = 2,
    margins: tuple[int, int] = (0, 0),
    seeds: tuple[np.ndarray, np.ndarray] | None = None,
    engine: str = "numba",
    match_range: tuple[float, float] | None = None,
    prior: tuple[np.ndarray, np.ndarray] | None = None,
    full_match: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """Both maps after ``half_rounds`` rounds at half resolution (``HALF_WINDOW`` boxes, moves of
    ``STEPS_HALF``; only the pixels whose value changed there take the new one, so the others keep
    their sub-pixel detail), then ``full_rounds`` at full resolution (``FULL_WINDOW`` boxes, ``STEPS_FULL``).
    ``left``/``right`` grey ``(H, W)`` views, ``d_left`` left-referenced, ``d_right``
    right-referenced, px. ``margins``: widths of the flat margins (:mod:`.borders`) at the right
    side of the left view and the left side of the right view, where matches count as outside.
    ``seeds``: another left- and right-referenced map (the semi-dense stage's own values, before
    completion) that each pixel may take first, at full resolution, where it matches better
    (:func:`adopt`): completion smooths away thin near structures that stage 1 still saw.
    ``match_range``: ``(dmin, dmax)`` px: first of all, each pixel may take the value of a
    census block matching at half resolution over that range (:func:`block_match` in steps of
    one full-resolution px, both views, left-right checked, textured), where it matches better
    by ``MATCH_MARGIN`` bits a pixel: thin and small structures the 1/4-scale network never
    held (skipped over a span of ``MATCH_MAX_CANDIDATES`` half-resolution px or more: its time
    grows with the span). ``full_match``: before
    that, the same block matching at full resolution (5x5 px boxes) over ``match_range``, taken
    where it matches better by ``MATCH_MARGIN``: sharper depth edges and thinner structures, at
    about 2 s more a 1080p frame on 2 Skylake cores (opt-in). ``prior``: the previous
    frame's left- and right-referenced maps on this frame's pixels (NaN where none,
    :class:`stereo2view.temporal_prior.TemporalPrior`): last, each pixel keeps the prior's value
    unless its new one matches better by ``PRIOR_MARGIN`` bits a pixel (a hysteresis against
    flicker). ``engine``: the choice step's implementation (:func:`_choose`; same result)."""
    for name, a in (("left", left), ("right", right), ("d_left", d_left), ("d_right", d_right)):
        if a.ndim != 2 or a.shape != d_left.shape:
            raise ValueError(f"{name} must be (H, W) like d_left {d_left.shape}, got {a.shape}")
    h, w = d_left.shape
    d_l = np.array(d_left, dtype=np.float32)  # copies: the inputs are never written
    d_r = np.array(d_right, dtype=np.float32)
    for name, pair in (("seeds", seeds), ("prior", prior)):
        if pair is not None and any(x.shape != d_left.shape for x in pair):
            raise ValueError(f"{name} must be (H, W) like d_left {d_left.shape}")
    full_sigs = (
        _signatures(left, right)
        if seeds is not None or prior is not None or full_rounds or match_range is not None
        else None
    )
    size = (w // 2, h // 2)

    def down(a: np.ndarray, interp: int) -> np.ndarray:
        return cv2.resize(np.ascontiguousarray(a, dtype=np.float32), size, interpolation=interp)

    def up(a: np.ndarray) -> np.ndarray:
        return cv2.resize(a, (w, h), interpolation=cv2.INTER_NEAREST)

    half_greys = (
        (down(left, cv2.INTER_AREA), down(right, cv2.INTER_AREA))
        if (half_rounds or match_range is not None) and h >= 16 and w >= 16
        else None
    )
    half_sigs = _signatures(*half_greys) if half_greys is not None else None
    half_margins = (margins[0] // 2, margins[1] // 2)
    span = None if match_range is None else (math.floor(match_range[0] / 2), math.ceil(match_range[1] / 2))
    if full_match and match_range is not None and full_sigs is not None:
        lo, hi = math.floor(match_range[0]), math.ceil(match_range[1])
        if hi - lo < 2 * MATCH_MAX_CANDIDATES:
            matched = _matched_seeds((left, right), full_sigs, lo, hi, margins, engine)
            d_l, d_r = _take_matches(full_sigs, d_l, d_r, matched, margins, engine)
    if (
        span is not None
        and span[1] - span[0] < MATCH_MAX_CANDIDATES
        and half_greys is not None
        and half_sigs is not None
        and full_sigs is not None
    ):
        # In half steps (both phases of the other view): the seeds land on every full-resolution
        # px, not only the even ones, so a scene moved by an odd number of px matches as well.
        odd_r, odd_ml = in_parallel(lambda: _odd_phase(right, size), lambda: _odd_phase(left[:, ::-1], size))
        half_seeds = _matched_seeds(half_greys, half_sigs, *span, half_margins, engine, (odd_r, odd_ml))
        m_l, m_r = (up(2 * m) for m in half_seeds)
        d_l, d_r = _take_matches(full_sigs, d_l, d_r, (m_l, m_r), margins, engine)
    if seeds is not None and full_sigs is not None:
        take_seeds = partial(adopt, window=SEED_WINDOW, margin=MARGIN, engine=engine)
        d_l, d_r = _both(full_sigs, d_l, d_r, take_seeds, margins, seeds)
    if half_rounds and half_sigs is not None:
        old_l, old_r = down(d_l, cv2.INTER_NEAREST) / 2, down(d_r, cv2.INTER_NEAREST) / 2
        new_l, new_r = _both(
            half_sigs,
            old_l,
            old_r,
            partial(
                propagate,
                window=HALF_WINDOW,
                rounds=half_rounds,
                margin=MARGIN,
                steps=STEPS_HALF,
                engine=engine,
            ),
            half_margins,
        )
        for new, old, full in ((new_l, old_l, d_l), (new_r, old_r, d_r)):
            changed = up((new != old).astype(np.uint8)) > 0
            np.copyto(full, up(2 * new), where=changed)
    if full_rounds and full_sigs is not None:
        at_full = partial(
            propagate, window=FULL_WINDOW, rounds=full_rounds, margin=MARGIN, steps=STEPS_FULL, engine=engine
        )
        d_l, d_r = _both(full_sigs, d_l, d_r, at_full, margins)
    if prior is not None and full_sigs is not None:
        # the prior is the own value (its NaNs the new one) and the new map the candidate
        own_l, own_r = _or_own(prior[0], d_l), _or_own(prior[1], d_r)
        take_new = partial(adopt, window=SEED_WINDOW, margin=PRIOR_MARGIN, engine=engine)
        d_l, d_r = _both(full_sigs, own_l, own_r, take_new, margins, (d_l, d_r))
    return d_l, d_r

"""Census hypothesis propagation: signatures, edge repair on a fattened map, offsets corrected by
the steps, both views, bounds."""

import numpy as np
import pytest

from stereo2view.disparity.propagation import N_BITS, census, propagate, propagate_views


def _scene(h=64, w=160, d_bg=2, d_fg=10, x0=60, x1=100, seed=0):
    """Left/right grey views of a textured background at ``d_bg`` and a textured square at ``d_fg``
    (columns ``x0:x1`` of the left view, rows 16:48), and the exact left/right maps."""
    rng = np.random.default_rng(seed)
    bg = rng.random((h, w + 32), dtype=np.float32)
    fg = rng.random((h, w + 32), dtype=np.float32)
    rows = slice(16, 48)
    left = bg[:, :w].copy()
    left[rows, x0:x1] = fg[rows, x0:x1]
    right = np.empty((h, w), np.float32)
    xs = np.arange(w)
    right[:] = bg[:, xs + d_bg]  # right(x) = left(x + d)
    in_fg = (xs + d_fg >= x0) & (xs + d_fg < x1)
    right[rows, in_fg] = fg[rows, (xs + d_fg)[in_fg]]
    d_l = np.full((h, w), float(d_bg), np.float32)
    d_l[rows, x0:x1] = d_fg
    d_r = np.full((h, w), float(d_bg), np.float32)
    d_r[rows, x0 - d_fg : x1 - d_fg] = d_fg
    return left, right, d_l, d_r


BAR_BG, BAR_FG = 3, 14  # px: the background's and the near bar's disparity in _bar_scene


def _bar_scene(seed: int, x0: int, x1: int, h: int = 64, w: int = 192):
    """Grey views of a textured background at ``BAR_BG`` px with a textured near bar at ``BAR_FG``
    px in columns ``x0:x1`` of the left view (all rows), and a flat map of the background's value."""
    rng = np.random.default_rng(seed)
    tex_bg, tex_fg = rng.random((h, w + 32), dtype=np.float32), rng.random((h, w + 32), dtype=np.float32)
    left = tex_bg[:, :w].copy()
    left[:, x0:x1] = tex_fg[:, x0:x1]
    xs = np.arange(w)
    right = tex_bg[:, xs + BAR_BG]
    bar = (xs + BAR_FG >= x0) & (xs + BAR_FG < x1)
    right[:, bar] = tex_fg[:, (xs + BAR_FG)[bar]]
    return left, right, np.full((h, w), float(BAR_BG), np.float32)


def test_census_bits():
    img = np.zeros((5, 5), np.float32)
    assert census(img)[2, 2] == 0  # nothing brighter than the centre
    img[:] = 1.0
    img[2, 2] = 0.0
    assert bin(int(census(img)[2, 2])).count("1") == N_BITS == 24  # every neighbour brighter


def test_the_compiled_census_equals_its_numpy_reference():
    """Ties (an image in eighths), NaN, borders and images narrower than the window."""
    from stereo2view.disparity.propagation import _census_numpy

    rng = np.random.default_rng(5)
    for radius in (1, 2):
        for shape in ((1, 1), (5, 2), (3, 7), (40, 33)):
            g = np.round(rng.uniform(0, 1, shape) * 8).astype(np.float32) / 8
            g[rng.uniform(size=shape) < 0.1] = np.nan
            np.testing.assert_array_equal(census(g, radius), _census_numpy(g, radius))
    with pytest.raises(ValueError, match="31 bits"):
        census(np.zeros((4, 4), np.float32), 3)


def test_fattened_edges_are_repaired_in_both_views():
    left, right, gt_l, gt_r = _scene()
    fat_l, fat_r = gt_l.copy(), gt_r.copy()
    # The square bleeds 8 px into the background on the side where that background is visible in
    # the other view (right of it in the left view, left of it in the right view; the other sides
    # are occlusions, which no photometric cost can settle: the occlusion fill handles them).
    fat_l[16:48, 100:108] = 10.0
    fat_r[16:48, 42:50] = 10.0
    new_l, new_r = propagate_views(left, right, fat_l, fat_r)
    # Repaired beyond the cost window's half-width (2 px) from the true edge; closer, a window
    # that straddles the edge may still prefer the square (the fattening of any window cost).
    band = (slice(18, 46), slice(103, 108))
    band_r = (slice(18, 46), slice(42, 47))
    assert (new_l[band] == 2.0).mean() > 0.9 and (fat_l[band] == 2.0).mean() == 0
    assert (new_r[band_r] == 2.0).mean() > 0.9
    inner = (slice(20, 44), slice(64, 96))
    assert (new_l[inner] == 10.0).all()  # what was right stays


def test_steps_correct_an_offset_no_neighbour_fixes():
    left, right, gt_l, gt_r = _scene(seed=3)
    off_l, off_r = gt_l.copy(), gt_r.copy()
    off_l[16:48, 60:100] = 13.0  # the whole square 3 px too near: every neighbour agrees with it
    off_r[16:48, 50:90] = 13.0
    inner, inner_r = (slice(20, 44), slice(64, 96)), (slice(20, 44), slice(54, 86))
    new_l, new_r = propagate_views(left, right, off_l, off_r)
    assert (new_l[inner] == 10.0).mean() > 0.95 and (new_r[inner_r] == 10.0).mean() > 0.95
    c_l, c_r = census(left), census(right)
    same = propagate(c_l, c_r, off_l, window=7, rounds=2)  # no steps: neighbours only
    assert not (same[inner] == 10.0).any()  # no neighbour holds the right value


def test_without_steps_only_existing_values_and_off_switch():
    left, right, gt_l, gt_r = _scene(seed=1)
    noisy = gt_l + np.random.default_rng(2).normal(0, 0.3, gt_l.shape).astype(np.float32)
    new_l = propagate(census(left), census(right), noisy, window=7, rounds=2)
    assert np.isin(new_l, noisy).all()  # neighbour proposals are values of the map itself
    same_l, same_r = propagate_views(left, right, noisy, gt_r, half_rounds=0, full_rounds=0)
    np.testing.assert_array_equal(same_l, noisy)
    np.testing.assert_array_equal(same_r, gt_r)


def test_shapes_are_checked():
    left, right, d_l, d_r = _scene()
    with pytest.raises(ValueError, match="d_right"):
        propagate_views(left, right, d_l, d_r[:, :-1])


def test_moved_values_need_their_own_margin():
    left, right, gt_l, _ = _scene(seed=3)
    off_l = gt_l.copy()
    off_l[16:48, 60:100] = 11.0  # 1 px too near
    c_l, c_r = census(left), census(right)
    inner = (slice(20, 44), slice(64, 96))
    fixed = propagate(c_l, c_r, off_l, window=5, rounds=1, steps=(1.0,))
    assert (fixed[inner] == 10.0).mean() > 0.95
    held = propagate(c_l, c_r, off_l, window=5, rounds=1, steps=(1.0,), step_margin=30.0)  # > 24 bits
    assert not (held[inner] == 10.0).any()  # only neighbours moved, and none holds 10


def test_matches_in_a_dead_margin_count_as_outside():
    left, right, gt_l, _ = _scene(seed=3)
    off_l = np.full_like(gt_l, 11.0)  # 1 px too near on the square; every neighbour holds the same
    c_l, c_r = census(left), census(right)
    everywhere = propagate(c_l, c_r, off_l, window=5, rounds=1, steps=(1.0,), dead=160)
    np.testing.assert_array_equal(everywhere, off_l)  # no match anywhere: nothing to prefer
    # Dead up to column 70 of the right view: square pixels x < 80 match there at 10 and 11 px.
    part = propagate(c_l, c_r, off_l, window=5, rounds=1, steps=(1.0,), dead=70)
    assert (part[20:44, 64:76] == 11.0).all()  # the step cannot win where both matches are dead
    assert (part[20:44, 84:96] == 10.0).mean() > 0.95  # and does where they are live


def test_a_match_outside_costs_the_bits_the_reference_has_not():
    """Outside the other view a match costs OUTSIDE_BITS (12), what a random match costs."""
    c_ref = np.array([[0, 1, 0xFFFFFF]], np.int32).repeat(3, axis=0)  # 0, 1 and 24 bits set
    d = np.full(c_ref.shape, 100.0, np.float32)  # every match far outside
    cand = np.zeros_like(d)  # a live match with a signature of zero bits: costs popcount(ref)
    # Own value outside (12 bits a pixel) vs a step to 0 px (cost 0/1/24): a 1x1 window, no margin.
    out = propagate(
        c_ref, np.zeros_like(c_ref), d, window=1, rounds=1, margin=0.0, steps=(100.0,), step_margin=0.0
    )
    np.testing.assert_array_equal(out[:, :2], cand[:, :2])  # 0, 1 < 12: the live match wins
    np.testing.assert_array_equal(out[:, 2], d[:, 2])  # 24 > 12: outside stays the cheaper


def test_seeds_bring_back_what_the_map_lost():
    left, right, gt_l, gt_r = _scene(seed=4)
    lost_l, lost_r = np.full_like(gt_l, 2.0), np.full_like(gt_r, 2.0)  # the square smoothed away
    new_l, new_r = propagate_views(left, right, lost_l, lost_r, 0, 0, seeds=(gt_l, gt_r))
    inner, inner_r = (slice(20, 44), slice(64, 96)), (slice(20, 44), slice(54, 86))
    assert (new_l[inner] == 10.0).all() and (new_r[inner_r] == 10.0).all()
    assert (new_l[:, :50] == 2.0).mean() > 0.99  # where the map was right it stays
    wrong = (gt_l + 5.0, gt_r + 5.0)  # seeds that match nowhere are not taken
    kept_l, _ = propagate_views(left, right, gt_l, gt_r, 0, 0, seeds=wrong)
    assert (kept_l == gt_l).mean() > 0.99
    with pytest.raises(ValueError, match="seeds"):
        propagate_views(left, right, gt_l, gt_r, seeds=(gt_l[:-1], gt_r))


@pytest.mark.parametrize("window", [1, 3, 5])
def test_compiled_choice_equals_the_numpy_reference(window):
    """The numba kernel and the whole-map numpy reference choose the same values, bit for bit:
    rounding ties (half-integer matches), dead columns, matches outside the view, shifted
    neighbours at the borders, a second map (the seeds), handicaps."""
    from stereo2view.disparity.propagation import OFFSETS, _choose, _inputs

    rng = np.random.default_rng(window)
    h, w = 41, 67
    c_l = census(rng.random((h, w), dtype=np.float32))
    c_r = census(rng.random((h, w), dtype=np.float32))
    d = (rng.random((h, w)) * 30 - 8).astype(np.float32)
    d[::3] = np.round(d[::3] * 2) / 2  # x - d lands on .5: OpenCV rounds half to even
    seed = d + rng.normal(0, 2, d.shape).astype(np.float32)
    c_ref, other, d = _inputs(c_l, c_r, d, window, dead=5)
    cands = [(0, dx, dy, 0.0, 0) for dx, dy in OFFSETS] + [(1, 0, 0, 0.0, 0)]
    cands += [(0, 0, 0, s * step, 3) for step in (1.0, 2.5) for s in (-1.0, 1.0)]
    maps = np.stack([d, seed])
    for handicap in (0, window * window // 2):
        ref = _choose(c_ref, other, maps, cands, window, handicap, engine="numpy")
        got = _choose(c_ref, other, maps, cands, window, handicap, engine="numba")
        np.testing.assert_array_equal(got, ref)
        assert (ref != d).mean() > 0.2  # the candidates do change the map
    with pytest.raises(ValueError, match="own value"):
        _choose(c_ref, other, maps, cands[1:], window, 0)


@pytest.mark.parametrize(("h", "w"), [(41, 67), (1, 9), (2, 5), (7, 3)])
@pytest.mark.parametrize("window", [1, 3, 5, 7])
def test_compiled_kernels_equal_the_numpy_references_on_any_size(h, w, window):
    """Running column and box sums replicate the borders as OpenCV does, also on frames smaller
    than the box: the choice step and the block matching equal their numpy references."""
    from stereo2view.disparity.propagation import OFFSETS, _choose, _inputs, block_match

    rng = np.random.default_rng(h * 100 + w + window)
    c_l = census(rng.random((h, w), dtype=np.float32))
    c_r = census(rng.random((h, w), dtype=np.float32))
    d = (rng.random((h, w)) * 30 - 8).astype(np.float32)
    c_ref, other, d = _inputs(c_l, c_r, d, window, dead=min(2, w - 1))
    cands = [(0, dx, dy, 0.0, 0) for dx, dy in OFFSETS] + [(0, 0, 0, s, 3) for s in (-1.0, 1.0)]
    ref = _choose(c_ref, other, d[None], cands, window, window, engine="numpy")
    np.testing.assert_array_equal(_choose(c_ref, other, d[None], cands, window, window), ref)
    c_odd = census(rng.random((h, w), dtype=np.float32))  # stands for the other view's odd phase
    for dmin, dmax in ((-4, 16), (-80, -70), (3, 3), (-200, 200)):
        ref = block_match(c_l, c_r, dmin, dmax, window, dead=2, engine="numpy")
        np.testing.assert_array_equal(block_match(c_l, c_r, dmin, dmax, window, dead=2), ref)
        kw = {"dead": 2, "c_other_odd": c_odd}
        ref = block_match(c_l, c_r, dmin, dmax, window, engine="numpy", **kw)
        np.testing.assert_array_equal(block_match(c_l, c_r, dmin, dmax, window, **kw), ref)
        assert set(np.unique(ref * 2) % 1) <= {0.0}  # half steps


def test_block_matching_finds_the_scene_in_both_views():
    from stereo2view.disparity.postprocess import lr_check
    from stereo2view.disparity.propagation import block_match

    left, right, gt_l, gt_r = _scene(seed=6)
    c_l, c_r = census(left), census(right)
    m_l = block_match(c_l, c_r, -4, 16)
    m_r = block_match(c_r[:, ::-1], c_l[:, ::-1], -4, 16)[:, ::-1]
    inner = (slice(20, 44), slice(66, 94))  # the square, away from its edges
    bg = (slice(50, 62), slice(20, 140))  # background rows below it
    assert (m_l[inner] == 10).mean() > 0.95 and (m_l[bg] == 2).mean() > 0.95
    assert (m_r[bg] == 2).mean() > 0.95
    ok, _ = lr_check(m_l, m_r, 1.0)
    assert ok[inner].mean() > 0.95 and ok[bg].mean() > 0.95


@pytest.mark.parametrize("d_fg", [9, 10, -7])
def test_half_resolution_block_matching_lands_on_odd_disparities(d_fg):
    """With the other view's odd phase the half-resolution candidates run in half steps: a square
    at an odd disparity (9 or -7 px) matches at exactly half of it, as an even one (10 px) does;
    in whole half-resolution px its match is a px off."""
    import cv2

    from stereo2view.disparity.propagation import _odd_phase, block_match

    left, right, gt_l, _ = _scene(h=96, w=256, d_bg=2, d_fg=d_fg, x0=80, x1=176, seed=11)
    size = (128, 48)
    half = [census(cv2.resize(v, size, interpolation=cv2.INTER_AREA)) for v in (left, right)]
    phased = block_match(*half, -6, 8, c_other_odd=_odd_phase(right, size))
    whole = block_match(*half, -6, 8)
    inner = (slice(12, 20), slice(48, 80))  # the square's middle at half resolution
    assert (phased[inner] == d_fg / 2).mean() > 0.95
    assert (phased[36:44, 8:120] == 1.0).mean() > 0.95  # the background: 2 px
    if d_fg % 2:
        assert (whole[inner] == d_fg / 2).mean() == 0.0


def test_block_matching_seeds_bring_back_a_structure_the_maps_lack():
    """A near bar 6 px wide that neither input map holds (a 1/4-scale network smooths it away,
    and no neighbour has its value): the half-resolution block matching over the range finds it."""
    x0, x1 = 90, 96
    left, right, flat = _bar_scene(8, x0, x1)
    without, _ = propagate_views(left, right, flat, flat)
    with_bm, _ = propagate_views(left, right, flat, flat, match_range=(-8, 24))
    rows = slice(8, 56)
    assert (np.abs(without[rows, x0 + 1 : x1 - 1] - BAR_FG) < 1).mean() < 0.1
    assert (np.abs(with_bm[rows, x0 + 1 : x1 - 1] - BAR_FG) < 1).mean() > 0.8
    assert (np.abs(with_bm[rows, 20:70] - BAR_BG) < 1).mean() > 0.95  # the background stays


def test_block_matching_leaves_flat_areas_alone():
    """Where the image is flat (sensor noise only), every candidate costs about the same and a
    winner-take-all match is chance: no block-matching seed is offered there."""
    rng = np.random.default_rng(9)
    h, w = 48, 128
    left = (0.5 + rng.normal(0, 0.001, (h, w))).astype(np.float32)
    right = (0.5 + rng.normal(0, 0.001, (h, w))).astype(np.float32)
    flat = np.full((h, w), 4.0, np.float32)
    a, b = propagate_views(left, right, flat, flat, half_rounds=0, full_rounds=0, match_range=(-16, 16))
    np.testing.assert_array_equal(a, flat)
    np.testing.assert_array_equal(b, flat)


def test_a_prior_is_kept_unless_the_new_value_clearly_matches_better():
    """Sub-pixel changes carry no evidence: the previous frame's value stays; a new value that
    fixes a wrong prior wins; where the prior is NaN the new map passes unchanged."""
    left, right, gt_l, gt_r = _scene(seed=5)
    rng = np.random.default_rng(1)
    new_l = gt_l + rng.uniform(-0.3, 0.3, gt_l.shape).astype(np.float32)  # this frame's jitter
    new_r = gt_r + rng.uniform(-0.3, 0.3, gt_r.shape).astype(np.float32)
    kept_l, kept_r = propagate_views(left, right, new_l, new_r, 0, 0, prior=(gt_l, gt_r))
    assert (kept_l == gt_l).mean() > 0.99 and (kept_r == gt_r).mean() > 0.99
    wrong_l = gt_l.copy()
    wrong_l[16:48, 60:100] = 2.0  # the square missing from the prior: the new map brings it
    out_l, _ = propagate_views(left, right, gt_l, gt_r, 0, 0, prior=(wrong_l, gt_r))
    assert (out_l[20:44, 64:96] == 10.0).all()
    none = np.full_like(gt_l, np.nan)
    free_l, free_r = propagate_views(left, right, new_l, new_r, 0, 0, prior=(none, none))
    np.testing.assert_array_equal(free_l, new_l)
    np.testing.assert_array_equal(free_r, new_r)
    with pytest.raises(ValueError, match="prior"):
        propagate_views(left, right, gt_l, gt_r, prior=(gt_l[:-1], gt_r))


def test_full_resolution_block_matching_finds_a_bar_too_thin_for_half_resolution():
    """A near bar 3 px wide: half-resolution boxes (10 px of the image) mix it with its background,
    full-resolution ones (5 px) do not (``full_match``, opt-in)."""
    x0, x1 = 90, 93
    left, right, flat = _bar_scene(10, x0, x1)
    kw = {"half_rounds": 0, "full_rounds": 0, "match_range": (-8, 24)}
    half, _ = propagate_views(left, right, flat, flat, **kw)
    full, _ = propagate_views(left, right, flat, flat, full_match=True, **kw)
    rows = slice(8, 56)
    half_on, full_on = ((np.abs(d[rows, x0:x1] - BAR_FG) < 1).mean() for d in (half, full))
    assert half_on < 0.3 and full_on > 0.7
    assert (np.abs(full[rows, 20:70] - BAR_BG) < 1).mean() > 0.95  # the background stays

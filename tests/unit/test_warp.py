"""Forward warp, blend and hole filling on hand-computed tiny cases."""

import numpy as np
import pytest

from stereo2view.errors import S2VError
from stereo2view.synthesis.blend import blend_warps
from stereo2view.synthesis.holes import fill_holes
from stereo2view.synthesis.warp import forward_warp


def img(h, w, seed=0):
    return np.random.default_rng(seed).uniform(0, 1, (h, w, 3)).astype(np.float32)


@pytest.mark.parametrize(("d", "shift"), [(2.0, 1.0), (-3.0, 1.0), (2.0, -1.0), (4.0, 0.5), (-4.0, -0.5)])
def test_integer_shift_is_exact_roll_with_exposed_border_as_holes(d, shift):
    im = img(3, 10)
    r = forward_warp(im, np.full((3, 10), d, np.float32), shift)
    k = int(round(shift * d))  # pixels move left by k
    expect_holes = np.zeros(10, bool)
    if k > 0:
        expect_holes[10 - k :] = True
    elif k < 0:
        expect_holes[:-k] = True
    assert (r.holes == expect_holes[None, :]).all()
    np.testing.assert_array_equal(r.image[:, ~expect_holes], np.roll(im, -k, axis=1)[:, ~expect_holes])
    assert (r.image[r.holes] == 0).all() and (r.depth_key[~r.holes] == d).all()
    assert r.image.dtype == np.float32 and r.weight.dtype == np.float32


@pytest.mark.parametrize(
    ("d_bg", "d_fg", "fg_cols", "holes"),
    [
        # background stays, the object (source 5, 6) moves to 3, 4 over it and uncovers 5, 6
        (0.0, 2.0, [3, 4], [5, 6]),
        # both negative: background -> x + 3, object -> x + 1 = 6, 7 (nearer, wins over the
        # background from 3, 4); 8, 9 are uncovered, 0..2 are the exposed frame border
        (-3.0, -1.0, [6, 7], [0, 1, 2, 8, 9]),
    ],
)
def test_nearer_pixel_wins_and_disocclusion_is_a_hole(d_bg, d_fg, fg_cols, holes):
    im = img(1, 10)
    d = np.full((1, 10), d_bg, np.float32)
    d[0, 5:7] = d_fg
    r = forward_warp(im, d, 1.0)
    np.testing.assert_array_equal(r.image[0, fg_cols], im[0, 5:7])
    assert (r.depth_key[0, fg_cols] == d_fg).all()
    assert np.nonzero(r.holes[0])[0].tolist() == holes


def test_half_pixel_shift_interpolates_without_cracks():
    im = img(2, 8)
    r = forward_warp(im, np.full((2, 8), 1.0, np.float32), 0.5)  # target x - 0.5
    assert r.holes[:, :7].sum() == 0 and r.holes[:, 7].all()
    np.testing.assert_allclose(r.image[:, :7], 0.5 * (im[:, :7] + im[:, 1:]), atol=1e-6)


def test_stretched_slanted_surface_has_no_cracks():
    d = np.tile(np.linspace(0, 6, 20, dtype=np.float32), (2, 1))  # slope 0.32 px/px
    r = forward_warp(img(2, 20), d, -2.0)  # x + 2 d: stretches by 1.6
    assert not r.holes[:, 0:20].any()


def test_forward_warp_rejects_bad_input():
    with pytest.raises(S2VError):
        forward_warp(img(2, 4), np.full((2, 4), np.nan, np.float32), 0.5)
    with pytest.raises(S2VError):
        forward_warp(img(2, 4), np.zeros((2, 5), np.float32), 0.5)


def test_blend_mixes_agreeing_takes_single_and_nearer():
    h, w = 1, 4
    a, b = np.full((h, w, 3), 0.2, np.float32), np.full((h, w, 3), 0.6, np.float32)
    d = np.zeros((h, w), np.float32)
    one = np.ones((h, w), np.float32)
    lh = np.array([[False, False, True, False]])
    rh = np.array([[False, True, False, False]])
    dr = d.copy()
    dr[0, 3] = 5.0  # the right warp sees something nearer at x=3
    from stereo2view.synthesis.warp import WarpResult

    left = WarpResult(a, one, d, lh)
    right = WarpResult(b, one, dr, rh)
    image, holes, depth = blend_warps(left, right, 0.25, agree_tol=1.0)
    np.testing.assert_allclose(image[0, :, 0], [0.75 * 0.2 + 0.25 * 0.6, 0.2, 0.6, 0.6], atol=1e-6)
    assert not holes.any() and depth[0, 3] == 5.0


def test_fill_holes_from_background_side_never_foreground():
    im = np.zeros((1, 6, 3), np.float32)
    im[0, 0], im[0, 4], im[0, 5] = 0.9, 0.1, 0.1  # foreground 0.9 (d=5) left of a hole, background right
    holes = np.array([[False, True, True, True, False, False]])
    depth = np.array([[5.0, 0, 0, 0, 1.0, 1.0]], np.float32)
    for method in ("background", "inpaint"):
        out = fill_holes(im, holes, depth, method)
        np.testing.assert_allclose(out[0, 1:4], 0.1, atol=2e-3)
        np.testing.assert_array_equal(out[~holes], im[~holes])
    # Runs touching the border take their one neighbour.
    out = fill_holes(im, np.array([[True, False, False, False, False, True]]), depth)
    np.testing.assert_allclose(out[0, [0, 5]], [[0.0] * 3, [0.1] * 3], atol=1e-6)


def test_prepared_warp_matches_forward_warp_for_several_shifts():
    from stereo2view.synthesis.warp import prepare_warp, warp_prepared

    rng = np.random.default_rng(5)
    im = img(6, 40, seed=5)
    d = np.repeat(rng.integers(0, 4, (6, 8)).astype(np.float32) * 2.5, 5, axis=1)  # steps and plateaus
    wt = rng.uniform(0.05, 1, (6, 40)).astype(np.float32)
    prep = prepare_warp(im, d, wt)
    for shift in (0.5, -0.25, 1.25, -1.25):
        a, b = forward_warp(im, d, shift, wt), warp_prepared(prep, shift)
        assert (a.holes == b.holes).all()
        np.testing.assert_array_equal(a.image, b.image)
        assert (b.image[b.holes] == 0).all() and (b.weight[~b.holes] > 0).all()

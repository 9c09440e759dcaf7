"""The colour-guided weighted median at depth edges (``disparity/edge_median.py``)."""

from __future__ import annotations

import numpy as np
import pytest

from stereo2view.disparity.edge_median import edge_weighted_median, edge_weighted_median_views


def _edge_scene(h: int = 40, w: int = 60, colour_edge: int = 30, map_edge: int = 31):
    """A near square's colour edge at column ``colour_edge``, its map fattened to ``map_edge``."""
    rng = np.random.default_rng(0)
    img = np.full((h, w, 3), 0.2, np.float32)
    img[:, :colour_edge] = (0.8, 0.5, 0.3)
    img += rng.normal(0, 0.01, img.shape).astype(np.float32)
    d = np.full((h, w), 4.0, np.float32)
    d[:, :map_edge] = 12.0
    return img, d


@pytest.mark.parametrize(("rim", "radius"), [(1, 3), (2, 5)])
def test_a_fattened_edge_moves_onto_the_colour_edge(rim, radius):
    """A rim narrower than half the window goes back to the background."""
    img, d = _edge_scene(map_edge=30 + rim)
    out = edge_weighted_median(d, img, radius=radius)
    assert (out[:, :30] == 12.0).all()
    assert (out[:, 30:] == 4.0).all()


def test_smooth_slopes_keep_their_sub_pixel_values_and_values_come_from_the_window():
    img, _ = _edge_scene()
    ramp = np.tile(np.linspace(-3.0, 3.0, 60, dtype=np.float32), (40, 1))  # 0.1 px/px: no edge
    np.testing.assert_array_equal(edge_weighted_median(ramp, img, radius=3), ramp)
    rng = np.random.default_rng(1)
    noisy = rng.uniform(-8, 8, (40, 60)).astype(np.float32)
    out = edge_weighted_median(noisy, img, radius=2)
    assert np.isin(out, noisy).all()  # a weighted median picks values, it does not blend


def test_shifting_the_map_shifts_the_result():
    img, d = _edge_scene()
    d[5:9, 40:44] = 20.0  # a small near blob in the background's colour
    a = edge_weighted_median(d, img, radius=3)
    b = edge_weighted_median(d - 50.0, img, radius=3)
    np.testing.assert_array_equal(a - 50.0, b)


def test_both_views_each_guided_by_its_own_image():
    img, d = _edge_scene()
    img_r, d_r = _edge_scene(colour_edge=24, map_edge=25)
    out_l, out_r = edge_weighted_median_views(d, d_r, img, img_r, radius=3)
    np.testing.assert_array_equal(out_l, edge_weighted_median(d, img, radius=3))
    assert (out_r[:, 24:] == 4.0).all() and (out_r[:, :24] == 12.0).all()
    np.testing.assert_array_equal(edge_weighted_median(d, img, radius=0), d)


@pytest.mark.parametrize(
    "args",
    [
        (np.zeros((4, 5), np.float32), np.zeros((4, 6, 3), np.float32)),
        (np.zeros((4, 5), np.float32), np.zeros((4, 5), np.float32)),
    ],
)
def test_mismatched_shapes_are_refused(args):
    with pytest.raises(ValueError, match="need an"):
        edge_weighted_median(*args)


def test_bad_settings_are_refused():
    img, d = _edge_scene()
    with pytest.raises(ValueError, match="radius"):
        edge_weighted_median(d, img, radius=-1)
    with pytest.raises(ValueError, match="sigma"):
        edge_weighted_median(d, img, sigma=0.0)


def test_the_weighted_median_of_every_edge_pixel_matches_a_plain_reference():
    """Random maps with ties (quarter-pixel values) against sort-and-accumulate in numpy; taller
    than the 128-row bands the edge test runs in."""
    rng = np.random.default_rng(2)
    h, w, r, sigma = 150, 20, 2, 0.05
    img = rng.uniform(0, 1, (h, w, 3)).astype(np.float32)
    d = (np.round(rng.uniform(-6, 6, (h, w)) * 4) / 4).astype(np.float32)
    out = edge_weighted_median(d, img, radius=r, sigma=sigma)
    lut = np.exp(-np.linspace(0.0, 3.0, 1024, dtype=np.float32) / np.float32(sigma))
    for y in range(h):
        for x in range(w):
            ys, xs = slice(max(0, y - r), y + r + 1), slice(max(0, x - r), x + r + 1)
            vals = d[ys, xs].ravel()
            if vals.max() - vals.min() <= 2.0:
                assert out[y, x] == d[y, x]
                continue
            dist = np.abs(img[ys, xs] - img[y, x]).sum(-1).ravel()
            wts = lut[np.minimum((dist * np.float32(1023 / 3.0) + 0.5).astype(int), 1023)]
            order = np.argsort(vals, kind="stable")
            acc = np.cumsum(wts[order].astype(np.float64))
            assert out[y, x] == vals[order][np.searchsorted(acc, 0.5 * acc[-1] - 1e-6)]


def test_the_edge_test_in_row_bands_equals_one_pass():
    """Steps of a blocky map at and beside the band boundaries (rows 128, 256) are found."""
    from stereo2view.disparity.edge_median import _edges

    rng = np.random.default_rng(3)
    d = np.kron(rng.integers(0, 3, (75, 10)), np.ones((4, 4))).astype(np.float32) * 1.5  # 300x40
    whole = _edges(d, 3, 2.0, band=10**6)
    assert whole[125:131].any() and not whole.all()
    np.testing.assert_array_equal(_edges(d, 3, 2.0), whole)


def test_nan_inf_and_hdr_guides_give_finite_maps():
    """EXR frames may hold NaN, inf and values above 1: they weigh like very unlike pixels."""
    img, d = _edge_scene()
    img[5:8, 28:33] = np.nan
    img[20, 29:32] = np.inf
    img[30:34, 25:35] *= 40.0
    out = edge_weighted_median(d, img, radius=3)
    assert np.isfinite(out).all() and np.isin(out, d).all()
    assert (out[12:18, 30:] == 4.0).all()  # rows with an ordinary guide as before

"""Preview pictures: shapes, dtype, legends, signed colour mapping, overlays, sheets."""

from __future__ import annotations

import numpy as np
import pytest

from stereo2view import preview as P
from stereo2view.types import Disparity, DisparityRange, StereoPair, View

H, W = 40, 360


def _disp(lo=-20.0, hi=30.0) -> Disparity:
    ramp = np.tile(np.linspace(lo, hi, W, dtype=np.float32), (H, 1))  # (H, W), increasing in x
    conf = np.tile(np.linspace(0, 1, W, dtype=np.float32), (H, 1))
    valid = np.ones((H, W), bool)
    valid[:, :90] = False  # left quarter filled
    drange = DisparityRange(lo, hi)
    return Disparity(ramp, ramp.copy(), conf, valid, conf.copy(), valid.copy(), drange, "test")


def _lut_index(rgb: np.ndarray, lut: np.ndarray) -> np.ndarray:
    """Nearest colour-table entry of each pixel of an (N, 3) array."""
    d = ((rgb[:, None, :].astype(np.int32) - lut[None, :, :].astype(np.int32)) ** 2).sum(-1)  # (N, 256)
    return d.argmin(1)


@pytest.mark.parametrize("cmap", P.CMAPS)
def test_colormap_lut_shape(cmap):
    lut = P.colormap_lut(cmap)
    assert lut.shape == (256, 3) and lut.dtype == np.uint8


def test_unknown_cmap_raises():
    with pytest.raises(ValueError, match="colour map"):
        P.colormap_lut("rainbowish")


def test_auto_cmap_diverging_for_signed_range():
    assert P.pick_cmap(-10, 5) == "diverging"
    assert P.pick_cmap(0, 64) == "viridis"
    assert P.pick_cmap(-40, -5) == "viridis"


@pytest.mark.parametrize(("lo", "hi"), [(-40.0, 15.0), (-10.0, 10.0), (0.0, 64.0)])
def test_signed_colour_mapping_monotonic(lo, hi):
    """Colours along an increasing disparity ramp decode to non-decreasing table positions,
    0 maps to the table centre (near-white) for signed ranges, and both ends differ."""
    cmap = P.pick_cmap(lo, hi)
    lut = P.colormap_lut(cmap)
    d = np.linspace(lo - 5, hi + 5, 200, dtype=np.float32)[None, :]  # beyond the limits: clipped
    idx = _lut_index(P.colorize(d, lo, hi, cmap)[0], lut)
    assert np.all(np.diff(idx) >= 0)
    assert idx[-1] > idx[0]
    if lo < 0 < hi:
        zero = _lut_index(P.colorize(np.zeros((1, 1), np.float32), lo, hi, cmap)[0], lut)[0]
        assert abs(zero - 128) <= 1
        white = P.colorize(np.zeros((1, 1), np.float32), lo, hi, cmap)[0, 0]
        assert white.min() > 230  # zero parallax is near-white
        # one scale for both signs: +-10 px are equally far from the centre
        pm = P.colorize(np.float32([[-10, 10]]), lo, hi, cmap)[0]
        i_neg, i_pos = _lut_index(pm, lut)
        assert abs((128 - i_neg) - (i_pos - 128)) <= 1
        # far is blue, near is red
        far, near = P.colorize(np.float32([[lo, hi]]), lo, hi, cmap)[0].astype(int)
        assert far[2] > far[0] and near[0] > near[2]


def test_nonfinite_is_unknown_colour():
    d = np.float32([[np.nan, np.inf, 1.0]])
    out = P.colorize(d, 0, 2, "viridis")
    assert tuple(out[0, 0]) == P.UNKNOWN_RGB and tuple(out[0, 1]) == P.UNKNOWN_RGB


def test_limits_modes():
    disp = _disp()
    assert P.disparity_limits(disp.left, "range", disp.range) == (-20.0, 30.0)
    lo, hi = P.disparity_limits(disp.left, "percentile", valid=disp.valid)
    assert -20 < lo < hi < 30
    assert lo > disp.left[:, 90].min() - 1  # only valid pixels count
    assert P.disparity_limits(disp.left, (3, 3)) == (2.5, 3.5)
    with pytest.raises(ValueError):
        P.disparity_limits(disp.left, "range")


def test_nice_ticks_include_zero():
    ticks = P.nice_ticks(-23, 31)
    assert 0.0 in ticks and all(-23 <= t <= 31 for t in ticks) and ticks == sorted(ticks)


def test_disparity_preview_has_legend_below():
    disp = _disp()
    img = P.disparity_preview(disp)
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
    assert img.shape[1] == W and img.shape[0] > H + 30  # legend strip under the map
    assert np.array_equal(img[:H], P.colorize(disp.left, -20, 30, "diverging"))
    legend = img[H:]
    assert (legend == 235).all(axis=2).any()  # legend text is drawn
    # the colour bar reproduces the map's colours from far (left) to near (right)
    lut = P.colormap_lut("diverging")
    rows = [r for r in range(legend.shape[0]) if len(np.unique(legend[r, 20:-20], axis=0)) > 50]
    assert rows, "no colour bar row found"
    idx = _lut_index(legend[rows[len(rows) // 2], 20:-20], lut)
    assert np.mean(np.diff(idx) >= 0) > 0.97  # monotonic apart from the zero marker


def test_disparity_preview_array_input_and_downscale():
    d = np.full((100, 800), 5.0, np.float32)
    d[:10] = np.nan
    img = P.disparity_preview(d, limits=(0, 10), max_width=400)
    assert img.shape[1] == 400 and img.shape[0] > 50
    with pytest.raises(ValueError):
        P.disparity_preview(np.zeros((2, 3, 4), np.float32), limits=(0, 1))


def test_small_images_are_padded_for_the_legend():
    d = np.zeros((8, 16), np.float32)
    img = P.disparity_preview(d, limits=(-1, 1))
    assert img.shape[1] >= 320


def test_confidence_preview():
    disp = _disp()
    img = P.confidence_preview(disp)
    assert img.dtype == np.uint8 and img.shape[1] == W and img.shape[0] > H
    assert img[0, 0].max() == 0 and img[0, -1].min() == 255  # grey: 0 black, 1 white


def test_mask_overlay_tints_filled_pixels_only():
    img = np.full((H, W, 3), 0.5, np.float32)
    disp = _disp()
    out = P.mask_overlay(img, disp.valid)
    assert out.dtype == np.uint8 and out.shape[1] == W and out.shape[0] > H
    filled, kept = out[:H, :90].astype(int), out[:H, 90:].astype(int)
    assert (filled[..., 0] - filled[..., 1] > 60).all()  # magenta tint
    assert (kept.max(-1) - kept.min(-1) <= 1).all()  # valid pixels: grey
    with pytest.raises(ValueError):
        P.mask_overlay(img, np.ones((3, 3), bool))


def test_holes_overlay_from_view():
    img = np.full((H, W, 3), 0.2, np.float32)
    holes = np.zeros((H, W), bool)
    holes[5:10, 5:10] = True
    out = P.holes_overlay(View(img, holes, 1.5))
    assert out.shape[1] == W and out.dtype == np.uint8
    assert out[7, 7, 0] > 100 and out[7, 7, 1] < out[7, 7, 0]
    assert tuple(out[20, 200]) == (51, 51, 51)
    with pytest.raises(ValueError):
        P.holes_overlay(img)


def test_contact_sheet_grid_and_labels():
    a = np.zeros((50, 100, 3), np.uint8)
    b = np.full((100, 200, 3), 255, np.uint8)  # scaled to 100 wide, 50 high
    c = np.zeros((30, 100), np.float32)
    sheet = P.contact_sheet([a, b, c], ["a", "b", "c"], cols=2, pad=4)
    assert sheet.dtype == np.uint8 and sheet.shape[1] == 2 * 100 + 3 * 4
    unlabelled = P.contact_sheet([a, b, c], cols=3, pad=4)
    assert unlabelled.shape == (50 + 8, 3 * 100 + 4 * 4, 3)
    with pytest.raises(ValueError):
        P.contact_sheet([a], ["x", "y"])


def test_frame_previews_kinds():
    disp = _disp()
    rng = np.random.default_rng(0)
    pair = StereoPair(rng.random((H, W, 3), dtype=np.float32), rng.random((H, W, 3), dtype=np.float32))
    views = [View(pair.left, np.zeros((H, W), bool), p) for p in (0.0, 1.0)]
    out = P.frame_previews(pair, disp, views)
    assert set(out) == {"disparity", "confidence", "mask", "views", "sheet"}
    assert all(v.dtype == np.uint8 and v.ndim == 3 and v.shape[2] == 3 for v in out.values())
    assert "views" not in P.frame_previews(pair, disp)

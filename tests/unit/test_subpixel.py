"""The sub-pixel polish of dense maps (``disparity/subpixel.py``): parabola fit and range-bilateral."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from stereo2view.disparity.subpixel import polish_views, refine_subpixel, smooth_disparity


def _pair(d_true: np.ndarray, seed: int = 3, blur: float = 0.8):
    """A textured grey left view and the right view that sees it at disparity ``d_true``
    (``x_R = x_L - d``, sampled with the right view's own map: ``R(x) = L(x + d_R(x))``)."""
    h, w = d_true.shape
    rng = np.random.default_rng(seed)
    left = cv2.GaussianBlur(rng.uniform(0, 1, (h, w)).astype(np.float32), (0, 0), blur)
    xs, ys = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    right = cv2.remap(left, xs + d_true, ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    return left, right


@pytest.mark.parametrize("offset", [-0.4, 0.3])
def test_a_map_off_by_a_fraction_comes_back_to_the_truth(offset):
    h, w = 48, 96
    d_true = np.full((h, w), 6.0, np.float32)
    left, right = _pair(d_true)
    out = refine_subpixel(d_true + np.float32(offset), left, right, -1)
    inner = np.abs(out - d_true)[8:-8, 16:-16]
    assert np.median(inner) < 0.05 and inner.max() < abs(offset)


def test_a_slanted_surface_keeps_its_slant():
    """The cost follows the map's own shape, so a slope is refined, not flattened."""
    h, w = 48, 128
    d_true = np.tile(np.linspace(2.0, 10.0, w, dtype=np.float32), (h, 1))  # right-view map
    left, right = _pair(d_true)
    # the right-referenced map of this pair is d_true; refine it from 0.3 px off
    out = refine_subpixel(d_true + np.float32(0.3), right, left, +1)
    assert np.median(np.abs(out - d_true)[8:-8, 16:-16]) < 0.05


def test_moves_are_bounded_and_flat_areas_stay():
    h, w = 40, 80
    rng = np.random.default_rng(0)
    d = rng.uniform(-5, 5, (h, w)).astype(np.float32)
    left, right = _pair(np.zeros((h, w), np.float32))
    out = refine_subpixel(d, left, right, -1, step=0.5)
    assert np.abs(out - d).max() <= 0.5 + 1e-6
    flat = np.full((h, w), 0.5, np.float32)
    np.testing.assert_array_equal(refine_subpixel(d, flat, flat, -1), d)


def test_shift_invariant():
    """Adding ``c`` px to the map and shifting the other view by ``c`` gives the same moves:
    the polish keeps the signed range free."""
    h, w, c = 40, 96, 7
    d_true = np.full((h, w), 3.0, np.float32)
    left, right = _pair(d_true)
    shifted = np.zeros_like(right)
    shifted[:, : w - c] = right[:, c:]  # right view moved c px left: disparities grow by c
    d0 = d_true + np.float32(0.3)
    a = refine_subpixel(d0, left, right, -1)
    b = refine_subpixel(d0 + np.float32(c), left, shifted, -1)
    np.testing.assert_allclose((b - c)[:, 24:-8], a[:, 24:-8], atol=1e-4)


def test_windows_leaving_the_other_view_are_not_moved():
    h, w = 32, 64
    d_true = np.full((h, w), 20.0, np.float32)
    left, right = _pair(d_true)
    d = d_true + np.float32(0.3)
    out = refine_subpixel(d, left, right, -1)
    np.testing.assert_array_equal(out[:, :20], d[:, :20])  # x - d < 0 there


def test_bad_input_is_refused():
    d = np.zeros((8, 8), np.float32)
    g = np.zeros((8, 8), np.float32)
    with pytest.raises(ValueError, match="sign"):
        refine_subpixel(d, g, g, 0)
    with pytest.raises(ValueError, match="finite"):
        refine_subpixel(np.full((8, 8), np.nan, np.float32), g, g, -1)
    with pytest.raises(ValueError, match="does not match"):
        refine_subpixel(d, np.zeros((8, 9), np.float32), g, -1)
    with pytest.raises(ValueError, match="odd window"):
        refine_subpixel(d, g, g, -1, window=4)
    with pytest.raises(ValueError, match="engine"):
        refine_subpixel(d, g, g, -1, engine="cuda")
    with pytest.raises(ValueError, match="sigma"):
        smooth_disparity(d, sigma=0)


def test_smoothing_evens_out_small_noise_and_keeps_depth_edges():
    h, w = 40, 80
    rng = np.random.default_rng(1)
    d = np.full((h, w), 2.0, np.float32)
    d[:, 40:] = 20.0  # a depth edge of 18 px
    noisy = d + rng.uniform(-0.5, 0.5, d.shape).astype(np.float32)
    out = smooth_disparity(noisy)
    assert np.abs(out - d)[:, 5:-5].mean() < 0.5 * np.abs(noisy - d)[:, 5:-5].mean()
    np.testing.assert_allclose(out[:, 36:40], 2.0, atol=0.5)  # no bleeding across the edge
    np.testing.assert_allclose(out[:, 40:44], 20.0, atol=0.5)
    np.testing.assert_allclose(smooth_disparity(noisy + 30.0) - 30.0, out, atol=1e-3)  # shift-invariant


def test_polish_views_runs_both_parts_on_both_maps_and_each_can_be_off():
    h, w = 40, 96
    d_true = np.full((h, w), 5.0, np.float32)
    left, right = _pair(d_true)
    d = d_true + np.float32(0.3)
    both = polish_views(d, d.copy(), left, right)
    fit_l = refine_subpixel(d, left, right, -1)
    np.testing.assert_allclose(both[0], smooth_disparity(fit_l), atol=1e-5)
    np.testing.assert_allclose(both[1], smooth_disparity(refine_subpixel(d, right, left, +1)), atol=1e-5)
    off = polish_views(d, d, None, None, subpixel=False, smooth=0.0)
    np.testing.assert_array_equal(off[0], d)
    with pytest.raises(ValueError, match="smooth"):
        polish_views(d, d, left, right, smooth=-1.0)


@pytest.mark.parametrize("sign", [-1, 1])
@pytest.mark.parametrize("shape", [(37, 83), (7, 7), (5, 40)])  # (5, 40): under the window, the reference
def test_the_compiled_fit_equals_the_opencv_reference(sign, shape):
    """Textured, flat and out-of-view windows, fractional maps of both signs, odd sizes and
    borders: the compiled fit gives the reference's values (to the order of float64 sums)."""
    h, w = shape
    rng = np.random.default_rng(5)
    d_true = np.tile(np.linspace(1.0, 9.0, w, dtype=np.float32), (h, 1))
    left, right = _pair(d_true, seed=2)
    left[:, : w // 4] = 0.5  # a flat band: not moved
    d = (d_true + rng.uniform(-0.6, 0.6, (h, w))).astype(np.float32)
    ref, other = (left, right) if sign == -1 else (right, left)
    a = refine_subpixel(d, ref, other, sign, engine="opencv")
    b = refine_subpixel(d, ref, other, sign)
    np.testing.assert_allclose(b, a, rtol=0, atol=1e-5)
    assert np.mean(a != b) < 1e-3
    if shape == (37, 83):
        assert np.mean(a != d) > 0.1  # the fit moved pixels: the comparison is not vacuous

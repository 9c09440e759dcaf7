"""Left-right check, background filling and confidence (hand-computed tiny cases)."""

import numpy as np
import pytest

from stereo2view.disparity.postprocess import confidence_from_lr, fill_from_background, lr_check

NAN = np.nan


def test_lr_check_constant_disparity_marks_out_of_image():
    d = np.full((2, 8), 3.0, np.float32)
    vl, vr = lr_check(d, d)
    # left x matches x - 3: inside for x >= 3; right x matches x + 3: inside for x <= 4
    assert vl.tolist() == [[False] * 3 + [True] * 5] * 2
    assert vr.tolist() == [[True] * 5 + [False] * 3] * 2


def test_lr_check_negative_disparity():
    d = np.full((1, 6), -2.0, np.float32)
    vl, vr = lr_check(d, d)
    assert vl.tolist() == [[True] * 4 + [False] * 2]
    assert vr.tolist() == [[False] * 2 + [True] * 4]


def test_lr_check_flags_inconsistent_pixel_and_nan():
    dl = np.zeros((1, 6), np.float32)
    dr = np.zeros((1, 6), np.float32)
    dl[0, 2] = 1.0  # looks up dr[1] = 0: error 1 -> valid at tol 1, invalid at tol 0.5
    dl[0, 4] = NAN
    vl, _ = lr_check(dl, dr, tol=0.5)
    assert vl.tolist() == [[True, True, False, True, False, True]]
    assert lr_check(dl, dr, tol=1.0)[0][0, 2]


def test_lr_check_subpixel_lookup_is_linear():
    dr = np.array([[0.0, 2.0, 4.0, 6.0, 8.0, 10.0]], np.float32)
    dl = np.full((1, 6), 2.0, np.float32)
    dl[0, 4] = 3.0  # looks up dr at x = 1.0 -> 2.0 (err 1)
    dl[0, 3] = 1.5  # looks up dr at x = 1.5 -> 3.0 (err 1.5)
    vl, _ = lr_check(dl, dr, tol=1.2)
    assert vl[0, 4] and not vl[0, 3]


def test_the_compiled_lookup_equals_its_numpy_reference():
    """Random maps with NaN, +-inf, half-pixel ties and positions out of the image, both signs."""
    from stereo2view.disparity.postprocess import _lookup_error, _lookup_error_numpy

    rng = np.random.default_rng(0)
    for trial in range(12):
        h, w = rng.integers(1, 30, 2)
        a, b = (rng.uniform(-w, w, (h, w)).astype(np.float32) for _ in range(2))
        if trial % 2:
            a, b = np.round(a * 2) / 2, np.round(b)
        for m in (a, b):
            m[rng.uniform(size=m.shape) < 0.2] = np.nan
            m[rng.uniform(size=m.shape) < 0.03] = np.inf
            m[rng.uniform(size=m.shape) < 0.03] = -np.inf
        for sign in (-1.0, 1.0):
            with np.errstate(invalid="ignore"):
                ref = _lookup_error_numpy(a, b, sign)
            np.testing.assert_array_equal(_lookup_error(a, b, sign), ref)
    a64 = np.array([[0.1 + 1e-12, 1.3, 2.7]])  # float64 maps keep their digits
    np.testing.assert_array_equal(_lookup_error(a64, a64, -1.0), _lookup_error_numpy(a64, a64, -1.0))


def test_lr_check_rejects_bad_input():
    with pytest.raises(ValueError):
        lr_check(np.zeros((2, 3), np.float32), np.zeros((2, 4), np.float32))
    with pytest.raises(ValueError):
        lr_check(np.zeros((2, 3), np.float32), np.zeros((2, 3), np.float32), tol=0)


def test_fill_from_background_takes_farther_side_and_border_neighbour():
    d = np.array([[NAN, 7.0, NAN, NAN, 2.0, NAN, 9.0, NAN]], np.float32)
    out = fill_from_background(d, np.isfinite(d), median_ksize=0)
    assert out.tolist() == [[7.0, 7.0, 2.0, 2.0, 2.0, 2.0, 9.0, 9.0]]


def test_fill_from_background_negative_values_and_empty_rows():
    d = np.full((3, 4), NAN, np.float32)
    d[0] = [-5.0, NAN, -1.0, -1.0]
    d[2] = [-3.0, -3.0, -3.0, -3.0]
    out = fill_from_background(d, np.isfinite(d), median_ksize=0)
    assert out[0].tolist() == [-5.0, -5.0, -1.0, -1.0]  # -5 is farther than -1
    assert out[1].tolist() == [-5.0, -5.0, -3.0, -3.0]  # empty row: column-wise, farther
    assert out.dtype == np.float32


def test_fill_from_background_median_touches_filled_pixels_only():
    rng = np.random.default_rng(0)
    d = rng.uniform(0, 10, (9, 9)).astype(np.float32)
    valid = np.ones_like(d, bool)
    valid[4, 4] = False
    out = fill_from_background(d, valid)
    np.testing.assert_array_equal(out[valid], d[valid])
    assert np.isfinite(out).all()


def test_fill_from_background_all_invalid_gives_zeros():
    d = np.full((2, 3), NAN, np.float32)
    assert (fill_from_background(d, np.zeros((2, 3), bool)) == 0).all()


def test_confidence_range_and_zero_where_invalid():
    d = np.full((2, 8), 3.0, np.float32)
    vl, vr = lr_check(d, d)
    cl, cr = confidence_from_lr(d, d, (vl, vr))
    assert cl.dtype == np.float32 and cl.min() >= 0 and cl.max() <= 1
    assert (cl[~vl] == 0).all() and (cl[vl] == 1).all()
    assert (cr[~vr] == 0).all()

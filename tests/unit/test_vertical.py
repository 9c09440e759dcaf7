"""Vertical misalignment: fitted from sparse matches, undone on the right view, maps moved back."""

from dataclasses import replace

import cv2
import numpy as np
import pytest

from stereo2view.disparity.base import create_backend
from stereo2view.disparity.vertical import (
    MIN_OFFSET,
    RowAlignment,
    RowOffset,
    align_right_view,
    fit_row_offset,
    move_rows,
    resample_rows,
)
from stereo2view.synthetic import synthetic_pair
from stereo2view.types import DisparityRange, StereoPair

W, H = 320, 200
DRANGE = DisparityRange(-24, 24)


def misaligned(pair: StereoPair, offset: RowOffset) -> StereoPair:
    """``pair`` with its right view's rows moved so that the point at right ``(x, y)`` shows at
    ``(x, y + dy)``: ``R2(x, y) = R(x, y - dy(x, y))``."""
    xs, ys = offset.rows(-1)
    right = cv2.remap(pair.right, xs, ys, cv2.INTER_CUBIC, borderMode=cv2.BORDER_REPLICATE)
    return replace(pair, right=right)


@pytest.fixture(scope="module")
def pair_gt():
    return synthetic_pair(W, H, DRANGE, seed=2)


def test_an_affine_row_offset_is_measured_and_undone(pair_gt):
    pair, _ = pair_gt
    truth = RowOffset(0.8, 0.4, -0.3, W, H, 0, 0.0)
    bad = misaligned(pair, truth)
    fit = fit_row_offset([bad])
    assert fit is not None and fit.n >= 100
    assert abs(fit.a - 0.8) < 0.1 and abs(fit.b - 0.4) < 0.15 and abs(fit.c + 0.3) < 0.15
    assert abs(fit.largest - truth.largest) < 0.15
    fixed = align_right_view(bad, fit)
    inner = (slice(8, -8), slice(8, -8))
    err_before = np.abs(bad.right - pair.right)[inner].mean()
    err_after = np.abs(fixed.right - pair.right)[inner].mean()
    assert err_after < 0.35 * err_before and fixed.left is bad.left


def test_rectified_and_featureless_pairs_are_left_alone(pair_gt):
    pair, _ = pair_gt
    fit = fit_row_offset([pair])
    assert fit is not None and fit.largest < MIN_OFFSET
    rows = RowAlignment()
    assert rows.offset_for(pair) is None  # nothing worth a resampling
    flat = np.full((H, W, 3), 0.5, np.float32)
    assert fit_row_offset([StereoPair(flat, flat.copy())]) is None
    with pytest.raises(ValueError, match="no pairs"):
        fit_row_offset([])


def test_rows_move_to_the_aligned_view_and_back():
    offset = RowOffset(2.0, 0.0, 0.0, 8, 10, 0, 0.0)  # whole rows: exact both ways
    m = np.arange(80, dtype=np.float32).reshape(10, 8)
    m[4, 3] = np.nan
    to = move_rows([m], offset, to_aligned=True)[0]
    assert np.array_equal(to[:8], m[2:], equal_nan=True)  # m'(x, y) = m(x, y + 2)
    back = move_rows([to], offset, to_aligned=False)[0]
    assert np.array_equal(back[2:], m[2:], equal_nan=True)
    mask = move_rows([m > 40], offset, to_aligned=True)[0]
    assert mask.dtype == np.bool_ and np.array_equal(mask[:8], (m > 40)[2:])


@pytest.mark.parametrize(("h", "w", "channels"), [(1080, 1920, 3), (37, 53, 3), (5, 7, 0), (3, 4, 1)])
def test_row_resampling_is_opencvs_lanczos_bit_for_bit(h, w, channels):
    """Only rows move, so the compiled 8-row sum equals OpenCV's 8x8 Lanczos remap exactly, at
    the borders (replicated), with an offset, a roll and a scale, a black band included."""
    rng = np.random.default_rng(h + w)
    img = rng.random((h, w, channels) if channels else (h, w), dtype=np.float32)
    img[: h // 4] = 0.0
    for a, b, c in ((0.3, 0.34, -0.9), (-2.6, 0.0, 0.0), (0.49, -1.5, 3.2)):
        off = RowOffset(a=a, b=b, c=c, width=w, height=h, n=100, residual=0.1)
        ref = cv2.remap(img, *off.rows(+1), cv2.INTER_LANCZOS4, borderMode=cv2.BORDER_REPLICATE)
        ref = ref.reshape(img.shape)  # OpenCV drops a single channel's axis; the shape is kept here
        got = resample_rows(img, off)
        assert got.shape == img.shape and got.dtype == np.float32
        # OpenCV's other seven columns weigh 1e-30 of the pixel's own: beside a black band its
        # zeros come out as 1e-30 or so, here as 0; every other value is the same, bit for bit
        tiny = np.abs(ref) < 1e-25
        np.testing.assert_array_equal(got[~tiny], ref[~tiny])
        assert np.abs(got[tiny]).max(initial=0.0) < 1e-25
    with pytest.raises(ValueError, match="does not match"):
        resample_rows(img[1:], off)


def test_a_fixed_offset_is_used_for_every_pair(pair_gt):
    pair, _ = pair_gt
    rows = RowAlignment()
    shift = RowOffset(1.0, 0.0, 0.0, W, H, 99, 0.1)
    rows.fix(shift)
    assert rows.offset_for(pair) is shift  # no fit: the shot's offset
    rows.fix(None)
    assert rows.offset_for(pair) is None
    assert RowAlignment(enabled=False).offset_for(misaligned(pair, shift)) is None


@pytest.mark.parametrize("name", ["learned", "sgbm"])
def test_backends_recover_their_accuracy_on_a_misaligned_pair(pair_gt, name):
    pair, gt = pair_gt
    bad = misaligned(pair, RowOffset(1.2, 0.0, 0.0, W, H, 0, 0.0))
    kw = {"device": "cpu"} if name == "learned" else {}
    aligned = create_backend(name, align_rows=True, **kw)
    plain = create_backend(name, align_rows=False, **kw)

    def bad2(backend, p):
        d = backend.estimate(p, DRANGE)
        assert d.right.shape == d.valid_right.shape == (H, W)
        return float(np.mean(np.abs(d.left - gt) > 2))

    ref = bad2(plain, pair)
    fixed, hurt = bad2(aligned, bad), bad2(plain, bad)
    assert fixed < ref + 0.003 and hurt > fixed + 0.005  # 1.2 px costs accuracy; undone, it does not
    # the right-referenced map comes back on the right view's own pixels
    d_ok, d_fixed = plain.estimate(pair, DRANGE), aligned.estimate(bad, DRANGE)
    assert np.median(np.abs(d_fixed.right - d_ok.right)) < 0.5


def test_matches_that_agree_on_no_field_give_no_offset(pair_gt, monkeypatch):
    import stereo2view.disparity.vertical as vertical

    pair, _ = pair_gt
    rng = np.random.default_rng(0)

    def scattered(g_l, g_r, pl, pr):  # refined offsets all over the place
        return rng.normal(0.0, 2.0, len(pl)).astype(np.float32)

    monkeypatch.setattr(vertical, "_refine", scattered)
    assert fit_row_offset([pair]) is None

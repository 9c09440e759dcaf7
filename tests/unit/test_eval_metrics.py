"""Hand-computed cases for the disparity and image metrics of stereo2view.evaluation."""

import numpy as np
import pytest

from stereo2view.evaluation.image_metrics import luminance, psnr, ssim, ssim_map
from stereo2view.evaluation.metrics import disparity_metrics, region_metrics

NAN = np.nan


def _row(*v):
    return np.array([v], dtype=np.float32)


def test_dense_metrics_by_hand():
    # errors over the 3 GT pixels: 0, 1.5, 6 (the NaN GT pixel is not scored)
    m = disparity_metrics(_row(1, 2, 3, 10), _row(1, 0.5, NAN, 4))
    assert m["npx"] == 3 and m["density"] == 100.0
    assert m["epe"] == pytest.approx(2.5)
    assert m["bad1"] == pytest.approx(200 / 3)
    assert m["bad2"] == pytest.approx(100 / 3)
    assert m["bad3"] == pytest.approx(100 / 3)
    assert m["d1"] == pytest.approx(100 / 3)


def test_bad_is_strictly_greater_and_d1_needs_five_percent():
    # |err| = 2 exactly is not bad-2; |err| = 4 at GT 100 is bad-3 but not D1 (4 < 5 % of 100)
    m = disparity_metrics(_row(12, 104), _row(10, 100))
    assert m["bad2"] == pytest.approx(50.0)
    assert m["bad3"] == pytest.approx(50.0)
    assert m["d1"] == 0.0


def test_semi_dense_scores_valid_pixels_and_reports_density():
    pred, gt = _row(1, 2, 3, 10), _row(1, 0.5, NAN, 4)
    valid = np.array([[True, False, True, True]])
    m = disparity_metrics(pred, gt, valid=valid)
    assert m["npx"] == 2 and m["density"] == pytest.approx(200 / 3)
    assert m["epe"] == pytest.approx(3.0) and m["bad1"] == pytest.approx(50.0)
    # non-finite predictions are never covered
    m = disparity_metrics(_row(1, NAN, 3, 10), gt)
    assert m["density"] == pytest.approx(200 / 3)


def test_region_metrics_noc_and_empty():
    pred, gt = _row(1, 2, 3, 10), _row(1, 0.5, NAN, 4)
    nocc = np.array([[True, True, True, False]])
    r = region_metrics(pred, gt, nocc)
    assert r["noc"]["npx"] == 2 and r["noc"]["epe"] == pytest.approx(0.75)
    assert "noc" not in region_metrics(pred, gt)
    empty = disparity_metrics(pred, np.full_like(gt, NAN))
    assert np.isnan(empty["epe"]) and np.isnan(empty["density"]) and empty["npx"] == 0


def test_metrics_reject_bad_shapes():
    with pytest.raises(ValueError):
        disparity_metrics(np.zeros((2, 3), np.float32), np.zeros((3, 2), np.float32))
    with pytest.raises(ValueError):
        disparity_metrics(np.zeros((2, 3), np.float32), np.zeros((2, 3), np.float32), valid=np.ones((2, 3)))


def test_psnr_by_hand():
    a = np.zeros((4, 5, 3), np.float32)
    b = np.full((4, 5, 3), 0.1, np.float32)
    assert psnr(a, b) == pytest.approx(20.0, abs=1e-5)
    assert psnr(a, a) == float("inf")
    mask = np.zeros((4, 5), bool)
    mask[0, 0] = True
    c = b.copy()
    c[1:] = 0.0
    assert psnr(a, c, mask) == pytest.approx(20.0, abs=1e-5)


def test_ssim_identity_and_skimage_interior():
    rng = np.random.default_rng(1)
    a = rng.random((32, 40, 3)).astype(np.float32)
    b = np.clip(a + 0.1 * rng.standard_normal(a.shape), 0, 1).astype(np.float32)
    assert ssim(a, a) == pytest.approx(1.0)
    skm = pytest.importorskip("skimage.metrics")
    ref = skm.structural_similarity(
        luminance(a),
        luminance(b),
        gaussian_weights=True,
        sigma=1.5,
        use_sample_covariance=False,
        data_range=1.0,
    )
    assert ssim_map(a, b)[5:-5, 5:-5].mean() == pytest.approx(ref, abs=1e-9)

"""View-synthesis scoring: visibility mask, GT disparity packing, dissolve baseline, DEV smoke run."""

import numpy as np
import pytest

from stereo2view.evaluation.datasets import EvalSample, dataset_available
from stereo2view.evaluation.view_eval import dissolve, evaluate_views, gt_disparity, visible_in_both
from stereo2view.types import DisparityRange, StereoPair


def _sample(h=6, w=10, d=2.0):
    rng = np.random.default_rng(0)
    left = rng.random((h, w, 3), dtype=np.float32)
    right = rng.random((h, w, 3), dtype=np.float32)
    gt = np.full((h, w), d, np.float32)
    gt[0, 0] = np.nan
    nocc = np.isfinite(gt)
    return EvalSample("t", "toy", StereoPair(left, right), gt, nocc, DisparityRange(0, 4), gt_right=gt.copy())


def test_visible_in_both_follows_the_gt_shift():
    s = _sample()
    s.nocc[2, 5] = False  # occluded in the right view
    both = visible_in_both(s, 0.5)  # every left pixel moves 1 px to the left
    assert not both[:, -1].any()  # nothing lands on the last column
    assert not both[2, 4]  # where the occluded pixel lands
    assert both[0, 0]  # left (0, 0) has no GT, but (0, 1) lands here
    assert both[:, :-1].sum() == 6 * 9 - 1


def test_gt_disparity_is_dense_and_marks_unknown():
    disp = gt_disparity(_sample())
    assert np.isfinite(disp.left).all() and disp.left[0, 0] == pytest.approx(2.0)
    assert not disp.valid[0, 0] and disp.valid[1:].all() and disp.backend == "gt"


def test_dissolve_endpoints_and_clip():
    s = _sample()
    np.testing.assert_allclose(dissolve(s, 0.0).image, s.pair.left)
    np.testing.assert_allclose(dissolve(s, 1.0).image, s.pair.right)
    ext = dissolve(s, 1.25).image
    assert ext.min() >= 0.0 and ext.max() <= 1.0 and ext.dtype == np.float32


def test_middlebury2006_gt_beats_dissolve():
    if not dataset_available("middlebury2006"):
        pytest.skip("middlebury2006 DEV data not found")
    r = evaluate_views("middlebury2006", ("gt", "dissolve"), (0.5,), samples=("Cloth1",))
    gt, dis = r["mean"]["gt"]["0.5"], r["mean"]["dissolve"]["0.5"]
    assert gt["psnr"] > dis["psnr"] + 10 and gt["ssim_both"] > gt["ssim"] - 0.01
    assert 50 < gt["both_px"] < 100

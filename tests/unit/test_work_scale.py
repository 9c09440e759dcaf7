"""Estimating at a working resolution below the input's (``work_scale``, ``work_pixels``)."""

import numpy as np
import pytest

from stereo2view.config import build_config
from stereo2view.disparity.base import create_backend
from stereo2view.disparity.work_scale import (
    downscale_prior,
    downscale_range,
    upscale_map,
    work_scale_for,
    work_size,
)
from stereo2view.synthetic import synthetic_pair
from stereo2view.temporal_prior import TemporalPrior
from stereo2view.types import DisparityRange


def test_the_pixel_cap_sets_the_scale_and_small_frames_stay_as_they_are():
    assert work_scale_for(1080, 1920, 1.0, 960 * 540) == pytest.approx(0.5)
    assert work_size(1080, 1920, 0.5) == (540, 960)
    assert work_scale_for(375, 1242, 1.0, 960 * 540) == 1.0  # under the cap: native
    assert work_scale_for(1080, 1920, 0.25, 960 * 540) == 0.25  # the smaller of the two
    assert work_scale_for(1080, 1920) == 1.0  # no cap by default
    assert work_size(40, 40, 0.1) == (32, 32)  # never below the smallest working side
    for bad in ((0.0, 0), (1.5, 0), (1.0, -1), (1.0, 2.5)):
        with pytest.raises(ValueError):
            work_scale_for(100, 100, *bad)


def test_disparities_scale_with_the_width_both_ways():
    assert downscale_range(DisparityRange(-101, 99), 0.5) == DisparityRange(-51, 50)  # outwards
    d = np.array([[-8.0, 4.0], [np.nan, 2.0]], np.float32)
    up = upscale_map(d, 4, 4, 0.5)
    assert up.shape == (4, 4) and up[0, 0] == -16.0 and up[0, 3] == 8.0 and np.isnan(up[3, 0])
    mask = upscale_map(np.array([[True, False]]), 2, 4)
    assert mask.dtype == np.bool_ and mask[:, :2].all() and not mask[:, 2:].any()
    prior = downscale_prior(
        TemporalPrior(np.full((4, 4), -16.0, np.float32), np.full((4, 4), np.nan, np.float32)), 2, 2, 0.5
    )
    assert prior.shape == (2, 2) and (prior.left == -8.0).all() and np.isnan(prior.right).all()


@pytest.fixture(scope="module")
def pair_and_gt():
    drange = DisparityRange(-24, 24)
    return synthetic_pair(256, 160, drange, seed=5), drange


def test_half_scale_maps_are_at_input_resolution_in_input_px(pair_and_gt):
    (pair, gt), drange = pair_and_gt
    native = create_backend("learned", device="cpu").estimate(pair, drange)
    half_backend = create_backend("learned", device="cpu", work_scale=0.5)
    half, carry = half_backend.estimate_with_carry(pair, drange)
    assert (
        half.left.shape == half.right.shape == half.valid.shape == half.confidence_right.shape == (160, 256)
    )
    assert carry.shape == (160, 256) and half.range == drange
    assert np.isfinite(half.left).all() and half.left.min() >= -24 and half.left.max() <= 24
    bad2 = [float(np.mean(np.abs(d - gt) > 2)) for d in (native.left, half.left)]
    assert bad2[1] < 0.08 and bad2[1] < 2 * bad2[0] + 0.02  # coarser, not wrong: input px, same sign
    assert np.median(np.abs(half.right - native.right)) < 0.5
    # A prior of the input's size goes down with the pair (and is used).
    again = half_backend.estimate(pair, drange, prior=carry)
    assert np.median(np.abs(again.left - half.left)) < 0.5


def test_work_pixels_leave_a_frame_under_the_cap_bit_for_bit(pair_and_gt):
    (pair, _), drange = pair_and_gt
    native = create_backend("learned", device="cpu").estimate(pair, drange)
    capped = create_backend("learned", device="cpu", work_pixels=256 * 160).estimate(pair, drange)
    assert np.array_equal(native.left, capped.left) and np.array_equal(native.right, capped.right)


def test_the_fast_preset_caps_the_working_frame(tmp_path):
    cfg = build_config([tmp_path / "in.mp4"], {}, preset="fast")
    assert cfg.disparity.model == "learned" and cfg.disparity.options["work_pixels"] == 960 * 540
    with pytest.raises(ValueError, match="work scale"):
        create_backend("learned", device="cpu", work_scale=0.0)

"""SGBM backend: signed ranges, right-referenced sign, range padding, real data (skips if absent)."""

import cv2
import numpy as np
import pytest

from stereo2view.disparity.base import create_backend, list_backends
from stereo2view.disparity.sgbm import SGBMBackend
from stereo2view.errors import S2VError
from stereo2view.types import DisparityRange, StereoPair

H, W = 48, 128


def texture(seed: int, width: int) -> np.ndarray:
    """(H, width, 3) float32 textured noise in [0, 1] (blurred so SGBM has structure to match)."""
    rng = np.random.default_rng(seed)
    t = cv2.GaussianBlur(rng.uniform(0, 1, (H, width, 3)).astype(np.float32), (0, 0), 1.0)
    return (t - t.min()) / (t.max() - t.min())


def layered_pair(d_bg: int, d_fg: int | None, box=(40, 88)):
    """Left/right views and GT maps of a background plane at d_bg with a foreground box at d_fg.

    The textures are indexed by left-view column: x_L = x_R + d.
    """
    pad = 200
    bg, fg = texture(1, W + 2 * pad), texture(2, W + 2 * pad)
    x = np.arange(W)
    a, b = box
    in_fg_l = (x >= a) & (x < b) if d_fg is not None else np.zeros(W, bool)
    left = np.where(in_fg_l[None, :, None], fg[:, x + pad], bg[:, x + pad])
    gt_l = np.where(in_fg_l, d_fg if d_fg is not None else 0, d_bg).astype(np.float32)
    right = bg[:, x + d_bg + pad].copy()
    gt_r = np.full(W, d_bg, np.float32)
    if d_fg is not None:
        in_fg_r = (x >= a - d_fg) & (x < b - d_fg)
        right[:, in_fg_r] = fg[:, x[in_fg_r] + d_fg + pad]
        gt_r[in_fg_r] = d_fg
    pair = StereoPair(left.astype(np.float32), right.astype(np.float32))
    return pair, np.broadcast_to(gt_l, (H, W)), np.broadcast_to(gt_r, (H, W))


def check(disp, gt_l, gt_r, min_valid=0.5):
    for d, valid, gt in ((disp.left, disp.valid, gt_l), (disp.right, disp.valid_right, gt_r)):
        assert valid.mean() > min_valid
        err = np.abs(d - gt)[valid]
        assert np.percentile(err, 99) <= 1.0, f"99th percentile error {np.percentile(err, 99):.2f}"


def test_registered():
    assert "sgbm" in list_backends()
    b = create_backend("sgbm")
    assert b.name == "sgbm" and b.version.startswith("opencv-")


@pytest.mark.parametrize(("d", "rng"), [(7, (-16, 16)), (-9, (-16, 16)), (-30, (-45.5, -3.2)), (25, (3, 37))])
def test_constant_disparity_any_signed_range(d, rng):
    pair, gt_l, gt_r = layered_pair(d, None)
    disp = SGBMBackend().estimate(pair, DisparityRange(*rng))
    check(disp, gt_l, gt_r)
    assert disp.left.dtype == np.float32 and disp.left.shape == (H, W)
    assert np.isfinite(disp.left).all() and np.isfinite(disp.right).all()
    # Left pixels whose match falls outside the right view cannot be valid.
    if d > 0:
        assert not disp.valid[:, : d - 1].any()
    else:
        assert not disp.valid[:, W + d + 1 :].any()
        assert not disp.valid_right[:, : -d - 1].any()


@pytest.mark.parametrize(("d_bg", "d_fg"), [(-6, 5), (2, 12)])
def test_two_layer_scene_and_right_map_sign(d_bg, d_fg):
    pair, gt_l, gt_r = layered_pair(d_bg, d_fg)
    disp = SGBMBackend().estimate(pair, DisparityRange(-20, 20))
    check(disp, gt_l, gt_r)
    # The right map holds the same signed value as the left map for the same point.
    assert np.median(disp.right[:, 50:70][disp.valid_right[:, 50:70]]) == pytest.approx(d_fg, abs=0.5)


def test_wide_range_is_padded_not_cropped():
    pair, gt_l, gt_r = layered_pair(-4, 6)
    disp = SGBMBackend().estimate(pair, DisparityRange(-100, 100))
    check(disp, gt_l, gt_r, min_valid=0.4)
    # OpenCV alone would answer nothing in the first minDisparity + numDisparities columns.
    assert disp.valid[:, 10:30].mean() > 0.5


def test_downscale_returns_input_resolution_pixels():
    pair, gt_l, gt_r = layered_pair(8, None)
    disp = SGBMBackend(downscale=2).estimate(pair, DisparityRange(0, 16))
    assert disp.left.shape == (H, W)
    assert np.median(disp.left[disp.valid]) == pytest.approx(8, abs=1.0)


def test_range_wider_than_image_and_bad_settings_raise():
    pair, _, _ = layered_pair(0, None)
    with pytest.raises(S2VError):
        SGBMBackend().estimate(pair, DisparityRange(-200, 10))
    with pytest.raises(S2VError):
        SGBMBackend(block_size=4)


def test_edge_median_is_an_option_off_by_default():
    """``--model-option edge_median=3``: the filled maps through the colour-guided median at depth
    edges, each guided by its own view; the default (the baseline) leaves them as they are."""
    from stereo2view.disparity.edge_median import edge_weighted_median

    pair, _, _ = layered_pair(-4, 6)
    plain = SGBMBackend().estimate(pair, DisparityRange(-20, 20))
    filtered = SGBMBackend(edge_median=3).estimate(pair, DisparityRange(-20, 20))
    assert SGBMBackend().edge_median == 0
    np.testing.assert_array_equal(filtered.left, edge_weighted_median(plain.left, pair.left, 3))
    np.testing.assert_array_equal(filtered.right, edge_weighted_median(plain.right, pair.right, 3))
    assert not np.array_equal(filtered.left, plain.left)
    np.testing.assert_array_equal(filtered.valid, plain.valid)
    with pytest.raises(S2VError, match="edge_median"):
        SGBMBackend(edge_median=-1)


@pytest.mark.slow
def test_middlebury_aloe_bad2(dev_data):
    aloe = dev_data("middlebury2006_third/Aloe")

    def rgb(name):
        return np.ascontiguousarray(cv2.imread(str(aloe / name))[:, :, ::-1], dtype=np.float32) / 255

    pair = StereoPair(rgb("view1.png"), rgb("view5.png"))
    gt = cv2.imread(str(aloe / "disp1.png"), cv2.IMREAD_GRAYSCALE).astype(np.float32) / 3.0
    disp = SGBMBackend().estimate(pair, DisparityRange(0, 96))
    known = gt > 0
    bad2_dense = float((np.abs(disp.left - gt)[known] > 2).mean())
    bad2_valid = float((np.abs(disp.left - gt)[known & disp.valid] > 2).mean())
    assert bad2_dense < 0.15 and bad2_valid < 0.06 and disp.valid.mean() > 0.7


def test_the_sub_pixel_polish_is_an_option_off_by_default():
    """``--model-option subpixel=true smooth=3``: the filled maps through the learned chain's
    sub-pixel polish, kept within the range; the default (the baseline) leaves them as they are."""
    from stereo2view.disparity.propagation import channel_mean
    from stereo2view.disparity.subpixel import polish_views

    pair, _, _ = layered_pair(-4, 6)
    r = DisparityRange(-20, 20)
    plain = SGBMBackend().estimate(pair, r)
    polished = SGBMBackend(subpixel=True, smooth=3.0).estimate(pair, r)
    assert not SGBMBackend().subpixel and SGBMBackend().smooth == 0.0
    greys = channel_mean(pair.left), channel_mean(pair.right)
    want = polish_views(plain.left, plain.right, *greys, True, 3.0)
    np.testing.assert_array_equal(polished.left, np.clip(want[0], r.dmin, r.dmax))
    np.testing.assert_array_equal(polished.right, np.clip(want[1], r.dmin, r.dmax))
    assert not np.array_equal(polished.left, plain.left)
    np.testing.assert_array_equal(polished.valid, plain.valid)
    with pytest.raises(S2VError, match="smooth"):
        SGBMBackend(smooth=-1)

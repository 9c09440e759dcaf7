"""Evaluation readers: PFM, GT decoding, derived occlusion masks, and the DEV datasets' conventions."""

import numpy as np
import pytest

from stereo2view.evaluation.datasets import (
    DATASETS,
    DatasetSpec,
    data_root,
    dataset_available,
    decode_gt,
    gt_nonoccluded,
    iter_samples,
)
from stereo2view.evaluation.readers import read_pfm


def _write_pfm(path, arr, little=True, header_pad=b""):
    h, w = arr.shape
    scale = b"-1.0" if little else b"1.0"
    body = np.ascontiguousarray(arr[::-1]).astype("<f4" if little else ">f4").tobytes()
    path.write_bytes(b"Pf" + header_pad + b"\n%d %d" % (w, h) + header_pad + b"\n" + scale + b"\n" + body)


@pytest.mark.parametrize("little,pad", [(True, b""), (False, b" ")])
def test_pfm_rows_are_flipped_and_byte_order_read(tmp_path, little, pad):
    arr = np.array([[1, 2, 3], [4, np.inf, 6]], np.float32)  # row 0 = top
    _write_pfm(tmp_path / "d.pfm", arr, little, pad)
    np.testing.assert_array_equal(read_pfm(tmp_path / "d.pfm"), arr)


def test_decode_gt_rules():
    raw = np.array([[0, 3, np.inf]], np.float32)
    spec = DatasetSpec("x", "x", (), scale=1 / 3, invalid="zero")
    d = decode_gt(raw, spec)
    assert np.isnan(d[0, 0]) and d[0, 1] == pytest.approx(1.0) and np.isnan(d[0, 2])
    d = decode_gt(raw, DatasetSpec("x", "x", (), invalid="inf"))
    np.testing.assert_array_equal(d[0, :2], [0, 3])
    assert np.isnan(d[0, 2])


def test_gt_nonoccluded_by_hand():
    # Foreground (d=3) at left x=3,4 lands on x_R=0,1 and hides the background that left x=1,2
    # (d=1) would see there; x=0 matches outside the image; x=5 (d=1) matches x_R=4.
    gt_l = np.array([[1, 1, 1, 3, 3, 1]], np.float32)
    gt_r = np.array([[3, 3, 1, 1, 1, np.nan]], np.float32)
    ok = gt_nonoccluded(gt_l, gt_r)
    np.testing.assert_array_equal(ok[0], [False, False, False, True, True, True])


def test_data_root_env(monkeypatch, tmp_path):
    monkeypatch.setenv("STEREO2VIEW_DATA", str(tmp_path))
    assert data_root() == tmp_path
    assert not dataset_available("motorcycle")


# GT density and max from each MANIFEST.md (first sample).
MANIFEST = {
    "middlebury2006": (0.971, 70.3),
    "middlebury2003": (0.968, 55.0),
    "middlebury2014q": (0.979, 62.9),
    "kitti2015": (0.118, 65.7),
    "sceneflow": (1.0, 130.4),
    "motorcycle": (0.927, 59.9),
}


@pytest.mark.parametrize("name", list(DATASETS))
def test_dev_dataset_convention(name):
    if not dataset_available(name):
        pytest.skip(f"{name} not under {data_root()}")
    s = next(iter_samples(name))
    h, w = s.gt.shape
    assert s.pair.left.shape == (h, w, 3) and s.pair.left.dtype == np.float32
    density, dmax = MANIFEST[name]
    assert np.isfinite(s.gt).mean() == pytest.approx(density, abs=0.002)
    assert np.nanmax(s.gt) == pytest.approx(dmax, abs=0.1)
    assert s.default_range.dmin == 0 and s.default_range.dmax > dmax
    # Photometric warp check: right(x - d) matches left(x) better than with the wrong sign or 2x scale.
    ys, xs = np.nonzero(np.isfinite(s.gt))
    grey_l, grey_r = s.pair.left.mean(2), s.pair.right.mean(2)

    def mae(d):
        xr = np.rint(xs - d).astype(int)
        ok = (xr >= 0) & (xr < w)
        return np.abs(grey_l[ys[ok], xs[ok]] - grey_r[ys[ok], xr[ok]]).mean()

    d = s.gt[ys, xs]
    assert mae(d) < 0.7 * mae(2 * d) and mae(d) < 0.7 * mae(-d)
    if s.nocc is not None:
        assert 0.7 < s.nocc.sum() / np.isfinite(s.gt).sum() < 0.95
    if name == "middlebury2006":
        assert sorted(s.views) == [-0.25, 0.0, 0.25, 0.5, 0.75, 1.0, 1.25]

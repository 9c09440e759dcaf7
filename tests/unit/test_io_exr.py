"""Disparity EXR export (Nuke/Ocula channels) and depth from disparity."""

from __future__ import annotations

import os

import numpy as np
import pytest

import stereo2view
from stereo2view.errors import OutputError
from stereo2view.io.exr import CONVENTION, depth_from_disparity, read_exr, write_disparity_exr
from stereo2view.types import Disparity, DisparityRange


def _disparity(h: int = 5, w: int = 7) -> Disparity:
    rng = np.random.default_rng(1)
    left = rng.uniform(-20, 20, (h, w)).astype(np.float32)
    right = rng.uniform(-20, 20, (h, w)).astype(np.float32)
    conf = rng.random((h, w), dtype=np.float32)
    return Disparity(left, right, conf, conf > 0.5, conf, conf > 0.3, DisparityRange(-24, 24), "sgbm", "v1")


def test_round_trip_by_channel_name(tmp_path):
    d = _disparity()
    depth = np.abs(d.left) + 1.0
    p = tmp_path / "f.exr"
    write_disparity_exr(
        p, d, {"disparity", "confidence", "depth"}, depth, {"source": "clip.mkv", "frame": "3"}
    )
    ch, header = read_exr(p)
    assert set(ch) == {
        "disparityL.x",
        "disparityL.y",
        "disparityR.x",
        "disparityR.y",
        "confidence.L",
        "mask.L",
        "depth.Z",
    }
    np.testing.assert_array_equal(ch["disparityL.x"], -d.left)  # x_R - x_L
    np.testing.assert_array_equal(ch["disparityR.x"], d.right)  # x_L - x_R
    np.testing.assert_array_equal(ch["disparityL.y"], 0)
    np.testing.assert_array_equal(ch["disparityR.y"], 0)
    np.testing.assert_array_equal(ch["confidence.L"], d.confidence)
    np.testing.assert_array_equal(ch["mask.L"], d.valid.astype(np.float32))
    np.testing.assert_array_equal(ch["depth.Z"], depth)
    assert all(v.dtype == np.float32 and v.shape == (5, 7) for v in ch.values())
    assert header["stereo2view/range"] == "-24..24"
    assert header["stereo2view/backend"] == "sgbm"
    assert header["stereo2view/version"] == stereo2view.__version__
    assert header["stereo2view/backend_version"] == "v1"
    assert header["stereo2view/convention"] == CONVENTION
    assert header["source"] == "clip.mkv" and header["frame"] == "3"
    assert str(header["compression"]).lower().startswith("zip")
    assert os.listdir(tmp_path) == ["f.exr"]


def test_disparity_only(tmp_path):
    write_disparity_exr(tmp_path / "d.exr", _disparity(), {"disparity"}, None, {})
    ch, _ = read_exr(tmp_path / "d.exr")
    assert sorted(ch) == ["disparityL.x", "disparityL.y", "disparityR.x", "disparityR.y"]


def test_bad_requests(tmp_path):
    with pytest.raises(OutputError, match="subset"):
        write_disparity_exr(tmp_path / "x.exr", _disparity(), {"normals"}, None, {})
    with pytest.raises(OutputError, match="depth"):
        write_disparity_exr(tmp_path / "x.exr", _disparity(), {"depth"}, None, {})
    assert not any(tmp_path.iterdir())


def test_depth_from_disparity():
    d = np.array([[10.0, 5.0, 0.0, -3.0, np.nan]], np.float32)
    z = depth_from_disparity(d, focal_px=100.0, baseline=0.5)
    np.testing.assert_allclose(z[0, :2], [5.0, 10.0])
    assert np.isinf(z[0, 2]) and np.isinf(z[0, 3]) and np.isnan(z[0, 4])
    z2 = depth_from_disparity(d, focal_px=100.0, baseline=0.5, d_inf=-5.0)  # converged: far plane at -5
    np.testing.assert_allclose(z2[0, :4], [50 / 15, 5.0, 10.0, 25.0])
    assert z.dtype == np.float32

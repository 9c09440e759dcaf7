"""EXR export through the CLI: channel names, signs, header, depth, and disparity accuracy
against the known signed ground truth of the generated scenes."""

from __future__ import annotations

import numpy as np
import pytest
from integration_media import D_BACK, D_FRONT, N_FRAMES, RANGE, H, W

from stereo2view.evaluation.metrics import disparity_metrics
from stereo2view.io.exr import read_exr

DISPARITY = {"disparityL.x", "disparityL.y", "disparityR.x", "disparityR.y"}
CONFIDENCE = {"confidence.L", "mask.L"}


def test_export_only_writes_just_exrs(cli, media, tmp_path):
    r = cli(media["sbs_video"], *RANGE, "--export", "disparity,confidence", "-o", tmp_path, "-q")
    assert r.rc == 0, r.stderr
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == [f"scene_SBS.{i:06d}.exr" for i in range(N_FRAMES)]
    ch, header = read_exr(tmp_path / names[0])
    assert set(ch) == DISPARITY | CONFIDENCE
    assert header["stereo2view/range"] == "-16..16"
    assert header["stereo2view/backend"] == "sgbm"
    assert "x_R - x_L" in header["stereo2view/convention"]
    assert header["stereo2view/version"]
    assert ch["disparityL.x"].shape == (H, W) and ch["disparityL.x"].dtype == np.float32
    assert np.all(ch["disparityL.y"] == 0) and np.all(ch["disparityR.y"] == 0)
    assert 0 <= ch["confidence.L"].min() and ch["confidence.L"].max() <= 1
    assert set(np.unique(ch["mask.L"])) <= {0.0, 1.0}


def test_signed_disparity_accuracy_on_an_image_pair(cli, media, gt, tmp_path):
    r = cli(
        media["pair_left"],
        media["pair_right"],
        *RANGE,
        "--export",
        "disparity,confidence",
        "-o",
        tmp_path,
        "-q",
    )
    assert r.rc == 0, r.stderr
    ch, _ = read_exr(tmp_path / "pair.000000.exr")
    d = -ch["disparityL.x"]  # disparityL.x = x_R - x_L = -d
    truth = gt(0)
    m = disparity_metrics(d, truth)
    assert m["epe"] < 0.5 and m["bad2"] < 3.0, m
    front, back = truth == D_FRONT, truth == D_BACK
    assert abs(np.median(d[front]) - D_FRONT) < 0.5 and abs(np.median(d[back]) - D_BACK) < 0.5
    assert ch["mask.L"].mean() > 0.8  # most pixels pass the left-right check
    # right-referenced map: same sign, the rectangle at x_L - d in the right view
    dr = ch["disparityR.x"]
    assert abs(np.median(dr[20:44, 28 - D_FRONT + 4 : 60 - D_FRONT - 4]) - D_FRONT) < 0.5


def test_accuracy_through_a_compressed_video_and_a_frame_folder(cli, media, gt, tmp_path):
    r = cli(
        media["sbs_video"],
        *RANGE,
        "--export",
        "disparity",
        "--start",
        "3",
        "--frames",
        "2",
        "-o",
        tmp_path / "v",
        "-q",
    )
    assert r.rc == 0, r.stderr
    assert sorted(p.name for p in (tmp_path / "v").iterdir()) == [
        "scene_SBS.000003.exr",
        "scene_SBS.000004.exr",
    ]
    for i in (3, 4):
        ch, header = read_exr(tmp_path / "v" / f"scene_SBS.{i:06d}.exr")
        assert header["stereo2view/frame"] == str(i)
        m = disparity_metrics(-ch["disparityL.x"], gt(i))
        assert m["bad2"] < 6.0, m
    r = cli(media["frame_folder"], *RANGE, "--export", "disparity", "-o", tmp_path / "f", "-q")
    assert r.rc == 0, r.stderr
    ch, _ = read_exr(tmp_path / "f" / "sh010_disparity.1006.exr")  # the plate sh010.1006
    assert disparity_metrics(-ch["disparityL.x"], gt(5))["bad2"] < 3.0


@pytest.mark.parametrize("shift", [-5, 7])
def test_global_shift_of_the_range_shifts_the_answer(cli, media, gt, tmp_path, shift):
    """A range that is not centred on 0 works the same (no dmin = 0 assumption)."""
    lo, hi = -16 + shift, 16 + shift
    r = cli(
        media["pair_left"],
        media["pair_right"],
        "--range",
        lo,
        hi,
        "--export",
        "disparity",
        "-o",
        tmp_path,
        "-q",
    )
    assert r.rc == 0, r.stderr
    ch, header = read_exr(tmp_path / "pair.000000.exr")
    assert header["stereo2view/range"] == f"{lo}..{hi}"
    assert disparity_metrics(-ch["disparityL.x"], gt(0))["bad2"] < 3.0


def test_depth_channel_from_the_camera(cli, media, tmp_path):
    f, b, dinf = 500.0, 0.1, -10.0
    r = cli(
        media["pair_left"],
        media["pair_right"],
        *RANGE,
        "--export",
        "disparity,depth",
        "--focal-px",
        f,
        "--baseline",
        b,
        "--disparity-at-infinity",
        dinf,
        "-o",
        tmp_path,
        "-q",
    )
    assert r.rc == 0, r.stderr
    ch, header = read_exr(tmp_path / "pair.000000.exr")
    assert set(ch) == DISPARITY | {"depth.Z"}
    d = -ch["disparityL.x"]
    np.testing.assert_allclose(ch["depth.Z"], f * b / (d - dinf), rtol=1e-5)
    assert header["stereo2view/focal_px"] == "500"


def test_views_and_exports_together(cli, media, tmp_path):
    r = cli(
        media["pair_left"], media["pair_right"], *RANGE, "--preset", "comfort", "--export", "confidence", "-q"
    )
    assert r.rc == 0, r.stderr
    root = media["pair_left"].parent / "pair_s2v"  # several outputs: a folder next to the input
    try:
        assert sorted(p.name for p in root.iterdir()) == [
            "pair.000000.exr",
            "pair_s2v_p0.25.png",
            "pair_s2v_p0.75.png",
        ]
        ch, _ = read_exr(root / "pair.000000.exr")
        assert set(ch) == CONFIDENCE
    finally:
        for p in root.iterdir():
            p.unlink()
        root.rmdir()

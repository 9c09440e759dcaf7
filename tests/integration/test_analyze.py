"""``stereo2view analyze`` on a generated SBS clip with two shots."""

from __future__ import annotations

import json

import numpy as np
from integration_media import run_cli, scene, to_u8

from stereo2view.io.layouts import pack_pair
from stereo2view.samples import write_sbs_video
from stereo2view.synthetic import layered_scene

SHOT = 6


def _clip(path):
    frames = [to_u8(pack_pair(*scene(i)[:2], "sbs")) for i in range(SHOT)]
    tint = np.array([1.0, 0.45, 0.2], np.float32)  # second shot: another scene, other colours
    for i in range(SHOT):
        left, right, _ = layered_scene(96, 64, -3, 10, rect=(10 + i, 8, 40, 30), seed=50 + i)
        frames.append(to_u8(pack_pair(left * tint, right * tint, "sbs")))
    return write_sbs_video(path, frames, audio=False)


def test_analyze_detects_the_cut_and_writes_the_report(tmp_path):
    video = _clip(tmp_path / "two_shots_SBS.mp4")
    out = tmp_path / "report"
    r = run_cli("analyze", video, "--every", "2", "--json", "-o", out)
    assert r.rc == 0, r.stderr
    rep = json.loads(r.stdout)
    assert rep["cuts"] == [SHOT]
    assert [(s["start"], s["end"]) for s in rep["shots"]] == [(0, SHOT - 1), (SHOT, 2 * SHOT - 1)]
    for key in (
        "input",
        "eye_width",
        "frames_decoded",
        "frames_sampled",
        "suggested_range",
        "comfort_positions",
        "overall",
        "shots",
        "samples",
        "rule",
    ):
        assert key in rep
    shot = rep["shots"][0]
    for key in ("disparity_px", "disparity_pct", "suggested_range", "behind_pct", "front_pct"):
        assert key in shot
    for k in ("min", "p1", "p5", "p50", "p95", "p99", "max"):
        assert k in shot["disparity_px"] and k in shot["disparity_pct"]
    lo, hi = rep["suggested_range"]
    assert lo <= -6 and hi >= 10  # the true disparities (-6..8, -3..10) are inside
    a, b = rep["comfort_positions"]
    assert 0 <= a < b <= 1 and abs(a + b - 1) < 1e-6
    assert rep["frames_decoded"] == 2 * SHOT and rep["shots"][1]["samples"] >= 1
    png = out / "two_shots_SBS_analyze.png"
    assert png.is_file() and png.stat().st_size > 1000
    assert (out / "two_shots_SBS_analyze.json").is_file()
    assert "wrote" in r.stderr

    text = run_cli("-q", "analyze", video, "-o", out)  # human-readable report
    assert text.rc == 0 and "shot 1" in text.stdout and "--positions" in text.stdout


def test_analyze_measures_each_shots_vertical_misalignment(tmp_path):
    import cv2

    frames = []
    for shot, dy in enumerate((0.0, 1.5)):  # the second shot's right view sits 1.5 px low
        for i in range(4):
            left, right, _ = layered_scene(
                320, 192, -6, 12, rect=(60 + 3 * i, 40, 90, 70), seed=10 * shot + i
            )
            right = cv2.warpAffine(
                right, np.float32([[1, 0, 0], [0, 1, dy]]), (320, 192), borderMode=cv2.BORDER_REPLICATE
            )
            frames.append(to_u8(pack_pair(left * (1.0 - 0.5 * shot), right * (1.0 - 0.5 * shot), "sbs")))
    video = write_sbs_video(tmp_path / "rig_SBS.mp4", frames, audio=False)
    r = run_cli("analyze", video, "--every", "1", "--json", "-o", tmp_path)
    assert r.rc == 0, r.stderr
    rep = json.loads(r.stdout)
    assert rep["cuts"] == [4]
    first, second = (s["vertical"] for s in rep["shots"])
    assert first["max_px"] < 0.25 and first["frames"] == 3
    assert abs(second["offset_px"] - 1.5) < 0.2 and abs(second["roll_px"]) < 0.2
    assert second["max_pct_of_height"] > 0.6
    text = run_cli("-q", "analyze", video, "--every", "1", "-o", tmp_path)
    assert "vertical: right view's rows off by dy = +1.5" in text.stdout or "dy = +1.4" in text.stdout
    assert "align_rows=true" in text.stdout


def test_convert_reports_the_auto_range(tmp_path):
    video = _clip(tmp_path / "clip_SBS.mp4")
    r = run_cli(video, "--views", "2", "-o", tmp_path / "out")
    assert r.rc == 0, r.stderr
    assert "auto range:" in r.stderr and "matches on" in r.stderr
    r = run_cli(video, "--range", "auto", "--views", "2", "-o", tmp_path / "out2")
    assert r.rc == 0 and "auto range:" in r.stderr

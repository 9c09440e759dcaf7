"""A corrupt frame in the middle of the input video through the CLI (issue 11): ``--on-bad-frame
stop`` (the default) fails with one line naming the frame and its time and leaves no output under
its final name; ``--on-bad-frame repeat`` converts every frame, warns and counts the repeat."""

from __future__ import annotations

from pathlib import Path

import pytest
from integration_media import N_FRAMES, RANGE, scene, to_u8

from stereo2view.io.layouts import pack_pair
from stereo2view.io.video import VideoReader
from stereo2view.synthetic import damage_video_packet, write_test_video

BAD = 4  # t = 4 / 24 = 0.167 s


@pytest.fixture(scope="module")
def bad_video(tmp_path_factory) -> Path:
    """The moving test scene as an intra-only mpeg4 SBS clip (8 frames) with frame 4 damaged."""
    d = tmp_path_factory.mktemp("badcli")
    frames = [to_u8(pack_pair(*scene(i)[:2], "sbs")) for i in range(N_FRAMES)]
    good = write_test_video(d / "good_SBS.mp4", frames, fps=24, codec="mpeg4", gop=1)
    return damage_video_packet(good, d / "take_SBS.mp4", BAD)


def test_stop_is_one_line_and_leaves_no_output(cli, bad_video, tmp_path):
    out = tmp_path / "out.mp4"
    r = cli(bad_video, *RANGE, "--views", "2", "-o", out, cwd=tmp_path)
    assert r.rc == 1, r.stderr
    assert "Traceback" not in r.stderr
    assert len(r.error_lines) == 1, r.stderr
    line = r.error_lines[0]
    assert line.startswith(f"stereo2view: error: take_SBS.mp4: frame {BAD} (t=0.167 s) is corrupt ("), line
    assert line.endswith("; --on-bad-frame repeat to repeat the previous frame"), line
    assert not out.exists()
    assert not [p for p in tmp_path.rglob("*") if p.is_file()]  # no temporary or partial files


def test_repeat_converts_every_frame_and_says_so(cli, bad_video, tmp_path):
    out = tmp_path / "out.mp4"
    r = cli(bad_video, *RANGE, "--views", "2", "--on-bad-frame", "repeat", "-o", out, cwd=tmp_path)
    assert r.rc == 0, r.stderr
    assert f"stereo2view: warning: take_SBS.mp4: frame {BAD} (t=0.167 s) is corrupt (" in r.stderr
    assert f"repeating frame {BAD - 1}" in r.stderr
    assert r.stdout.split() == [str(out)]
    reader = VideoReader(out)
    assert reader.frame_count == N_FRAMES and len(list(reader)) == N_FRAMES


def test_run_counts_the_repeats(bad_video, tmp_path):
    """``RunResult.repeated`` (the CLI's summary: ``...; 1 bad input frame replaced by the
    previous one``)."""
    from stereo2view.config import build_config
    from stereo2view.pipeline import run

    settings = {"range": (-16, 16), "views": 2, "on_bad_frame": "repeat"}
    result = run(build_config([bad_video], settings, output=tmp_path / "out.mp4"))
    assert (result.frames, result.repeated) == (N_FRAMES, 1)

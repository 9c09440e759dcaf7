"""Bad frames in the middle of a video (issue 11): a corrupt packet, a truncated stream, and the
``on_bad_frame`` policy (``stop``: an error naming the frame and time; ``repeat``: the previous
good frame in its place, logged and counted). Tiny generated clips: 30 frames of 64x48, mpeg4
intra-only (``gop=1``), so one damaged packet is one frame that fails to decode."""

from __future__ import annotations

import logging
import re
from fractions import Fraction
from pathlib import Path

import av
import numpy as np
import pytest

from stereo2view.config import SETTINGS, build_config
from stereo2view.errors import InputError, S2VError
from stereo2view.io.source import open_stereo_source
from stereo2view.io.video import VideoReader
from stereo2view.sinks import settings_hash
from stereo2view.synthetic import damage_video_packet, truncate_video, write_test_video

N, H, W, FPS = 30, 48, 64, 24
BAD = 15  # the damaged frame (t = 15 / 24 = 0.625 s)


def _frames(seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    base = rng.random((H, W, 3)).astype(np.float32) * 0.3
    return [np.clip(base + i / N * 0.6, 0, 1) for i in range(N)]  # every frame differs


@pytest.fixture(scope="module")
def clips(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("bad")
    good = write_test_video(d / "clip.mp4", _frames(), fps=FPS, codec="mpeg4", gop=1)
    avi = write_test_video(d / "clip.avi", _frames(), fps=FPS, codec="mpeg4", gop=1)
    mkv = write_test_video(d / "clip.mkv", _frames(), fps=FPS, codec="mpeg4", gop=1)
    right = write_test_video(d / "right.mp4", _frames(1), fps=FPS, codec="mpeg4", gop=1)
    return {
        "good": good,
        "bad": damage_video_packet(good, d / "bad.mp4", BAD),
        "bad_first": damage_video_packet(good, d / "bad_first.mp4", 0),
        "bad_mkv": damage_video_packet(mkv, d / "bad.mkv", BAD),
        "truncated": truncate_video(avi, d / "truncated.avi", 20),
        "right": right,
    }


def test_clean_clips_have_no_bad_frames(clips):
    frames = list(VideoReader(clips["good"]))
    assert [f.index for f in frames] == list(range(N))
    assert not any(f.repeated for f in frames)


def test_vfr_timestamps_are_not_gaps(tmp_path):
    """Frames 20-100 ms apart (no frame rate fits them all): no frame is reported missing."""
    pts = [0, 40, 100, 120, 200, 240, 250, 300, 400, 440]
    path = tmp_path / "vfr.mkv"
    with av.open(str(path), "w") as out:
        vs = out.add_stream("mpeg4", rate=25)
        vs.width, vs.height, vs.pix_fmt = W, H, "yuv420p"  # type: ignore[union-attr]
        vs.codec_context.time_base = Fraction(1, 1000)
        for t, img in zip(pts, _frames(), strict=False):
            f = av.VideoFrame.from_ndarray((img * 255).astype(np.uint8), format="rgb24")
            f.pts, f.time_base = t, Fraction(1, 1000)
            for p in vs.encode(f):  # type: ignore[union-attr]
                out.mux(p)
        for p in vs.encode():  # type: ignore[union-attr]
            out.mux(p)
    frames = list(VideoReader(path))
    assert [round(f.time * 1000) for f in frames] == pts
    assert not any(f.repeated for f in frames)


@pytest.mark.parametrize("name", ["bad", "bad_mkv"])
def test_stop_names_the_frame_and_time(clips, name):
    r = VideoReader(clips[name])
    with pytest.raises(InputError) as e:
        list(r)
    # e.g. bad.mp4: frame 15 (t=0.625 s) is corrupt (Invalid data found when processing input);
    # --on-bad-frame repeat to repeat the previous frame
    expected = rf"{clips[name].name}: frame {BAD} \(t=0\.625 s\) is corrupt \([^;]+\); "
    assert re.fullmatch(expected + "--on-bad-frame repeat to repeat the previous frame", str(e.value))


def test_repeat_keeps_the_count_and_the_numbers(clips, caplog):
    ref = list(VideoReader(clips["good"]))
    with caplog.at_level(logging.WARNING, logger="stereo2view.io.video"):
        frames = list(VideoReader(clips["bad"], on_bad_frame="repeat"))
    assert [f.index for f in frames] == list(range(N))
    assert [f.index for f in frames if f.repeated] == [BAD]
    assert frames[BAD].time == pytest.approx(BAD / FPS)
    np.testing.assert_array_equal(frames[BAD].image, frames[BAD - 1].image)
    for f, g in zip(frames, ref, strict=True):  # every other frame is the source's
        if not f.repeated:
            np.testing.assert_array_equal(f.image, g.image)
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1
    assert re.fullmatch(
        rf"bad.mp4: frame {BAD} \(t=0\.625 s\) is corrupt \([^;]+\); repeating frame 14", warnings[0]
    )


def test_bad_first_frame(clips, caplog):
    with pytest.raises(InputError, match=r"frame 0 \(t=0\.000 s\) is corrupt"):
        list(VideoReader(clips["bad_first"]))
    with caplog.at_level(logging.WARNING, logger="stereo2view.io.video"):
        frames = list(VideoReader(clips["bad_first"], on_bad_frame="repeat"))
    assert [f.index for f in frames] == list(range(N)) and frames[0].repeated
    np.testing.assert_array_equal(frames[0].image, frames[1].image)  # the first good one
    assert "using frame 1, the first good one" in caplog.text


def test_bad_frame_outside_the_span_is_no_error(clips):
    r = VideoReader(clips["bad"])
    assert [f.index for f in r.frames(start=BAD + 1, count=3)] == [16, 17, 18]
    assert [f.index for f in r.frames(step=2, count=10)] == list(range(0, 20, 2))  # 15 not in it
    span = list(VideoReader(clips["bad"], on_bad_frame="repeat").frames(start=12, count=4, step=3))
    assert [(f.index, f.repeated) for f in span] == [(12, False), (15, True), (18, False), (21, False)]


def test_truncated_stream(clips, caplog):
    path = clips["truncated"]
    r = VideoReader(path)
    assert r.frame_count == N and r.frame_count_exact  # the AVI header still says 30
    with pytest.raises(InputError) as e:
        list(r)
    assert str(e.value) == (
        "truncated.avi: the video stream ends after frame 19 (t=0.792 s), 10 frames short of the 30 "
        "its container announces (a truncated file?); --on-bad-frame repeat to repeat frame 19 in "
        "their place"
    )
    assert [f.index for f in r.frames(count=20)] == list(range(20))  # the frames that are there
    with caplog.at_level(logging.WARNING, logger="stereo2view.io.video"):
        frames = list(VideoReader(path, on_bad_frame="repeat"))
    assert [f.index for f in frames] == list(range(N))
    assert [f.index for f in frames if f.repeated] == list(range(20, N))
    np.testing.assert_array_equal(frames[-1].image, frames[19].image)
    assert frames[-1].time == pytest.approx((N - 1) / FPS)
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1 and warnings[0].endswith("; repeating frame 19 in their place")


def test_two_videos_repeat_both_eyes(clips):
    with pytest.raises(InputError, match="bad.mp4: frame 15"):
        list(open_stereo_source([clips["bad"], clips["right"]]))
    with open_stereo_source([clips["bad"], clips["right"]], on_bad_frame="repeat") as src:
        pairs = list(src)
    assert [p.index for p in pairs] == list(range(N))
    assert [p.index for p in pairs if p.repeated] == [BAD]
    np.testing.assert_array_equal(pairs[BAD].left, pairs[BAD - 1].left)
    np.testing.assert_array_equal(pairs[BAD].right, pairs[BAD - 1].right)  # the same moment


def test_the_setting(clips):
    s = SETTINGS["on_bad_frame"]
    assert (s.flag, s.table, s.default, s.choices) == ("--on-bad-frame", "input", "stop", ("stop", "repeat"))
    cfg = build_config([clips["bad"]], {"on_bad_frame": "repeat"})
    assert cfg.input.on_bad_frame == "repeat"
    with cfg.input.open() as src:
        assert sum(p.repeated for p in src) == 1
    with pytest.raises(S2VError, match="--on-bad-frame"):
        build_config([clips["bad"]], {"on_bad_frame": "skip"})
    with pytest.raises(ValueError):
        VideoReader(clips["good"], on_bad_frame="skip")
    # a run stopped at a bad frame can be resumed with repeat: the policy is not in the guard
    with build_config([clips["bad"]]).input.open() as src:
        info = src.info
    assert settings_hash(build_config([clips["bad"]]), info) == settings_hash(cfg, info)

"""Video reading and writing through PyAV, on tiny generated media (64x48-ish, a dozen frames)."""

from __future__ import annotations

import os
from fractions import Fraction
from pathlib import Path

import av
import numpy as np
import pytest

from stereo2view.errors import InputError, OutputError
from stereo2view.io.layouts import Layout, detect_layout, pack_pair, split_packed
from stereo2view.io.source import open_stereo_source
from stereo2view.io.video import VideoReader, to_float_rgb
from stereo2view.io.video_writer import X264_LOOKAHEAD, VideoWriter
from stereo2view.synthetic import stereo_frame_pair, write_test_video

N, H, W = 12, 48, 64


@pytest.fixture(scope="module")
def sbs_mp4(tmp_path_factory) -> Path:
    """An SBS (128x48) mp4 with a sine AAC track, 12 frames at 24 fps."""
    frames = [pack_pair(*stereo_frame_pair(i, W, H), Layout.SBS) for i in range(N)]
    return write_test_video(tmp_path_factory.mktemp("v") / "clip_SBS.mp4", frames, fps=24, audio=True)


def _streams(path: Path) -> dict[str, tuple[str, int]]:
    with av.open(str(path)) as c:
        return {s.type: (s.codec_context.name, s.frames) for s in c.streams}


def test_reader_properties(sbs_mp4):
    r = VideoReader(sbs_mp4)
    assert (r.width, r.height) == (2 * W, H)
    assert r.fps == Fraction(24) and isinstance(r.fps, Fraction)
    assert r.frame_count == N
    assert r.has_audio
    assert r.dtype == np.uint8
    assert isinstance(r.time_base, Fraction)
    assert detect_layout(sbs_mp4, r.width, r.height, r.metadata) == (Layout.SBS, False)


def test_reader_frames_and_selection(sbs_mp4):
    r = VideoReader(sbs_mp4)
    frames = list(r)
    assert len(frames) == N
    f0 = frames[0]
    assert f0.image.shape == (H, 2 * W, 3) and f0.image.dtype == np.float32
    assert 0.0 <= f0.image.min() and f0.image.max() <= 1.0
    left, _ = split_packed(f0.image, Layout.SBS)
    ref_left, _ = stereo_frame_pair(0, W, H)
    assert np.abs(left - ref_left).mean() < 0.03  # lossy codec, but the picture is right
    sel = list(r.frames(start=2, count=3, step=4))
    assert [f.index for f in sel] == [2, 6, 10]
    assert sel[1].time == pytest.approx(6 / 24)
    assert [f.index for f in r.frames(start=10, count=5)] == [10, 11]  # short at the end
    assert list(r.frames(start=50)) == []
    with pytest.raises(InputError):
        list(r.frames(step=0))


def test_integer_frames_and_the_eyes_of_a_packed_video(sbs_mp4):
    """``as_float=False`` gives the decoded uint8 RGB; the stereo source splits it before the
    float conversion, and its eyes equal the split float frames, contiguous."""
    r = VideoReader(sbs_mp4)
    raw = [f.image for f in r.frames(count=3, as_float=False)]
    floats = [f.image for f in r.frames(count=3)]
    assert raw[0].dtype == np.uint8 and raw[0].shape == (H, 2 * W, 3)
    for a, b in zip(raw, floats, strict=True):
        np.testing.assert_array_equal(a.astype(np.float32) * np.float32(1 / 255), b)
    with open_stereo_source([str(sbs_mp4)], layout="sbs", frames=3) as src:
        pairs = list(src)
    for p, f in zip(pairs, floats, strict=True):
        left, right = split_packed(f, Layout.SBS)
        assert p.left.flags.c_contiguous and p.right.flags.c_contiguous
        assert p.left.dtype == np.float32
        np.testing.assert_array_equal(p.left, left)
        np.testing.assert_array_equal(p.right, right)
    wide = np.array([[[0, 65535, 32768]]], np.uint16)
    np.testing.assert_allclose(to_float_rgb(wide), [[[0.0, 1.0, 32768 / 65535]]], rtol=1e-6)
    with pytest.raises(TypeError):
        to_float_rgb(np.zeros((1, 1, 3), np.float32))


def test_reader_errors(tmp_path):
    with pytest.raises(InputError, match="not found"):
        VideoReader(tmp_path / "none.mp4")
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"\x00not a video" * 64)
    with pytest.raises(InputError, match="bad.mp4"):
        VideoReader(bad)


def test_matroska_stereo_mode_is_exposed(tmp_path):
    frames = [np.zeros((H, W, 3), np.float32)] * 3
    p = write_test_video(tmp_path / "clip.mkv", frames, stream_metadata={"stereo_mode": "bottom_top"})
    r = VideoReader(p)
    assert r.metadata["stereo_mode"] == "bottom_top"
    assert r.metadata.get("stereo3d_type") == "top_bottom"  # from frame side data
    assert detect_layout(p, r.width, r.height, r.metadata) == (Layout.TAB, True)
    assert r.frame_count == 3  # Matroska has no frame count: estimated from the duration


def test_write_with_audio_copy_round_trip(sbs_mp4, tmp_path):
    src = VideoReader(sbs_mp4)
    out = tmp_path / "out.mp4"
    with VideoWriter(out, src.fps, src.width, src.height, audio_source=sbs_mp4) as w:
        for f in src:
            w.write(f.image)
    assert os.listdir(tmp_path) == ["out.mp4"]
    r = VideoReader(out)
    assert (r.width, r.height, r.fps, r.frame_count) == (2 * W, H, Fraction(24), N)
    assert r.has_audio
    streams = _streams(out)
    assert streams["video"][0] == "h264" and streams["audio"][0] == "aac"


def test_write_span_trims_audio_and_reencodes_when_needed(sbs_mp4, tmp_path):
    # Source audio as PCM in mkv: mp4 cannot take PCM, so it is re-encoded to AAC.
    pcm = tmp_path / "pcm.mkv"
    with av.open(str(pcm), "w") as c:
        a = c.add_stream("pcm_s16le", rate=44100)
        a.layout = "mono"
        tone = (np.sin(np.arange(22050) / 7.0) * 9000).astype(np.int16)
        for i in range(0, tone.size, 1024):
            fr = av.AudioFrame.from_ndarray(tone[None, i : i + 1024].copy(), format="s16", layout="mono")
            fr.sample_rate, fr.pts = 44100, i
            for pkt in a.encode(fr):
                c.mux(pkt)
        for pkt in a.encode():
            c.mux(pkt)
    out = tmp_path / "span.mp4"
    with VideoWriter(out, 24, 2 * W, H, audio_source=pcm, audio_start=0.1) as w:
        for f in VideoReader(sbs_mp4).frames(start=2, count=6):
            w.write(f.image)
    with av.open(str(out)) as c:
        v, a = c.streams.video[0], c.streams.audio[0]
        assert a.codec_context.name == "aac"
        vdur = float(v.duration * v.time_base)
        adur = float(a.duration * a.time_base)
    assert vdur == pytest.approx(0.25)
    assert abs(adur - vdur) < 0.06  # trimmed to the video span (packet precision)


def test_odd_size_is_padded(tmp_path):
    out = tmp_path / "odd.mkv"
    with VideoWriter(out, 24, 63, 47) as w:
        for _ in range(3):
            w.write(np.full((47, 63, 3), 0.5, np.float32))
    assert (w.out_width, w.out_height) == (64, 48)
    r = VideoReader(out)
    assert (r.width, r.height) == (64, 48)


def test_x264_keeps_its_preset_but_a_short_lookahead(tmp_path):
    """The encoder's settings travel in the stream (x264's options SEI): medium's, but the
    lookahead of ``X264_LOOKAHEAD`` frames."""
    out = tmp_path / "la.mp4"
    with VideoWriter(out, 24, W, H) as w:
        for i in range(3):
            w.write(np.full((H, W, 3), 0.2 * i, np.float32))
    sei = out.read_bytes()
    assert f"rc_lookahead={X264_LOOKAHEAD} ".encode() in sei
    assert b"subme=7 " in sei and b"ref=3 " in sei  # the rest is medium's


def test_interrupted_write_leaves_no_file_and_keeps_existing(tmp_path):
    out = tmp_path / "movie.mp4"
    with pytest.raises(KeyboardInterrupt), VideoWriter(out, 24, W, H) as w:
        w.write(np.zeros((H, W, 3), np.float32))
        raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []
    out.write_bytes(b"keep me")
    with pytest.raises(RuntimeError), VideoWriter(out, 24, W, H) as w:
        w.write(np.zeros((H, W, 3), np.float32))
        raise RuntimeError("boom")
    assert out.read_bytes() == b"keep me"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["movie.mp4"]


def test_writer_errors(tmp_path):
    with pytest.raises(OutputError, match="use one of"):
        VideoWriter(tmp_path / "x.gif", 24, W, H)
    with pytest.raises(OutputError, match="frame must be"), VideoWriter(tmp_path / "y.mp4", 24, W, H) as w:
        w.write(np.zeros((H, W + 2, 3), np.float32))
    with pytest.raises(OutputError, match="no frames"), VideoWriter(tmp_path / "z.mp4", 24, W, H):
        pass
    with pytest.raises(OutputError, match="audio source not found"):
        VideoWriter(tmp_path / "a.mp4", 24, W, H, audio_source=tmp_path / "missing.mp4")
    assert list(tmp_path.iterdir()) == []


def test_real_sbs_clip_header(dev_data):
    r = VideoReader(dev_data("sbs3d/MaryOculus.mp4"))
    assert (r.width, r.height, r.frame_count, r.fps) == (2048, 1024, 120, 24)
    assert detect_layout(r.path, r.width, r.height, r.metadata) == (Layout.SBS, False)


def test_ten_bit_video_reads_as_uint16(tmp_path):
    y, x = np.mgrid[0:H, 0:W].astype(np.float32)
    img = np.stack([x / (W - 1), y / (H - 1), np.full_like(x, 0.3)], axis=-1)  # (H, W, 3)
    out = tmp_path / "deep.mkv"
    with VideoWriter(out, 24, W, H, pix_fmt="yuv420p10le") as w:
        for _ in range(2):
            w.write(img)
    r = VideoReader(out)
    assert r.dtype == np.uint16 and "10" in r.pix_fmt
    f = next(iter(r))
    assert f.image.dtype == np.float32 and np.abs(f.image - img).mean() < 0.01

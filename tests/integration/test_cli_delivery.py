"""What a stereographer or a compositor checks in a delivery (issue 9): audio cut to the
converted span, plate names and frame numbers kept, stereo metadata, 2D input caught, errors
before any work."""

from __future__ import annotations

import os
from fractions import Fraction
from pathlib import Path

import av
import pytest
from integration_media import RANGE


def durations(path: Path) -> tuple[float, float, int]:
    """``(video s, audio s, audio sample rate)`` measured from the packets (first pts to last end)."""
    with av.open(str(path)) as c:
        v, a = c.streams.video[0], c.streams.audio[0]
        spans: dict[int, list[tuple[int, int]]] = {v.index: [], a.index: []}
        for p in c.demux(v, a):
            if p.pts is not None and p.size:
                spans[p.stream.index].append((p.pts, p.pts + (p.duration or 0)))
        rate = a.codec_context.sample_rate
        out = [
            float(
                (max(e for _, e in spans[st.index]) - min(s for s, _ in spans[st.index]))
                * Fraction(st.time_base)
            )
            for st in (v, a)
        ]
    return out[0], out[1], rate


@pytest.mark.parametrize("ext", [".mp4", ".mkv"])
@pytest.mark.parametrize("selection", [("--frames", "3"), ("--start", "2", "--step", "2", "--frames", "3")])
def test_audio_covers_exactly_the_converted_span(cli, media, tmp_path, ext, selection):
    out = tmp_path / f"cut{ext}"
    r = cli(media["sbs_video"], *RANGE, "--positions", "0.25", "0.75", *selection, "-o", out, "-q")
    assert r.rc == 0, r.stderr
    video, audio, rate = durations(out)
    step = 2 if "--step" in selection else 1
    assert video == pytest.approx(3 * step / 24, abs=2e-3)  # 3 frames at 24/step fps
    # copied AAC is cut at packet boundaries: within half a packet (1024 samples) at each end
    assert abs(audio - video) <= 1024 / rate + 2e-3, (audio, video)


def test_frame_folder_exports_keep_the_plate_names_and_numbers(cli, media, tmp_path):
    r = cli(
        media["frame_folder"],
        *RANGE,
        "--export",
        "disparity",
        "--views",
        "2",
        "--pack",
        "frames",
        "--frames",
        "2",
        "-o",
        tmp_path,
        "-q",
    )
    assert r.rc == 0, r.stderr
    assert sorted(p.name for p in tmp_path.glob("*.exr")) == [
        "sh010_disparity.1001.exr",
        "sh010_disparity.1002.exr",
    ]
    for view in ("L", "R"):
        assert sorted(p.name for p in (tmp_path / f"sh010_s2v_{view}").iterdir()) == [
            "sh010.1001.png",
            "sh010.1002.png",
        ]
    r = cli(
        media["frame_folder"],
        *RANGE,
        "--export",
        "disparity",
        "--name",
        "comp_disp.####",
        "--start",
        "1",
        "--frames",
        "1",
        "-o",
        tmp_path / "named",
        "-q",
    )
    assert r.rc == 0, r.stderr
    assert [p.name for p in (tmp_path / "named").glob("*.exr")] == ["comp_disp.1002.exr"]


def test_video_exports_count_from_the_frame_offset(cli, media, tmp_path):
    r = cli(
        media["sbs_video"],
        *RANGE,
        "--export",
        "disparity",
        "--start",
        "2",
        "--frames",
        "2",
        "--frame-offset",
        "1001",
        "-o",
        tmp_path,
        "-q",
    )
    assert r.rc == 0, r.stderr
    assert sorted(p.name for p in tmp_path.glob("*.exr")) == ["scene_SBS.001003.exr", "scene_SBS.001004.exr"]


def test_one_file_name_for_two_outputs_fails_before_the_auto_range(cli, media, tmp_path):
    r = cli(
        media["left_video"],
        media["right_video"],
        "--positions",
        "0",
        "1",
        "--pack",
        "separate",
        "-o",
        tmp_path / "x.mp4",
    )
    assert r.rc == 1
    assert r.error_lines == [
        f"stereo2view: error: -o {tmp_path / 'x.mp4'}: this run writes 2 files: give a folder"
    ]
    assert "auto range" not in r.stderr


def test_trailing_slash_output_is_a_folder(cli, media, tmp_path):
    r = cli(
        media["sbs_video"],
        *RANGE,
        "--views",
        "2",
        "--pack",
        "separate",
        "--frames",
        "1",
        "-o",
        f"{tmp_path}/out.mkv/",
        "-q",
    )
    assert r.rc == 0, r.stderr
    assert sorted(p.name for p in (tmp_path / "out.mkv").iterdir()) == [
        "scene_SBS_s2v_view0.mp4",
        "scene_SBS_s2v_view1.mp4",
    ]


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders (unit test covers it)")
def test_read_only_output_folder_fails_before_the_auto_range(cli, media, tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    r = cli(media["sbs_video"], "--export", "disparity", "-o", ro / "exr")
    assert r.rc == 1 and "is read-only" in r.stderr and "auto range" not in r.stderr


@pytest.fixture(scope="module")
def mono_video(tmp_path_factory) -> Path:
    """A 2D 16:9 clip (one view of the test scene, moving): no tag, so guessed half-SBS."""
    from integration_media import to_u8

    from stereo2view.samples import write_sbs_video
    from stereo2view.synthetic import layered_scene

    frames = [
        to_u8(layered_scene(192, 108, -6, 8, rect=(60 + 3 * i, 30, 50, 40), seed=i)[0]) for i in range(6)
    ]
    return write_sbs_video(tmp_path_factory.mktemp("mono") / "holiday.mp4", frames)


def test_a_2d_video_guessed_as_half_sbs_stops_with_a_clear_message(cli, mono_video, tmp_path):
    r = cli(mono_video, "--positions", "0.25", "0.75", "-o", tmp_path / "out.mp4")
    assert r.rc == 1, r.stderr
    (line,) = r.error_lines
    assert "do not look like a stereo pair" in line and "is it a 2D video?" in line
    assert "--layout hsbs" in line and "192x108" in line
    assert not (tmp_path / "out.mp4").exists()
    r = cli(
        mono_video,
        "--layout",
        "hsbs",
        "--positions",
        "0.25",
        "0.75",
        "--frames",
        "2",
        "-o",
        tmp_path / "o.mp4",
        "-q",
    )
    assert r.rc == 0, r.stderr  # an explicit layout converts it anyway


def test_analyze_warns_about_a_2d_video(cli, mono_video, tmp_path):
    r = cli("analyze", mono_video, "-o", tmp_path)
    assert "warning" in r.stderr and "do not look like a stereo pair" in r.stderr


def test_verbose_log_reads_once_with_progress_lines_when_not_a_terminal(cli, media, tmp_path):
    r = cli(media["rl_video"], *RANGE, "--positions", "0.25", "0.75", "-v", "-o", tmp_path / "o.mp4")
    assert r.rc == 0, r.stderr
    lines = r.stderr.splitlines()
    assert "\r" not in r.stderr and "|" not in r.stderr  # no redrawn bar in a log
    progress = [ln for ln in lines if " % (" in ln]
    assert progress[-1].startswith("stereo2view: 100 % (8/8 frames)")
    others = [ln for ln in lines if ln not in progress]
    assert len(others) == len(set(others)), r.stderr  # no line twice
    assert "frame(s)" not in r.stderr and "frames frame" not in r.stderr
    (plan,) = [ln for ln in lines if "per eye" in ln]
    assert "sbs guessed from the aspect ratio, left eye first" in plan and "8 frames" in plan


@pytest.fixture(scope="module")
def tagged_mkv(tmp_path_factory) -> Path:
    """A SBS mkv tagged stereo_mode=left_right, BT.709 limited range, sample aspect 8:9."""
    from integration_media import scene, to_u8

    from stereo2view.io.layouts import pack_pair

    path = tmp_path_factory.mktemp("tagged") / "tagged.mkv"
    with av.open(str(path), "w") as c:
        st = c.add_stream("libx264", rate=24)
        st.width, st.height, st.pix_fmt = 192, 64, "yuv420p"
        st.metadata["stereo_mode"] = "left_right"
        cc = st.codec_context
        cc.color_primaries, cc.color_trc, cc.colorspace, cc.color_range = 1, 1, 1, 1
        cc.sample_aspect_ratio = Fraction(8, 9)
        for i in range(4):
            f = av.VideoFrame.from_ndarray(to_u8(pack_pair(*scene(i)[:2], "sbs")), format="rgb24")
            f = f.reformat(format="yuv420p", dst_colorspace=1, dst_color_range=1)
            f.pts = i
            for p in st.encode(f):
                c.mux(p)
        for p in st.encode():
            c.mux(p)
    return path


@pytest.mark.parametrize("pack,ext", [("sbs", ".mkv"), ("tab", ".mkv"), ("hsbs", ".mp4")])
def test_packed_stereo_outputs_carry_stereo_colour_and_aspect_tags(cli, tagged_mkv, tmp_path, pack, ext):
    from stereo2view.io.video import VideoReader

    src = VideoReader(tagged_mkv)
    assert src.metadata["stereo_mode"] == "left_right"
    out = tmp_path / f"o{ext}"
    r = cli(tagged_mkv, *RANGE, "--positions", "0.25", "0.75", "--pack", pack, "-o", out, "-q")
    assert r.rc == 0, r.stderr
    with av.open(str(out)) as c:
        st = c.streams.video[0]
        cc = st.codec_context
        assert (cc.color_primaries, cc.color_trc, cc.colorspace, cc.color_range) == (1, 1, 1, 1)
        assert Fraction(cc.sample_aspect_ratio) == Fraction(8, 9)
        if ext == ".mkv":
            assert st.metadata.get("stereo_mode") == ("left_right" if pack == "sbs" else "top_bottom")
    meta = VideoReader(out).metadata  # H.264 frame-packing SEI, in mp4 and mkv alike
    assert meta.get("stereo3d_type") == ("side_by_side" if "sbs" in pack else "top_bottom"), meta


def test_convergence_shifts_the_views_and_max_parallax_narrows_them(cli, media, tmp_path):
    from integration_media import W

    from stereo2view.io.frames import read_image

    base = [media["pair_left"], media["pair_right"], *RANGE, "--positions", "0", "1", "--pack", "sbs"]
    r = cli(*base, "-o", tmp_path / "plain.png", "-q")
    assert r.rc == 0, r.stderr
    r = cli(*base, "--convergence", "8", "-o", tmp_path / "hit.png", "-q")
    assert r.rc == 0, r.stderr
    plain, hit = read_image(tmp_path / "plain.png")[0], read_image(tmp_path / "hit.png")[0]
    # the left view moves 4 px left, the right view 4 px right: d - 8 on screen
    assert abs(hit[:, 0 : W - 4] - plain[:, 4:W]).mean() < 0.02
    assert abs(hit[:, W + 4 :] - plain[:, W : 2 * W - 4]).mean() < 0.02
    assert hit[:, W - 4 : W].max() == 0  # the columns shifted in are black
    r = cli(*base, "--convergence", "auto", "--max-parallax", "2%", "-v", "-o", tmp_path / "auto.png")
    assert r.rc == 0, r.stderr
    (line,) = [ln for ln in r.stderr.splitlines() if ln.startswith("stereo2view: convergence")]
    assert "auto: the nearest large object" in line and "max parallax 2 %" in line
    r = cli("analyze", media["sbs_video"], "-o", tmp_path)
    assert "--convergence" in r.stdout and "--max-parallax 2%" in r.stdout


def test_a_grey_pair_stays_one_channel(cli, media, tmp_path):
    import numpy as np
    import OpenImageIO as oiio

    from stereo2view.io.frames import read_image, write_image

    for eye in ("L", "R"):
        img, _ = read_image(media[f"pair_{'left' if eye == 'L' else 'right'}"])
        write_image(tmp_path / f"g_{eye}.png", img.mean(axis=2, keepdims=True), np.uint8)
    r = cli(
        tmp_path / "g_L.png", tmp_path / "g_R.png", *RANGE, "--positions", "0.5", "-o", tmp_path / "out", "-q"
    )
    assert r.rc == 0, r.stderr
    (out,) = (tmp_path / "out").glob("*.png")
    inp = oiio.ImageInput.open(str(out))
    assert inp.spec().nchannels == 1
    inp.close()

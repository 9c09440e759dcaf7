"""The convert command end to end on generated media: outputs, names, sizes, frame counts, audio."""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import av
import numpy as np
import pytest
from integration_media import N_FRAMES, RANGE, H, W

from stereo2view.io.frames import read_image


def probe(path: Path) -> dict:
    """Frames actually decoded, size, frame rate and audio presence of a video file."""
    with av.open(str(path)) as c:
        v = c.streams.video[0]
        n = sum(1 for _ in c.decode(video=0))
        return {
            "frames": n,
            "size": (v.codec_context.width, v.codec_context.height),
            "fps": Fraction(v.average_rate),
            "audio": len(c.streams.audio) > 0,
        }


def no_temp_files(folder: Path) -> bool:
    return not [p for p in folder.rglob(".*") if ".part" in p.name]


def test_default_is_a_five_view_quilt_next_to_the_input(cli, media, tmp_path):
    src = tmp_path / "movie_SBS.mp4"
    src.write_bytes(media["sbs_video"].read_bytes())
    r = cli(src, *RANGE, "-q")
    assert r.rc == 0, r.stderr
    out = tmp_path / f"movie_SBS_s2v_qs3x2a{W / H:.4g}.mp4"
    assert r.stdout.split() == [str(out)]
    info = probe(out)
    assert info == {"frames": N_FRAMES, "size": (3 * W, 2 * H), "fps": Fraction(24), "audio": True}
    assert no_temp_files(tmp_path)


def test_comfort_preset_keeps_the_packing_fps_and_audio(cli, media, tmp_path):
    r = cli(media["sbs_video"], *RANGE, "--preset", "comfort", "-o", tmp_path)
    assert r.rc == 0, r.stderr
    out = tmp_path / "scene_SBS_s2v_sbs.mp4"
    assert probe(out) == {"frames": N_FRAMES, "size": (2 * W, H), "fps": Fraction(24), "audio": True}


def test_crf_and_encoder_preset_reach_the_encoder(cli, media, tmp_path):
    outs = {}
    for crf, preset in ((12, "medium"), (40, "ultrafast")):
        out = tmp_path / f"o_{crf}.mp4"
        r = cli(
            media["sbs_video"],
            *RANGE,
            "--positions",
            "0.5",
            "--crf",
            crf,
            "--encoder-preset",
            preset,
            "-o",
            out,
        )
        assert r.rc == 0, r.stderr
        outs[crf] = out.read_bytes()
    # x264 writes its settings into the stream (an SEI message): the file says what it got
    assert b" crf=12.0 " in outs[12] and b" crf=40.0 " in outs[40]
    assert b" subme=0 " in outs[40] and b" subme=7 " in outs[12]  # ultrafast's and medium's
    assert len(outs[40]) < 0.5 * len(outs[12])
    assert probe(tmp_path / "o_40.mp4")["frames"] == N_FRAMES
    r = cli(media["sbs_video"], *RANGE, "--crf", "60", "-o", tmp_path / "bad.mp4")
    assert r.rc != 0 and "--crf must be 0..51" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.parametrize(
    "pack,size", [("sbs", (2 * W, H)), ("hsbs", (W, H)), ("tab", (W, 2 * H)), ("htab", (W, H))]
)
def test_stereo_packs(cli, media, tmp_path, pack, size):
    out = tmp_path / f"o_{pack}.mkv"
    r = cli(media["tab_video"], *RANGE, "--positions", "0.25", "0.75", "--pack", pack, "-o", out, "-q")
    assert r.rc == 0, r.stderr
    info = probe(out)
    assert info["size"] == size and info["frames"] == N_FRAMES and not info["audio"]


def test_quilt_grid_and_lookingglass_name(cli, media, tmp_path):
    r = cli(media["sbs_video"], *RANGE, "--views", "4", "--quilt-grid", "4x1", "-o", tmp_path, "-q")
    assert r.rc == 0, r.stderr
    out = tmp_path / f"scene_SBS_s2v_qs4x1a{W / H:.4g}.mp4"
    assert probe(out)["size"] == (4 * W, H)


def test_quilt_tiles_follow_the_looking_glass_order(cli, media, tmp_path):
    """View 0 (= left) is the bottom-left tile, the last view (= right) right after it."""
    r = cli(
        media["pair_left"],
        media["pair_right"],
        *RANGE,
        "--positions",
        "0",
        "1",
        "--pack",
        "quilt",
        "--quilt-grid",
        "2x2",
        "-o",
        tmp_path / "q.png",
        "-q",
    )
    assert r.rc == 0, r.stderr
    q, _ = read_image(tmp_path / "q.png")
    left, _ = read_image(media["pair_left"])
    right, _ = read_image(media["pair_right"])
    assert np.abs(q[H:, :W] - left).max() < 1e-6 and np.abs(q[H:, W:] - right).max() < 1e-6
    assert q[:H].max() == 0  # unused tiles stay black


def test_separate_videos_and_selection(cli, media, tmp_path):
    r = cli(
        media["sbs_video"],
        *RANGE,
        "--views",
        "3",
        "--pack",
        "separate",
        "--start",
        "2",
        "--step",
        "2",
        "-o",
        tmp_path,
        "-q",
    )
    assert r.rc == 0, r.stderr
    outs = sorted(tmp_path.glob("*.mp4"))
    assert [p.name for p in outs] == [f"scene_SBS_s2v_view{i}.mp4" for i in range(3)]
    for p in outs:
        info = probe(p)
        assert info["frames"] == 3 and info["size"] == (W, H) and info["fps"] == 12 and info["audio"]


def test_two_videos_in_two_videos_out(cli, media, tmp_path):
    r = cli(
        media["left_video"],
        media["right_video"],
        *RANGE,
        "--preset",
        "comfort",
        "--frames",
        "5",
        "-o",
        tmp_path,
        "-q",
    )
    assert r.rc == 0, r.stderr
    outs = sorted(tmp_path.glob("*.mp4"))
    assert [p.name for p in outs] == [
        "cam_s2v_p0.25.mp4",
        "cam_s2v_p0.75.mp4",
    ]  # the positions: neither is an eye
    assert all(probe(p)["frames"] == 5 and probe(p)["audio"] for p in outs)  # audio of the left input


def test_right_eye_first_video(cli, media, tmp_path):
    out = tmp_path / "lr.mp4"
    r = cli(
        media["rl_video"],
        *RANGE,
        "--swap-eyes",
        "--positions",
        "0",
        "1",
        "--pack",
        "sbs",
        "-o",
        out,
        "-q",
        "--frames",
        "1",
    )
    assert r.rc == 0, r.stderr
    with av.open(str(out)) as c:
        frame = next(c.decode(video=0)).to_ndarray(format="rgb24").astype(np.float32) / 255
    with av.open(str(media["sbs_video"])) as c:
        ref = next(c.decode(video=0)).to_ndarray(format="rgb24").astype(np.float32) / 255
    assert np.abs(frame - ref).mean() < 0.03  # swapped back into left-right order


def test_frame_folder_keeps_names_format_and_bit_depth(cli, media, tmp_path):
    r = cli(media["frame_folder"], *RANGE, "--preset", "comfort", "-o", tmp_path, "-q")
    assert r.rc == 0, r.stderr
    # left/ + right/ in, two views out: one folder per view, like the input
    folders = sorted(p for p in tmp_path.iterdir() if p.is_dir())
    assert [p.name for p in folders] == ["sh010_s2v_p0.25", "sh010_s2v_p0.75"]  # named by position
    for f in folders:
        files = sorted(p.name for p in f.iterdir())
        assert files == [f"sh010.{1001 + i}.png" for i in range(6)]
        img, dtype = read_image(f / files[0])
        assert img.shape == (H, W, 3) and dtype == np.uint16


def test_frames_pack_from_video_and_default_folder(cli, media, tmp_path):
    src = tmp_path / "clip_SBS.mp4"
    src.write_bytes(media["sbs_video"].read_bytes())
    r = cli(src, *RANGE, "--views", "2", "--pack", "frames", "--frames", "3", "-q")
    assert r.rc == 0, r.stderr
    root = tmp_path / "clip_SBS_s2v"
    assert sorted(p.name for p in root.iterdir()) == ["clip_SBS_s2v_view0", "clip_SBS_s2v_view1"]
    assert sorted(p.name for p in (root / "clip_SBS_s2v_view1").iterdir()) == [
        f"clip_SBS.{i:06d}.png" for i in range(3)
    ]


def test_image_pair_to_sbs_png(cli, media, tmp_path):
    out = tmp_path / "new.png"
    r = cli(
        media["pair_left"],
        media["pair_right"],
        *RANGE,
        "--positions",
        "0.25",
        "0.75",
        "--pack",
        "sbs",
        "-o",
        out,
        "-q",
    )
    assert r.rc == 0, r.stderr
    img, dtype = read_image(out)
    assert img.shape == (H, 2 * W, 3) and dtype == np.uint8


def test_jps_still_and_default_name(cli, media, tmp_path):
    src = tmp_path / "robot.jps"
    src.write_bytes(media["jps"].read_bytes())
    r = cli(src, *RANGE, "--views", "3", "-q")
    assert r.rc == 0, r.stderr
    out = tmp_path / f"robot_s2v_qs2x2a{W / H:.4g}.png"  # .jps packing convention is not reused
    assert r.stdout.split() == [str(out)]
    assert read_image(out)[0].shape == (2 * H, 2 * W, 3)


def test_float_exr_pair_stays_float(cli, media, tmp_path):
    r = cli(media["exr_left"], media["exr_right"], *RANGE, "--positions", "0.5", "-o", tmp_path, "-q")
    assert r.rc == 0, r.stderr
    out = tmp_path / "plate_s2v_p0.5.exr"
    img, dtype = read_image(out)
    assert dtype == np.float32 and img.max() > 1.5  # HDR values kept, not clipped to [0, 1]


def test_extrapolated_positions(cli, media, tmp_path):
    r = cli(
        media["pair_left"],
        media["pair_right"],
        *RANGE,
        "--positions",
        "-0.5",
        "1.5",
        "--pack",
        "separate",
        "-o",
        tmp_path,
        "-q",
    )
    assert r.rc == 0, r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pair_s2v_p-0.5.png", "pair_s2v_p1.5.png"]


def test_existing_output_is_replaced_only_when_complete(cli, media, tmp_path):
    out = tmp_path / "o.mp4"
    out.write_bytes(b"old")
    r = cli(media["sbs_video"], "--range", "-500", "500", "-o", out, "-q")  # fails before writing
    assert r.rc == 1 and out.read_bytes() == b"old"
    r = cli(media["sbs_video"], *RANGE, "--positions", "0.3", "0.7", "--pack", "sbs", "-o", out, "-q")
    assert r.rc == 0 and probe(out)["frames"] == N_FRAMES


@pytest.mark.parametrize("layout", ["tab", "hsbs"])
def test_auto_pack_with_two_views_follows_the_input_layout(cli, media, tmp_path, layout):
    src = media["tab_video"]
    if layout == "hsbs":  # a half-SBS movie: eyes squeezed into one frame of one eye's size
        from integration_media import N_FRAMES as n
        from integration_media import scene, to_u8

        from stereo2view.io.layouts import pack_pair
        from stereo2view.samples import write_sbs_video

        src = write_sbs_video(
            tmp_path / "m_HSBS.mp4", (to_u8(pack_pair(*scene(i)[:2], "hsbs")) for i in range(n))
        )
    r = cli(src, *RANGE, "--preset", "comfort", "-o", tmp_path / "out", "-q")
    assert r.rc == 0, r.stderr
    (out,) = (tmp_path / "out").iterdir()
    assert out.name == f"{src.stem}_s2v_{layout}{src.suffix}"
    assert probe(out)["size"] == probe(src)["size"]


def test_display_quilt_renders_tiles_at_the_display_size(cli, media, tmp_path):
    """--quilt portrait: an 8x6 quilt at 3360x3360 named with the display's aspect (0.75); the
    H.264 file decodes back whole, and the views fill 420-px-wide tiles (pad: bars above/below)."""
    r = cli(media["sbs_video"], *RANGE, "--views", "48", "--quilt", "portrait", "-o", tmp_path, "-q")
    assert r.rc == 0, r.stderr
    out = tmp_path / "scene_SBS_s2v_qs8x6a0.75.mp4"
    info = probe(out)
    assert info["size"] == (3360, 3360) and info["frames"] == N_FRAMES
    with av.open(str(out)) as c:
        assert c.streams.video[0].codec_context.name == "h264"
        img = next(c.decode(video=0)).to_ndarray(format="rgb24")
    tile = img[-560:, :420].astype(float)  # view 0, bottom-left
    rows_lit = np.flatnonzero(tile.mean(axis=(1, 2)) > 2)
    content_h = round(560 * 0.75 / (W / H))  # pad: the input's aspect inside a 0.75 tile
    assert abs(len(rows_lit) - content_h) <= 4
    assert tile[:, :, :].mean(axis=(0, 2))[[5, 210, 414]].min() > 2  # full width used


def test_quilt_size_beyond_every_codec_is_a_clear_error(cli, media, tmp_path):
    r = cli(
        media["sbs_video"],
        *RANGE,
        "--views",
        "4",
        "--quilt-grid",
        "2x2",
        "--quilt-size",
        "17000x1000",
        "-o",
        tmp_path,
        "-q",
    )
    assert r.rc != 0 and "exceeds what H.264/HEVC can carry" in r.stderr


def test_anaglyph_pack_of_any_two_positions(cli, media, tmp_path):
    r = cli(
        media["sbs_video"], *RANGE, "--positions", "-0.25", "1.25", "--pack", "anaglyph", "-o", tmp_path, "-q"
    )
    assert r.rc == 0, r.stderr
    out = tmp_path / "scene_SBS_s2v_anaglyph.mp4"
    assert probe(out)["size"] == (W, H) and probe(out)["frames"] == N_FRAMES
    r = cli(media["sbs_video"], *RANGE, "--views", "3", "--pack", "anaglyph", "-o", tmp_path, "-q")
    assert r.rc != 0 and "exactly two" in r.stderr

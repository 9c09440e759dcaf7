"""Output planning without running anything: paths, names, kinds and the failures before frame 0."""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

from stereo2view import outputs
from stereo2view.config import build_config
from stereo2view.errors import OutputError, S2VError
from stereo2view.io.layouts import Layout
from stereo2view.io.source import SourceInfo
from stereo2view.outputs import FrameNames, frame_name, name_pattern, output_stem, plan_outputs

W, H = 64, 48


def info(kind="video", layout=Layout.SBS, stem="movie_SBS", names=None, dtype=np.uint8) -> SourceInfo:
    return SourceInfo(
        kind=kind,
        eye_width=W,
        eye_height=H,
        fps=Fraction(24) if kind in ("video", "two_videos") else None,
        frame_count=10,
        layout=layout,
        swap_eyes=False,
        dtype=np.dtype(dtype),
        audio_source=None,
        frame_names=names,
        input_stem=stem,
    )


def plan(inputs, explicit=None, src=None, output=None, image_ext=".png"):
    cfg = build_config(inputs, explicit or {}, output=output)
    return plan_outputs(cfg, src or info(), image_ext)


def test_names():
    assert frame_name("clip", 7) == "clip.000007"
    assert output_stem(info("pair", None, "shot_L")) == "shot"
    assert output_stem(info("two_videos", None, "movie-left")) == "movie"
    assert output_stem(info("video", Layout.SBS, "movie_L")) == "movie_L"  # packed: stem kept


def test_default_quilt_next_to_the_input(tmp_path):
    p = plan([tmp_path / "movie_SBS.mp4"])
    assert p.pack == "quilt" and len(p.streams) == 1
    (s,) = p.streams
    assert s.kind == "video" and s.path == tmp_path / f"movie_SBS_s2v_qs3x2a{W / H:.4g}.mp4"
    assert s.frame_size(info(), 5) == (3 * W, 2 * H)
    assert p.exr_dir is None and p.preview_dir is None


def test_two_views_keep_the_input_packing_and_video_extension(tmp_path):
    p = plan([tmp_path / "movie_SBS.avi"], {"positions": (0.25, 0.75)})
    assert p.pack == "sbs" and p.streams[0].path == tmp_path / "movie_SBS_s2v_sbs.mkv"
    assert p.streams[0].frame_size(info(), 2) == (2 * W, H)


def test_half_packing_is_unsqueezed_except_into_the_same_half_layout(tmp_path):
    half = info(layout=Layout.HSBS)
    p = plan([tmp_path / "m.mp4"], {"positions": (0, 1)}, half)
    assert p.pack == "hsbs" and p.streams[0].frame_size(half, 2) == (2 * W, H)
    p = plan([tmp_path / "m.mp4"], {"positions": (0, 1), "pack": "tab"}, half)
    assert p.streams[0].frame_size(half, 2) == (2 * W, 2 * H)  # each view at its displayed size


def test_exports_and_several_streams_go_into_a_folder(tmp_path):
    p = plan([tmp_path / "movie_SBS.mp4"], {"views": 3, "pack": "separate", "export": "disparity"})
    folder = tmp_path / "movie_SBS_s2v"
    assert [s.path for s in p.streams] == [folder / f"movie_SBS_s2v_view{i}.mp4" for i in range(3)]
    assert p.exr_dir == folder and p.exr_name == "movie_SBS"
    p = plan([tmp_path / "movie_SBS.mp4"], {"export": "disparity"})  # EXRs only
    assert p.pack == "none" and p.streams == () and p.paths == (folder,)


def test_frames_and_image_sources(tmp_path):
    p = plan([tmp_path / "m.mp4"], {"views": 2, "pack": "frames"})
    assert [s.kind for s in p.streams] == ["sequence"] * 2 and p.image_ext == ".png"
    src = info("frames", None, "shot", names=["a", "b"], dtype=np.uint16)
    p = plan([tmp_path / "shot"], {"views": 2, "pack": "separate"}, src, image_ext=".tif")
    assert p.streams[0].kind == "sequence" and p.image_dtype == np.uint16 and p.frame_names == ("a", "b")
    pair = info("pair", None, "x_L")
    p = plan([tmp_path / "x_L.png", tmp_path / "x_R.png"], {"positions": (0.5,)}, pair)
    assert p.streams[0].path == tmp_path / "x_s2v_p0.5.png" and p.streams[0].kind == "image"


def test_output_file_name_and_preview_folders(tmp_path):
    out = tmp_path / "o" / "film.mkv"
    p = plan([tmp_path / "m.mp4"], {"positions": (0, 1), "preview": True}, output=out)
    assert p.streams[0].path == out and p.preview_dir == out.parent / "film_preview"
    p = plan([tmp_path / "m.mp4"], {"preview": True})
    assert p.preview_dir == tmp_path / "movie_SBS_s2v_preview"
    p = plan([tmp_path / "m.mp4"], {"preview": True}, output=tmp_path / "dir")
    assert p.preview_dir == tmp_path / "dir" / "preview"


@pytest.mark.parametrize(
    "explicit,output,match",
    [
        ({"views": 3, "pack": "separate"}, "x.mp4", "this run writes 3 files: give a folder"),
        ({"positions": (0, 1)}, "x.png", "a video: give a matching file name"),
        ({"export": "disparity"}, "x.mp4", "EXRs only"),
        ({"views": 1, "pack": "frames"}, "x.mp4", "an image sequence"),
        ({"views": 9, "quilt_grid": (2, 2)}, None, "do not fit a 2x2 quilt"),
    ],
)
def test_impossible_requests_fail_before_the_first_frame(tmp_path, explicit, output, match):
    with pytest.raises(S2VError, match=match):
        plan([tmp_path / "m.mp4"], explicit, output=Path(tmp_path / output) if output else None)


def test_trailing_slash_means_a_folder(tmp_path):
    p = plan([tmp_path / "m.mp4"], {"views": 3, "pack": "separate"}, output=f"{tmp_path}/out.mkv/")
    assert [s.path.parent for s in p.streams] == [tmp_path / "out.mkv"] * 3


def test_unwritable_output_folder_fails_in_the_plan(tmp_path, monkeypatch):
    ro = tmp_path / "ro"
    ro.mkdir()
    real = outputs.os.access
    monkeypatch.setattr(outputs.os, "access", lambda path, mode: Path(path) != ro and real(path, mode))
    with pytest.raises(OutputError, match=f"cannot write into {ro}/new/deeper: {ro} is read-only"):
        plan([tmp_path / "m.mp4"], {"export": "disparity"}, output=ro / "new" / "deeper")
    (tmp_path / "file").write_text("x")
    with pytest.raises(OutputError, match="is a file, not a folder"):
        plan([tmp_path / "m.mp4"], {"export": "disparity"}, output=tmp_path / "file" / "sub")


def test_plates_keep_their_names_and_numbers(tmp_path):
    src = info("frames", None, "shot", names=["sh010.1001", "sh010.1002"], dtype=np.uint16)
    p = plan(
        [tmp_path / "shot"], {"views": 2, "pack": "frames", "export": "disparity"}, src, image_ext=".exr"
    )
    assert p.names is not None
    assert [p.names.view(i) for i in range(2)] == ["sh010.1001", "sh010.1002"]
    assert [p.names.exr(i) for i in range(2)] == ["sh010_disparity.1001", "sh010_disparity.1002"]
    p = plan([tmp_path / "shot"], {"export": "depth,confidence", "focal_px": 1.0, "baseline": 1.0}, src)
    assert p.names is not None and p.names.exr(1) == "sh010_depth.1002"
    p = plan([tmp_path / "shot"], {"export": "disparity", "name": "comp_####"}, src)
    assert p.names is not None and p.names.exr(0) == "comp_1001"


def test_videos_number_from_zero_or_the_frame_offset(tmp_path):
    p = plan([tmp_path / "m.mp4"], {"export": "disparity"})
    assert p.names is not None and p.names.exr(2) == "movie_SBS.000002"
    p = plan([tmp_path / "m.mp4"], {"export": "disparity", "frame_offset": 1001, "name": "m_disp.%04d"})
    assert p.names is not None and p.names.exr(2) == "m_disp.1003"
    names = FrameNames("clip", start=4, step=2, offset=1000)
    assert names.number(3) == 1010 and names.view(3) == "clip.001010"


@pytest.mark.parametrize("text", ["plain", "a.%04d.%04d", "x####y%d", "dir/x.####"])
def test_name_pattern_needs_one_placeholder(text):
    with pytest.raises(S2VError, match="one frame-number placeholder"):
        name_pattern(text)
    assert name_pattern("sh010.####") == "sh010.%04d" and name_pattern("a_%06d") == "a_%06d"

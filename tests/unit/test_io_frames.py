"""Still images (OpenImageIO) and frame-folder discovery."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from stereo2view.errors import InputError, OutputError
from stereo2view.io.frames import find_frames, read_image, write_image
from stereo2view.io.layouts import Layout, detect_layout, split_packed


def _ramp(h: int = 12, w: int = 16) -> np.ndarray:
    y, x = np.mgrid[0:h, 0:w].astype(np.float32)
    return np.stack([x / (w - 1), y / (h - 1), (x + y) / (w + h - 2)], axis=-1)  # (H, W, 3) in [0, 1]


@pytest.mark.parametrize(
    ("ext", "dtype", "tol"),
    [
        (".png", np.uint8, 0.5 / 255 + 1e-6),
        (".png", np.uint16, 0.5 / 65535 + 1e-7),
        (".tif", np.uint16, 0.5 / 65535 + 1e-7),
        (".tif", np.float32, 0.0),
        (".exr", np.float16, 1e-3),
        (".exr", np.float32, 0.0),
        (".jpg", np.uint8, 0.05),
    ],
)
def test_write_read_round_trip_keeps_bit_depth(tmp_path, ext, dtype, tol):
    img = _ramp()
    p = tmp_path / f"img{ext}"
    write_image(p, img, dtype)
    back, src_dtype = read_image(p)
    assert back.dtype == np.float32 and back.shape == img.shape
    assert src_dtype == np.dtype(dtype)
    assert np.abs(back - img).max() <= tol


def test_float_values_outside_unit_range_survive_exr(tmp_path):
    img = _ramp() * 4.0 - 1.0
    write_image(tmp_path / "hdr.exr", img, np.float32)
    back, _ = read_image(tmp_path / "hdr.exr")
    np.testing.assert_array_equal(back, img)


def test_nan_and_inf_in_float_files_are_read_as_finite_values(tmp_path, caplog, monkeypatch):
    """VFX plates may hold NaN or inf; every stage downstream needs numbers (the learned
    backends' optical-flow and lookup steps fail on NaN): NaN as 0, inf as the largest finite
    value, -inf as the smallest (or 0), with a warning."""
    import OpenImageIO as oiio

    img = _ramp() * 2.0
    img[1, 2] = (np.nan, 0.5, np.inf)
    img[3, 4, 1] = -np.inf
    path = tmp_path / "plate.exr"
    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), oiio.ImageSpec(img.shape[1], img.shape[0], 3, oiio.FLOAT))
    out.write_image(img)
    out.close()
    monkeypatch.setattr("stereo2view.io.frames._warned_nonfinite", False)
    with caplog.at_level("WARNING", logger="stereo2view.io.frames"):
        back, _ = read_image(path)
        read_image(path)  # a second such file: not another warning
    assert np.isfinite(back).all() and caplog.text.count("3 NaN or infinite") == 1
    finite = np.isfinite(img)
    np.testing.assert_array_equal(back[finite], img[finite])
    assert back[1, 2, 0] == 0.0 and back[1, 2, 2] == img[finite].max() and back[3, 4, 1] == 0.0


def test_integer_outputs_clip(tmp_path):
    img = np.full((4, 4, 3), 2.0, np.float32)
    img[0, 0] = -1.0
    write_image(tmp_path / "c.png", img)
    back, _ = read_image(tmp_path / "c.png")
    assert back.max() == 1.0 and back.min() == 0.0


def test_grey_is_expanded_and_alpha_dropped(tmp_path):
    grey = _ramp()[:, :, 0]
    write_image(tmp_path / "g.png", grey, np.uint16)
    back, _ = read_image(tmp_path / "g.png")
    assert back.shape == (*grey.shape, 3)
    np.testing.assert_allclose(back[:, :, 2], grey, atol=1e-4)
    rgba = np.concatenate([_ramp(), np.full((12, 16, 1), 0.5, np.float32)], axis=2)
    write_image(tmp_path / "a.png", rgba)
    back, _ = read_image(tmp_path / "a.png")
    assert back.shape == (12, 16, 3)
    np.testing.assert_allclose(back, _ramp(), atol=0.5 / 255 + 1e-6)


def test_write_is_atomic_and_leaves_no_temp(tmp_path):
    p = tmp_path / "out.png"
    write_image(p, _ramp())
    write_image(p, np.zeros((12, 16, 3), np.float32))
    assert os.listdir(tmp_path) == ["out.png"]
    assert read_image(p)[0].max() == 0.0
    with pytest.raises(OutputError):
        write_image(p, np.zeros((3, 4, 3), np.float32), np.int32)
    with pytest.raises(OutputError):
        write_image(tmp_path / "bad.png", np.zeros((4, 3, 5), np.float32))
    assert sorted(os.listdir(tmp_path)) == ["out.png"]


def test_read_errors_are_input_errors(tmp_path):
    with pytest.raises(InputError, match="not found"):
        read_image(tmp_path / "missing.png")
    (tmp_path / "broken.png").write_bytes(b"\x89PNG not really")
    with pytest.raises(InputError, match="broken.png"):
        read_image(tmp_path / "broken.png")


def test_jps_is_read_packed_right_eye_first(tmp_path):
    left, right = np.zeros((8, 8, 3), np.float32), np.ones((8, 8, 3), np.float32)
    p = tmp_path / "pair.jps"
    write_image(p, np.concatenate([right, left], axis=1))  # JPS: right eye on the left half
    img, dtype = read_image(p)
    assert img.shape == (8, 16, 3) and dtype == np.uint8
    lay, swap = detect_layout(p, img.shape[1], img.shape[0])
    got_left, got_right = split_packed(img, lay, swap)
    assert (lay, swap) == (Layout.SBS, True)
    assert got_left.mean() < 0.05 and got_right.mean() > 0.95


def test_real_jps_reads(dev_data):
    img, dtype = read_image(dev_data("sbs3d/demo_robot.jps"))
    assert img.shape == (1440, 3840, 3) and dtype == np.uint8


# -- find_frames --------------------------------------------------------------------------


def _touch(folder: Path, *names: str) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for n in names:
        write_image(folder / n, np.zeros((2, 2, 3), np.float32))


def test_left_right_subfolders_natural_sort(tmp_path):
    _touch(tmp_path / "left", "f2.png", "f10.png", "f1.png")
    _touch(tmp_path / "right", "r2.png", "r10.png", "r1.png")
    fs = find_frames(tmp_path)
    assert fs.kind == "pairs" and len(fs) == 3
    assert [(a.name, b.name) for a, b in fs.items] == [
        ("f1.png", "r1.png"),
        ("f2.png", "r2.png"),
        ("f10.png", "r10.png"),
    ]
    assert fs.names == ["f1", "f2", "f10"]


@pytest.mark.parametrize(
    "tags", [("_L", "_R"), ("-L", "-R"), (".L", ".R"), ("_l", "_r"), (".left", ".right")]
)
def test_eye_tagged_files(tmp_path, tags):
    lt, rt = tags
    _touch(tmp_path, *(f"shot_{i:04d}{t}.png" for i in (9, 10, 11) for t in (lt, rt)))
    fs = find_frames(tmp_path)
    assert fs.kind == "pairs"
    assert fs.names == ["shot_0009", "shot_0010", "shot_0011"]
    assert fs.items[0] == (tmp_path / f"shot_0009{lt}.png", tmp_path / f"shot_0009{rt}.png")


def test_packed_folder_ignores_hidden_and_non_images(tmp_path):
    _touch(tmp_path, "frame_2.png", "frame_10.png", "frame_1.jps", ".hidden.png")
    (tmp_path / "notes.txt").write_text("x")
    fs = find_frames(tmp_path)
    assert fs.kind == "packed"
    assert [p.name for p in fs.items] == ["frame_1.jps", "frame_2.png", "frame_10.png"]
    assert fs.names == ["frame_1", "frame_2", "frame_10"]


def test_unpaired_frame_is_named(tmp_path):
    _touch(tmp_path, "a_0001_L.png", "a_0001_R.png", "a_0002_L.png", "a_0003_L.png", "a_0003_R.png")
    with pytest.raises(InputError, match="a_0002_L.png"):
        find_frames(tmp_path)


def test_unpaired_in_subfolders_is_named(tmp_path):
    _touch(tmp_path / "left", "0001.png", "0002.png")
    _touch(tmp_path / "right", "0001.png")
    with pytest.raises(InputError, match="0002.png"):
        find_frames(tmp_path)


def test_empty_or_missing_folder(tmp_path):
    with pytest.raises(InputError, match="no images"):
        find_frames(tmp_path)
    with pytest.raises(InputError, match="not a folder"):
        find_frames(tmp_path / "nope")

"""open_stereo_source for every input kind, on tiny generated media."""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

from stereo2view.errors import InputError
from stereo2view.io.frames import write_image
from stereo2view.io.layouts import Layout, pack_pair
from stereo2view.io.source import open_stereo_source
from stereo2view.synthetic import stereo_frame_pair, write_test_video
from stereo2view.types import StereoPair

N, H, W = 12, 48, 64


def _pair(i: int = 0) -> tuple[np.ndarray, np.ndarray]:
    return stereo_frame_pair(i, W, H)


@pytest.fixture(scope="module")
def media(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("media")
    write_test_video(root / "sbs.mp4", [pack_pair(*_pair(i), "sbs") for i in range(N)], audio=True)
    write_test_video(root / "left.mp4", [_pair(i)[0] for i in range(N)], audio=True)
    write_test_video(root / "right.mp4", [_pair(i)[1] for i in range(N)])
    write_test_video(root / "short.mp4", [_pair(i)[1] for i in range(N - 4)])
    write_test_video(root / "small.mp4", [np.zeros((32, 48, 3), np.float32)] * N)
    return root


def _close(a: np.ndarray, b: np.ndarray, tol: float = 0.03) -> bool:
    return bool(np.abs(a - b).mean() < tol)


def test_packed_video(media):
    with open_stereo_source([media / "sbs.mp4"], start=1, frames=4, step=3) as src:
        info = src.info
        assert (info.kind, info.layout, info.swap_eyes) == (
            "video",
            Layout.SBS,
            False,
        )  # 128x48: aspect -> SBS
        assert (info.eye_width, info.eye_height, info.width, info.height) == (W, H, W, H)
        assert info.fps == Fraction(24) and info.output_fps == Fraction(8)
        assert info.frame_count == 4 and info.dtype == np.uint8
        assert info.audio_source == media / "sbs.mp4" and info.input_stem == "sbs"
        assert info.audio_start == pytest.approx(1 / 24)
        pairs = list(src)
    assert [p.index for p in pairs] == [1, 4, 7, 10]
    assert all(isinstance(p, StereoPair) and p.left.shape == (H, W, 3) for p in pairs)
    assert pairs[1].time == pytest.approx(4 / 24)
    ref_l, ref_r = _pair(4)
    assert _close(pairs[1].left, ref_l) and _close(pairs[1].right, ref_r)


def test_decoded_frames_convert_when_called(media):
    """A video's frames wait decoded (the integer frame, no float32 pair yet) until called; the
    pairs they make are those of plain iteration. A float source gives ready pairs."""
    with open_stereo_source([media / "sbs.mp4"], frames=3) as src:
        makers = list(src.decoded())
        plain = list(src)
    held = makers[0].args[0].image  # functools.partial over the decoded frame
    assert held.dtype == np.uint8 and held.shape == (H, 2 * W, 3)
    made = [m() for m in makers]
    assert [p.index for p in made] == [0, 1, 2]
    for a, b in zip(made, plain, strict=True):
        assert a.left.dtype == np.float32
        assert np.array_equal(a.left, b.left) and np.array_equal(a.right, b.right)
    with open_stereo_source([media / "left.mp4", media / "right.mp4"], frames=2) as src:
        two = [m() for m in src.decoded()]
        assert [p.index for p in two] == [p.index for p in src] == [0, 1]


def test_packed_video_explicit_layout_and_swap(media):
    with open_stereo_source([media / "sbs.mp4"], layout="sbs", swap_eyes=True, frames=1) as src:
        assert src.info.swap_eyes
        (p,) = list(src)
    ref_l, ref_r = _pair(0)
    assert _close(p.left, ref_r) and _close(p.right, ref_l)
    with open_stereo_source([media / "sbs.mp4"], layout="tab", frames=1) as src:
        assert (src.info.eye_width, src.info.eye_height) == (2 * W, H // 2)
    with pytest.raises(InputError, match="unknown layout"):
        open_stereo_source([media / "sbs.mp4"], layout="anaglyph")


def test_two_videos(media):
    with open_stereo_source([media / "left.mp4", media / "right.mp4"], start=10) as src:
        info = src.info
        assert (info.kind, info.layout, info.frame_count) == ("two_videos", None, 2)
        assert info.audio_source == media / "left.mp4"
        pairs = list(src)
    assert [p.index for p in pairs] == [10, 11]
    assert _close(pairs[0].left, _pair(10)[0]) and _close(pairs[0].right, _pair(10)[1])


def test_two_videos_must_match(media):
    with pytest.raises(InputError, match="differ in length"):
        open_stereo_source([media / "left.mp4", media / "short.mp4"])
    with pytest.raises(InputError, match="differ in size"):
        open_stereo_source([media / "left.mp4", media / "small.mp4"])


def test_frame_folder_pairs(tmp_path):
    for i in range(5):
        left, right = _pair(i)
        write_image(tmp_path / f"shot_{i:03d}_L.png", left, np.uint16)
        write_image(tmp_path / f"shot_{i:03d}_R.png", right, np.uint16)
    with open_stereo_source([tmp_path], start=1, step=2) as src:
        info = src.info
        assert (info.kind, info.frame_count, info.dtype, info.fps) == ("frames", 2, np.uint16, None)
        assert info.frame_names == ["shot_001", "shot_003"]
        assert info.frame_paths == [tmp_path / "shot_001_L.png", tmp_path / "shot_003_L.png"]
        assert info.input_stem == tmp_path.name
        pairs = list(src)
    assert [p.index for p in pairs] == [1, 3]
    np.testing.assert_allclose(pairs[1].left, _pair(3)[0], atol=1e-4)
    np.testing.assert_allclose(pairs[1].right, _pair(3)[1], atol=1e-4)


def test_frame_folder_packed_uses_folder_tag(tmp_path):
    folder = tmp_path / "clip_HTAB"  # 64x48 frames: the aspect ratio alone would say HSBS
    folder.mkdir()
    for i in range(3):
        write_image(folder / f"f{i}.png", pack_pair(*_pair(i), "htab"))
    write_image(folder / "f3.png", np.zeros((H + 2, W, 3), np.float32))
    with open_stereo_source([folder], frames=3) as src:
        assert (src.info.layout, src.info.eye_height, src.info.eye_width) == (Layout.HTAB, H // 2, W)
        p = list(src)[2]
    assert p.left.shape == (H // 2, W, 3)
    with open_stereo_source([folder]) as src, pytest.raises(InputError, match="differs from the first"):
        list(src)  # a frame of another size is an error, not a silent drop


def test_image_pair_and_swap(tmp_path):
    left, right = _pair(0)
    write_image(tmp_path / "a.png", left)
    write_image(tmp_path / "b.png", right)
    with open_stereo_source([tmp_path / "a.png", tmp_path / "b.png"]) as src:
        assert (src.info.kind, src.info.frame_count, src.info.frame_names) == ("pair", 1, ["a"])
        (p,) = list(src)
    np.testing.assert_allclose(p.left, left, atol=1 / 255)
    with open_stereo_source([tmp_path / "a.png", tmp_path / "b.png"], swap_eyes=True) as src:
        (p,) = list(src)
    np.testing.assert_allclose(p.left, right, atol=1 / 255)
    write_image(tmp_path / "c.png", np.zeros((H + 2, W, 3), np.float32))
    with pytest.raises(InputError, match="differ in size"):
        open_stereo_source([tmp_path / "a.png", tmp_path / "c.png"])


def test_packed_image_and_jps(tmp_path):
    left, right = _pair(0)
    write_image(tmp_path / "still_HSBS.png", pack_pair(left, right, "hsbs"))
    with open_stereo_source([tmp_path / "still_HSBS.png"]) as src:
        assert (src.info.kind, src.info.layout, src.info.eye_width) == ("packed_image", Layout.HSBS, W // 2)
        (p,) = list(src)
    assert p.left.shape == (H, W // 2, 3)  # squeezed eyes are not unsqueezed
    write_image(tmp_path / "still.jps", np.concatenate([right, left], axis=1), np.uint8)
    with open_stereo_source([tmp_path / "still.jps"]) as src:
        assert (src.info.layout, src.info.swap_eyes) == (Layout.SBS, True)
        (p,) = list(src)
    assert _close(p.left, left) and _close(p.right, right)
    with open_stereo_source([tmp_path / "still.jps"], layout="sbs") as src:
        assert src.info.swap_eyes  # an explicit layout keeps the JPS eye order


def test_bad_inputs(tmp_path, media):
    with pytest.raises(InputError, match="not found"):
        open_stereo_source([tmp_path / "nope.mp4"])
    with pytest.raises(InputError, match="one or two inputs"):
        open_stereo_source([])
    (tmp_path / "x.txt").write_text("x")
    with pytest.raises(InputError, match="unrecognised"):
        open_stereo_source([tmp_path / "x.txt"])
    with pytest.raises(InputError, match="two videos or two images"):
        open_stereo_source([media / "left.mp4", tmp_path / "x.txt"])
    with pytest.raises(InputError, match="past the end"):
        open_stereo_source([media / "sbs.mp4"], start=100)
    with pytest.raises(InputError, match="step"):
        open_stereo_source([media / "sbs.mp4"], step=0)


def test_real_sbs_clip_first_frame(dev_data):
    with open_stereo_source([dev_data("sbs3d/MaryOculus.mp4")], frames=1) as src:
        assert (src.info.layout, src.info.eye_width, src.info.eye_height) == (Layout.SBS, 1024, 1024)
        (p,) = list(src)
    assert p.left.shape == (1024, 1024, 3)

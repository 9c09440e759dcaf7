"""Layouts: split/pack round trips, eye order, quilt placement, layout detection."""

from __future__ import annotations

import numpy as np
import pytest

from stereo2view.errors import InputError
from stereo2view.io.layouts import (
    Layout,
    default_quilt_grid,
    detect_layout,
    layout_from_aspect,
    layout_from_metadata,
    layout_from_tags,
    pack_pair,
    quilt,
    split_packed,
)


def _views(h: int = 6, w: int = 8) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    return rng.random((h, w, 3), dtype=np.float32), rng.random((h, w, 3), dtype=np.float32)


@pytest.mark.parametrize("layout", [Layout.SBS, Layout.TAB])
def test_full_layouts_round_trip_exactly(layout):
    a, b = _views()
    frame = pack_pair(a, b, layout)
    assert frame.shape == ((6, 16, 3) if layout is Layout.SBS else (12, 8, 3))
    left, right = split_packed(frame, layout)
    np.testing.assert_array_equal(left, a)
    np.testing.assert_array_equal(right, b)


@pytest.mark.parametrize("layout", ["hsbs", "htab"])
def test_half_layouts_keep_frame_size_and_split_squeezed(layout):
    # Constant-per-column (hsbs) / per-row (htab) views survive INTER_AREA halving exactly.
    a = np.zeros((6, 8, 3), np.float32)
    b = np.ones((6, 8, 3), np.float32) * 0.5
    frame = pack_pair(a, b, layout)
    assert frame.shape == (6, 8, 3)
    left, right = split_packed(frame, layout)
    assert left.shape == ((6, 4, 3) if layout == "hsbs" else (3, 8, 3))  # squeezed, not unsqueezed
    np.testing.assert_allclose(left, 0.0)
    np.testing.assert_allclose(right, 0.5)


def test_half_pack_is_area_average():
    a = np.arange(8, dtype=np.float32).reshape(1, 8, 1).repeat(2, axis=0).repeat(3, axis=2)  # (2, 8, 3)
    frame = pack_pair(a, a, Layout.HSBS)
    np.testing.assert_allclose(frame[0, :4, 0], [0.5, 2.5, 4.5, 6.5])


def test_swap_eyes_exchanges_halves():
    a, b = _views()
    frame = pack_pair(a, b, "sbs")
    left, right = split_packed(frame, "sbs", swap_eyes=True)
    np.testing.assert_array_equal(left, b)
    np.testing.assert_array_equal(right, a)


def test_odd_split_dimension_is_input_error():
    with pytest.raises(InputError, match="odd width 7"):
        split_packed(np.zeros((4, 7, 3), np.float32), Layout.SBS)
    with pytest.raises(InputError, match="odd height 5"):
        split_packed(np.zeros((5, 4, 3), np.float32), "htab")
    with pytest.raises(InputError, match="unknown stereo layout"):
        split_packed(np.zeros((4, 4, 3), np.float32), "checkerboard")


def test_quilt_view0_bottom_left_last_top_right_and_suffix():
    h, w, cols, rows = 3, 4, 3, 2
    views = [np.full((h, w, 3), i, np.float32) for i in range(cols * rows)]
    img, suffix = quilt(views, cols, rows)
    assert img.shape == (rows * h, cols * w, 3)
    assert img[-1, 0, 0] == 0  # view 0: bottom-left
    assert img[-1, w, 0] == 1  # view 1: right of it
    assert img[0, 0, 0] == cols  # first view of the upper row: top-left
    assert img[0, -1, 0] == cols * rows - 1  # last view: top-right
    assert suffix == "_qs3x2a1.333"


def test_quilt_partial_and_errors():
    views = [np.ones((2, 2, 3), np.float32)] * 5
    img, _ = quilt(views, 3, 2)
    assert img[0, -2:, 0].tolist() == [0, 0]  # the unused top-right tile stays empty
    with pytest.raises(InputError):
        quilt(views, 2, 2)


@pytest.mark.parametrize(
    ("n", "grid"), [(45, (5, 9)), (48, (8, 6)), (1, (1, 1)), (2, (2, 1)), (9, (3, 3)), (10, (4, 3))]
)
def test_default_quilt_grid(n, grid):
    cols, rows = default_quilt_grid(n)
    assert (cols, rows) == grid
    assert cols * rows >= n


@pytest.mark.parametrize(
    ("name", "expected"),
    [
        ("movie_SBS.mkv", (Layout.SBS, False)),
        ("movie.hsbs.mp4", (Layout.HSBS, False)),
        ("Movie.Half-SBS.mkv", (Layout.HSBS, False)),
        ("clip-TB.mp4", (Layout.TAB, False)),
        ("clip_tab.mp4", (Layout.TAB, False)),
        ("clip_HTAB.mp4", (Layout.HTAB, False)),
        ("clip_htb.mp4", (Layout.HTAB, False)),
        ("clip HOU.mp4", (Layout.HTAB, False)),
        ("shot_LR.png", (Layout.SBS, False)),
        ("shot_RL.png", (Layout.SBS, True)),
        ("shot_HSBS_RL.png", (Layout.HSBS, True)),
        ("SBS", (Layout.SBS, False)),
    ],
)
def test_layout_from_tags(name, expected):
    assert layout_from_tags(name) == expected


@pytest.mark.parametrize("name", ["sbsmovie.mp4", "moviesbs.mp4", "tablet.png", "world.mp4", "clip_LRx.mp4"])
def test_tags_must_be_delimited(name):
    assert layout_from_tags(name) is None


@pytest.mark.parametrize(
    ("md", "expected"),
    [
        ({"stereo_mode": "left_right"}, (Layout.SBS, False)),
        ({"STEREO_MODE": "right_left"}, (Layout.SBS, True)),
        ({"stereo_mode": "top_bottom"}, (Layout.TAB, False)),
        ({"stereo_mode": "bottom_top"}, (Layout.TAB, True)),
        ({"stereo_mode": "side_by_side_left"}, (Layout.SBS, False)),
        ({"stereo_mode": "side_by_side_right"}, (Layout.SBS, True)),
        ({"stereo_mode": "top_bottom_left"}, (Layout.TAB, False)),
        ({"stereo_mode": "top_bottom_right"}, (Layout.TAB, True)),
        ({"stereo_mode": "1"}, (Layout.SBS, False)),
        ({"stereo_mode": "11"}, (Layout.SBS, True)),
        ({"stereo_mode": 3}, (Layout.TAB, False)),
        ({"stereo3d_type": "side_by_side", "stereo3d_inverted": "1"}, (Layout.SBS, True)),
        ({"stereo_mode": "mono"}, None),
        ({}, None),
        (None, None),
    ],
)
def test_layout_from_metadata(md, expected):
    assert layout_from_metadata(md) == expected


@pytest.mark.parametrize(
    ("w", "h", "expected"),
    [
        (3840, 1080, Layout.SBS),
        (2048, 1024, Layout.SBS),
        (3840, 1440, Layout.SBS),
        (1920, 800, Layout.HSBS),
        (3840, 1600, Layout.SBS),
        (1280, 480, Layout.SBS),
        (1920, 1080, Layout.HSBS),
        (1440, 1080, Layout.HSBS),
        (1920, 2160, Layout.TAB),
        (3840, 3840, Layout.TAB),
        (64, 48, Layout.HSBS),
        (128, 48, Layout.SBS),
    ],
)
def test_layout_from_aspect(w, h, expected):
    assert layout_from_aspect(w, h) == expected


def test_detect_layout_precedence():
    md = {"stereo_mode": "top_bottom"}
    assert detect_layout("a_SBS.mkv", 1920, 1080, md) == (Layout.SBS, False)  # tag beats metadata
    assert detect_layout("a.mkv", 1920, 1080, md) == (Layout.TAB, False)  # metadata beats aspect
    assert detect_layout("a.mkv", 1920, 1080, None) == (Layout.HSBS, False)  # aspect
    assert detect_layout("robot.jps", 3840, 1440, None) == (Layout.SBS, True)  # JPS: right eye first


def test_anaglyph_dubois_matches_the_published_matrix():
    """Dubois red-cyan (ffmpeg stereo3d arcd): hand-computed pixels; clipping; dtype kept."""
    from stereo2view.io.layouts import anaglyph

    left = np.zeros((1, 3, 3), np.float32)
    right = np.zeros((1, 3, 3), np.float32)
    left[0, 0] = (1, 0, 0)  # pure red in the left eye only
    right[0, 1] = (0, 0, 1)  # pure blue in the right eye only
    left[0, 2] = right[0, 2] = (1, 1, 1)  # white in both: clipped into [0, 1]
    out = anaglyph(left, right)
    np.testing.assert_allclose(out[0, 0], np.array([29891, 0, 0]) / 65536, atol=1e-6)  # G, B < 0 -> 0
    np.testing.assert_allclose(out[0, 1], np.array([0, 0, 80373 / 65536]).clip(0, 1), atol=1e-6)
    r = (29891 + 32800 + 11559 - 2849 - 5763 - 102) / 65536
    g = (-2627 - 2479 - 1033 + 24804 + 48080 - 1209) / 65536
    np.testing.assert_allclose(out[0, 2], [min(r, 1), min(g, 1), 1.0], atol=1e-6)
    u8 = anaglyph((left * 255).astype(np.uint8), (right * 255).astype(np.uint8))
    assert u8.dtype == np.uint8 and u8[0, 0, 0] == round(255 * 29891 / 65536)
    with pytest.raises(ValueError):
        anaglyph(left, right, "nope")

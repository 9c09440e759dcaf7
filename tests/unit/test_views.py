"""View synthesis: positions, exact shifts, background-side filling, Middlebury PSNR (skips if absent)."""

from dataclasses import replace

import cv2
import numpy as np
import pytest

from stereo2view.disparity.postprocess import fill_from_background
from stereo2view.errors import S2VError
from stereo2view.synthesis.views import (
    SynthesisConfig,
    evenly_spaced_positions,
    synthesize_view,
    synthesize_views,
)
from stereo2view.types import Disparity, DisparityRange, StereoPair, View


def make_disp(dl, dr):
    ones, valid = np.ones(dl.shape, np.float32), np.ones(dl.shape, bool)
    return Disparity(dl, dr, ones, valid, ones, valid, DisparityRange(-20, 20), "test")


def const_pair(d, h=4, w=24):
    rng = np.random.default_rng(3)
    tex = rng.uniform(0, 1, (h, w + 40, 3)).astype(np.float32)
    x = np.arange(w) + 20
    pair = StereoPair(tex[:, x].copy(), tex[:, x + d].copy())  # x_L = x_R + d
    dm = np.full((h, w), d, np.float32)
    return pair, make_disp(dm, dm.copy()), tex


def test_positions():
    assert evenly_spaced_positions(2) == [0.0, 1.0]
    assert evenly_spaced_positions(5) == [0.0, 0.25, 0.5, 0.75, 1.0]
    with pytest.raises(S2VError):
        evenly_spaced_positions(1)


def test_endpoints_return_the_source_views():
    pair, disp, _ = const_pair(4)
    v0, v1 = synthesize_views(pair, disp, [0.0, 1.0])
    assert isinstance(v0, View) and v0.position == 0.0
    np.testing.assert_array_equal(v0.image, pair.left)
    np.testing.assert_array_equal(v1.image, pair.right)
    assert not v0.holes.any() and not v1.holes.any()


@pytest.mark.parametrize(("d", "p"), [(4, 0.5), (-6, 0.5), (4, 0.25), (-4, 1.5), (4, -0.5)])
def test_constant_disparity_view_is_the_shifted_texture(d, p):
    pair, disp, tex = const_pair(d)
    v = synthesize_view(pair, disp, p)
    assert v.image.shape == pair.left.shape and v.image.dtype == np.float32
    k = int(p * d)  # view p sees left column x at x - p d (an integer in these cases)
    seen = ~v.holes
    np.testing.assert_allclose(v.image[seen], tex[:, np.arange(24) + 20 + k][seen], atol=1e-6)
    if 0 < p < 1:
        assert not v.holes.any()  # each view fills the other's exposed border
    else:
        assert v.holes.sum(axis=1).tolist() == [abs(round((p - (p > 1)) * d))] * 4


def test_disocclusion_filled_from_background():
    h, w = 3, 30
    bg_col, fg_col = 0.2, 0.9
    left = np.full((h, w, 3), bg_col, np.float32)
    right = left.copy()
    left[:, 10:20] = fg_col  # object at d = 6 over a background at d = 0
    right[:, 4:14] = fg_col  # so background 10..13 is seen by neither view
    dl = np.zeros((h, w), np.float32)
    dl[:, 10:20] = 6
    dr = np.zeros((h, w), np.float32)
    dr[:, 4:14] = 6
    pair = StereoPair(left, right)
    v = synthesize_view(pair, make_disp(dl, dr), -0.5)  # the object moves to 13..22
    assert np.nonzero(v.holes[0])[0].tolist() == [10, 11, 12]
    np.testing.assert_allclose(v.image[v.holes], bg_col, atol=1e-6)  # never the foreground
    np.testing.assert_allclose(v.image[:, 13:23], fg_col, atol=1e-6)


def test_bad_input_raises():
    pair, disp, _ = const_pair(2)
    with pytest.raises(S2VError):
        synthesize_view(pair, disp, float("nan"))
    with pytest.raises(S2VError):
        SynthesisConfig(hole_fill="smear")
    small = StereoPair(pair.left[:, :10].copy(), pair.right[:, :10].copy())
    with pytest.raises(S2VError):
        synthesize_view(small, disp, 0.5)


@pytest.mark.slow
@pytest.mark.parametrize("scene", ["Aloe"])
def test_middlebury_midpoint_psnr_with_gt_disparity(scene, dev_data):
    mb = dev_data(f"middlebury2006_third/{scene}").parent

    def rgb(name):
        return np.ascontiguousarray(cv2.imread(str(mb / scene / name))[:, :, ::-1], dtype=np.float32) / 255

    maps = []
    for name in ("disp1.png", "disp5.png"):
        raw = cv2.imread(str(mb / scene / name), cv2.IMREAD_GRAYSCALE).astype(np.float32) / 3.0
        maps.append(fill_from_background(raw, raw > 0))
    pair = StereoPair(rgb("view1.png"), rgb("view5.png"))
    v = synthesize_view(pair, make_disp(*maps), 0.5)
    mse = float(np.mean((v.image - rgb("view3.png")) ** 2))
    assert 10 * np.log10(1 / mse) > 33.5  # measured 34.3 dB


def layered_scene(h=40, w=96, seed=5):
    """Textured background at d = -3 with a slanted near box (d 6..9): depth edges both ways."""
    rng = np.random.default_rng(seed)
    left = rng.uniform(0, 1, (h, w, 3)).astype(np.float32)
    right = rng.uniform(0, 1, (h, w, 3)).astype(np.float32)
    dl = np.full((h, w), -3.0, np.float32)
    dl[8:30, 30:60] = np.linspace(6, 9, 30, dtype=np.float32)[None, :]
    dr = np.full((h, w), -3.0, np.float32)
    dr[8:30, 24:52] = np.linspace(6, 9, 28, dtype=np.float32)[None, :]
    return StereoPair(left, right), make_disp(dl, dr)


@pytest.mark.parametrize("hole_blend", [0, 2])
def test_compiled_engine_matches_numpy_reference(hole_blend):
    pair, disp = layered_scene()
    positions = [0.3, -0.25, 0.5, 1.25, 0.8]
    cfg = SynthesisConfig(hole_blend=hole_blend, extrap_trim=0)  # the numpy reference does not trim
    fast = synthesize_views(pair, disp, positions, cfg)
    ref = synthesize_views(pair, disp, positions, replace(cfg, engine="numpy"))
    for f, r in zip(fast, ref, strict=True):
        assert f.position == r.position
        assert np.array_equal(f.holes, r.holes)
        assert f.holes.any() or 0 <= f.position <= 1  # extrapolation opens holes
        err = np.abs(f.image - r.image)
        assert err.mean() < 1e-4 and err.max() < 0.1  # same model; float order differs at mixed pixels


def test_views_of_one_call_equal_views_rendered_alone():
    pair, disp = layered_scene()
    positions = [0.25, 1.25, 0.25, 0.0, 0.75]
    together = synthesize_views(pair, disp, positions)
    for p, v in zip(positions, together, strict=True):
        alone = synthesize_view(pair, disp, p)
        assert v.position == p
        assert np.array_equal(v.image, alone.image) and np.array_equal(v.holes, alone.holes)
    assert together[0].image is not together[2].image  # a repeated position is its own array


def test_extrapolation_trims_the_mixed_background_pixel_beside_a_disocclusion():
    """A light 1-px seam (mixed colour) on the background beside a near box: extrapolated, the
    default fill does not smear it across the disocclusion; without the trim it does."""
    h, w = 12, 64
    left = np.full((h, w, 3), 0.2, np.float32)
    left[:, 20:30] = 0.9  # near box, d = 8
    left[:, 19] = 0.6  # mixed edge pixel, on the background (d = 0), left of the box
    dl = np.zeros((h, w), np.float32)
    dl[:, 20:30] = 8.0
    pair = StereoPair(left, left.copy())
    disp = make_disp(dl, dl.copy())  # both sources alike: the test is about the fill
    holes_fill = {}
    for trim in (0, 1):
        v = synthesize_view(pair, disp, -0.5, SynthesisConfig(extrap_trim=trim, hole_blend=0))
        holes_fill[trim] = v.image[:, v.holes[0]] if v.holes.any() else None
        assert v.holes.any()
    assert np.allclose(holes_fill[0], 0.6)  # the seam copied across the hole
    assert np.allclose(holes_fill[1], 0.2)  # the background behind it


@pytest.mark.parametrize("engine", ["compiled", "numpy"])
def test_views_that_agree_within_two_px_are_mixed_by_default(engine):
    """Two views of one flat surface whose maps differ by 1.5 px (noise of an estimate): by default
    the middle view averages both (``agree_tol`` 2 px); with 1 px the nearer map's view wins."""
    h, w = 6, 40
    pair = StereoPair(np.full((h, w, 3), 0.2, np.float32), np.full((h, w, 3), 0.6, np.float32))
    disp = make_disp(np.full((h, w), 4.0, np.float32), np.full((h, w), 5.5, np.float32))
    inner = (slice(None), slice(10, 30))  # both warps cover it
    mixed = synthesize_view(pair, disp, 0.5, SynthesisConfig(engine=engine)).image[inner]
    np.testing.assert_allclose(mixed, 0.4, atol=1e-5)
    nearer = synthesize_view(pair, disp, 0.5, SynthesisConfig(engine=engine, agree_tol=1.0)).image[inner]
    np.testing.assert_allclose(nearer, 0.6, atol=1e-5)

"""The procedural generator's ground truth is exact: warping one view onto the other agrees."""

import cv2
import numpy as np
import pytest

from stereo2view.training.data import make_batch
from stereo2view.training.scenes import (
    SceneConfig,
    degrade_pair,
    render_scene,
    sample_scene_range,
    sample_search_range,
)
from stereo2view.training.textures import TexturePool


@pytest.fixture(scope="module")
def pool():
    return TexturePool(root=None, use_skimage=True)


def _warp_error(src: np.ndarray, dst: np.ndarray, disp: np.ndarray, sign: int, vis: np.ndarray) -> float:
    h, w = disp.shape
    xs = (np.arange(w)[None, :] + sign * disp).astype(np.float32)
    ys = np.repeat(np.arange(h, dtype=np.float32)[:, None], w, 1)
    warped = cv2.remap(src, xs, ys, cv2.INTER_LINEAR)
    return float(np.abs(warped - dst)[vis].mean())


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_ground_truth_warps_views_onto_each_other(pool, seed):
    rng = np.random.default_rng(seed)
    cfg = SceneConfig(height=96, width=160)
    search = sample_search_range(rng, cfg.width)
    lo, hi = sample_scene_range(rng, search)
    sc = render_scene(rng, (lo, hi), pool, cfg)
    assert sc.left.shape == (96, 160, 3) and sc.disp_left.shape == (96, 160)
    assert sc.disp_left.min() >= lo - 1e-4 and sc.disp_left.max() <= hi + 1e-4
    # Left pixel x sees the right view at x - d; right pixel x sees the left view at x + d.
    assert _warp_error(sc.right, sc.left, sc.disp_left, -1, ~sc.occ_left) < 0.03
    assert _warp_error(sc.left, sc.right, sc.disp_right, +1, ~sc.occ_right) < 0.03
    assert 0.5 < (~sc.occ_left).mean() <= 1.0


def test_both_signs_and_determinism(pool):
    signs = set()
    for seed in range(30):
        rng = np.random.default_rng(seed)
        lo, hi = sample_search_range(rng, 384)
        assert lo < hi and max(abs(lo), abs(hi)) <= 192
        signs.update({np.sign(lo), np.sign(hi)})
    assert {-1, 1} <= signs
    a = make_batch(np.random.default_rng([5, 7]), pool, 2, SceneConfig(height=64, width=128))
    b = make_batch(np.random.default_rng([5, 7]), pool, 2, SceneConfig(height=64, width=128))
    assert a.drange == b.drange and np.array_equal(a.left.numpy(), b.left.numpy())


def test_nearer_layer_occludes(pool):
    # A scene's z-buffer keeps the larger disparity wherever layers overlap.
    rng = np.random.default_rng(11)
    sc = render_scene(rng, (-20.0, 20.0), pool, SceneConfig(height=64, width=128, min_layers=6))
    # Right-view GT must equal the left GT at the matching pixel wherever both are visible.
    h, w = sc.disp_left.shape
    ys, xs = np.nonzero(~sc.occ_left)
    xr = np.round(xs - sc.disp_left[ys, xs]).astype(int)
    inside = (xr >= 0) & (xr < w)
    diff = np.abs(sc.disp_right[ys[inside], xr[inside]] - sc.disp_left[ys[inside], xs[inside]])
    assert np.median(diff) < 0.2


def test_degradations_are_asymmetric_and_bounded(pool):
    rng = np.random.default_rng(3)
    sc = render_scene(rng, (0.0, 30.0), pool, SceneConfig(height=64, width=128))
    left, right = degrade_pair(rng, sc.left, sc.left.copy())
    assert left.dtype == np.float32 and left.min() >= 0 and left.max() <= 1
    assert not np.allclose(left, right)

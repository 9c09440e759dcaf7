"""The previous frame's maps carried onto the next: static, panned, changed content; and the
learned backend's maps with a prior from frame to frame."""

from __future__ import annotations

import numpy as np
import pytest

from stereo2view.disparity.base import create_backend
from stereo2view.synthetic import synthetic_pair
from stereo2view.temporal_prior import PriorChain, TemporalPrior
from stereo2view.types import DisparityRange, StereoPair

H, W = 96, 160
RANGE = DisparityRange(-16, 16)


def _texture(seed: int = 0, w: int = W) -> np.ndarray:
    import cv2

    rng = np.random.default_rng(seed)
    return cv2.GaussianBlur(rng.random((H, w, 3)).astype(np.float32), (0, 0), 1.5)


def _grainy(pair: StereoPair, rng: np.random.Generator) -> tuple[StereoPair, StereoPair]:
    """Two frames of ``pair``'s static scene, each under its own sensor grain (sigma 0.015)."""

    def frame(i: int) -> StereoPair:
        l, r = (
            np.clip(x + rng.normal(0, 0.015, x.shape), 0, 1).astype(np.float32)
            for x in (pair.left, pair.right)
        )
        return StereoPair(l, r, index=i)

    return frame(0), frame(1)


def test_a_static_frame_gets_the_previous_maps_unresampled():
    img = _texture()
    d_l = np.linspace(-5, 5, W, dtype=np.float32)[None].repeat(H, 0)
    chain = PriorChain()
    assert chain.prior(StereoPair(img, img, index=0)) is None  # no previous frame yet
    chain.update(StereoPair(img, img, index=0), TemporalPrior(d_l, d_l + 1))
    prior = chain.prior(StereoPair(img, img, index=1))
    assert isinstance(prior, TemporalPrior) and prior.shape == (H, W)
    np.testing.assert_array_equal(prior.left, d_l)
    np.testing.assert_array_equal(prior.right, d_l + 1)
    assert chain.prior(StereoPair(img, img, index=1)) is None  # handed on once
    chain.update(StereoPair(img, img, index=1), TemporalPrior(d_l, d_l + 1))
    chain.reset()
    assert chain.prior(StereoPair(img, img, index=2)) is None


def test_a_pan_carries_the_maps_with_the_scene_and_changed_pixels_get_none():
    wide = _texture(1, W + 8)
    prev, cur = wide[:, 4 : W + 4], wide[:, 0:W]  # the camera pans: cur(x) = prev(x - 4)
    xs = np.arange(W + 8, dtype=np.float32)
    d_wide = np.broadcast_to(0.05 * xs, (H, W + 8)).astype(np.float32)  # moves with the scene
    chain = PriorChain()
    chain.update(
        StereoPair(prev, prev, index=0),
        TemporalPrior(d_wide[:, 4 : W + 4].copy(), d_wide[:, 4 : W + 4].copy()),
    )
    changed = cur.copy()
    changed[30:60, 60:100] = 1.0  # something new (white) appears
    prior = chain.prior(StereoPair(changed, changed, index=1))
    assert prior is not None
    inner = (slice(8, 24), slice(16, W - 16))
    err = np.abs(prior.left[inner] - d_wide[:, 0:W][inner])
    assert np.nanmean(err) < 0.05 and np.isfinite(prior.left[inner]).mean() > 0.95
    assert np.isnan(prior.left[34:56, 64:96]).all() and np.isnan(prior.right[34:56, 64:96]).all()


def test_checks():
    img = _texture()
    chain = PriorChain()
    with pytest.raises(ValueError, match="do not match"):
        chain.update(
            StereoPair(img, img, index=0),
            TemporalPrior(np.zeros((H, W - 1), np.float32), np.zeros((H, W - 1), np.float32)),
        )
    with pytest.raises(ValueError, match="alike"):
        TemporalPrior(np.zeros((H, W), np.float32), np.zeros((H, W + 1), np.float32))
    with pytest.raises(ValueError, match="change"):
        PriorChain(change=0)
    chain.update(
        StereoPair(img, img, index=0),
        TemporalPrior(np.zeros((H, W), np.float32), np.zeros((H, W), np.float32)),
    )
    small = img[:-8]
    assert chain.prior(StereoPair(small, small, index=1)) is None  # another size: no prior


def test_learned_maps_move_less_between_noisy_frames_with_the_prior():
    """Two frames of a static scene under independent grain: with the first frame's maps as the
    prior, the second frame's maps stay closer to the first (the flicker the prior exists for),
    and no less accurate."""
    backend = create_backend("learned", device="cpu")
    pair, gt = synthetic_pair(256, 128, DisparityRange(-12, 12), seed=2)
    a, b = _grainy(pair, np.random.default_rng(0))
    first, carry = backend.estimate_with_carry(a, RANGE)
    chain = PriorChain()
    chain.update(a, carry)
    prior = chain.prior(b)
    assert prior is not None
    free, held = backend.estimate(b, RANGE), backend.estimate(b, RANGE, prior=prior)
    moved_free, moved_held = (np.abs(x.left - first.left).mean() for x in (free, held))
    assert moved_held < 0.5 * moved_free
    assert np.abs(held.left - gt).mean() < np.abs(free.left - gt).mean() + 0.05
    with pytest.raises(ValueError, match="prior"):
        backend.estimate(b, RANGE, prior=prior.rows(0, 64))


def test_without_flow_the_maps_stay_and_what_moved_gets_none():
    rng = np.random.default_rng(2)
    blocks = rng.integers(0, 2, (H // 4, (W + 8) // 4)).astype(np.float32)  # 4x4 px squares
    wide = np.repeat(np.repeat(blocks, 4, 0), 4, 1)[..., None].repeat(3, 2)
    prev, cur = wide[:, 4 : W + 4], wide[:, 0:W]
    d = np.full((H, W), 3.0, np.float32)
    chain = PriorChain(flow=False)
    chain.update(StereoPair(prev, prev, index=0), TemporalPrior(d, d))
    prior = chain.prior(StereoPair(cur, cur, index=1))
    assert prior is not None and np.isnan(prior.left).mean() > 0.9  # the pan changed the image
    chain.update(StereoPair(cur, cur, index=1), TemporalPrior(d, d))
    prior = chain.prior(StereoPair(cur, cur, index=2))
    assert prior is not None and np.array_equal(prior.left, d)


def test_a_prior_reaches_every_row_strip():
    """Frames in row strips take the prior's rows in each strip: between two grainy frames the
    maps move less with the prior in the top, middle and bottom rows alike. The sub-pixel polish
    after the prior's step is off: it fits both maps to each frame's grain again, which narrows
    the difference this test isolates (0.73 instead of under 0.7 in the top strip)."""
    backend = create_backend(
        "learned", device="cpu", max_pixels=256 * 64, overlap=16, subpixel=False, smooth=0.0
    )
    pair, _ = synthetic_pair(256, 160, DisparityRange(-12, 12), seed=3)
    a, b = _grainy(pair, np.random.default_rng(1))
    first = backend.estimate(a, RANGE)
    free = backend.estimate(b, RANGE)
    held = backend.estimate(b, RANGE, prior=TemporalPrior(first.left, first.right))
    for rows in (slice(0, 48), slice(56, 104), slice(112, 160)):  # strips of 64 rows
        moved_free, moved_held = (np.abs(x.left[rows] - first.left[rows]).mean() for x in (free, held))
        # Without the prior in a strip: about 1. The top strip of this pair is the hardest: 0.69
        # with float32 nets, 0.72 with bf16 ones (oneDNN's fused activations round once).
        assert moved_held < 0.8 * moved_free


def test_the_chain_takes_a_trackers_flow_where_it_follows_on():
    """With the pipeline's motion (``MotionTracker``), the prior moves along that flow, the one
    the temporal filter uses too; a motion whose previous frame is not the chain's last gets the
    maps unmoved."""
    from stereo2view.temporal import Motion

    wide = _texture(4, W + 3)
    prev, cur = wide[:, :W], wide[:, 3:]  # the camera pans: cur(x) = prev(x + 3)
    d = np.broadcast_to(np.arange(W, dtype=np.float32), (H, W)).copy()
    grid = np.dstack(np.meshgrid(np.arange(W, dtype=np.float32), np.arange(H, dtype=np.float32)))
    shift = grid.copy()
    shift[..., 0] += 3  # each pixel of the new frame was 3 px to the right in the previous one
    chain = PriorChain(change=10.0)  # nothing counts as changed: the flow alone decides
    chain.update(StereoPair(prev, prev, index=0), TemporalPrior(d, d), Motion(0, None, None))
    prior = chain.prior(StereoPair(cur, cur, index=1), Motion(1, 0, shift))
    assert prior is not None
    np.testing.assert_allclose(prior.left[:, : W - 8], d[:, 3 : W - 5], atol=1e-3)  # the last row too
    chain.update(StereoPair(prev, prev, index=1), TemporalPrior(d, d), Motion(1, 0, shift))
    prior = chain.prior(StereoPair(cur, cur, index=3), Motion(3, 2, shift))  # frame 2 not seen
    assert prior is not None and np.array_equal(np.isnan(prior.left), np.isnan(d))
    assert np.array_equal(prior.left[:, :20], d[:, :20])  # unmoved (what did not change)

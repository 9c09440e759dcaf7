"""Temporal filter and flicker metric: hand-made cases."""

from __future__ import annotations

import numpy as np
import pytest

from stereo2view.config import TemporalConfig, build_config
from stereo2view.errors import S2VError
from stereo2view.evaluation.temporal import flicker, shift_prev, static_mask_from_gt
from stereo2view.synthetic import moving_layers_sequence
from stereo2view.temporal import TemporalFilter
from stereo2view.types import Disparity, DisparityRange, StereoPair

H, W = 24, 32


def disp(d: np.ndarray, conf: float = 1.0) -> Disparity:
    c = np.full((H, W), conf, np.float32)
    return Disparity(d, d.copy(), c, c > 0, c, c > 0, DisparityRange(-8, 8), "test")


def pair(img: np.ndarray, i: int = 0) -> StereoPair:
    return StereoPair(img, img.copy(), index=i)


def test_static_noise_is_averaged_and_shapes_kept():
    rng = np.random.default_rng(0)
    img = rng.random((H, W, 3), dtype=np.float32)
    f = TemporalFilter(TemporalConfig(mode="on", memory=4))
    outs = [
        f(pair(img, i), disp(np.float32(3) + rng.standard_normal((H, W), np.float32))).left for i in range(40)
    ]
    raw_std, filt_std = 1.0, np.std(np.stack(outs[20:]), axis=0).mean()
    assert outs[0].dtype == np.float32 and outs[0].shape == (H, W)
    assert filt_std < 0.45 * raw_std  # EMA with weight 1/5: std ~ 1/3
    assert abs(np.mean(outs[20:]) - 3) < 0.1


def test_changed_pixels_take_the_new_estimate_at_once():
    img = np.full((H, W, 3), 0.5, np.float32)
    f = TemporalFilter(TemporalConfig(mode="on"))
    for i in range(5):
        f(pair(img, i), disp(np.zeros((H, W), np.float32)))
    moved = img.copy()
    moved[:, :8] = 0.9  # an object entered on the left (mean change below the cut threshold)
    out = f(pair(moved, 5), disp(np.where(np.arange(W) < 8, 6.0, 0.0).astype(np.float32)[None].repeat(H, 0)))
    assert np.allclose(out.left[:, :8], 6.0, atol=1e-3)
    assert np.allclose(out.left[:, 16:], 0.0)


def test_cut_and_reset_drop_the_history():
    a, b = np.zeros((H, W, 3), np.float32), np.ones((H, W, 3), np.float32)
    f = TemporalFilter(TemporalConfig(mode="on"))
    f(pair(a), disp(np.zeros((H, W), np.float32)))
    assert np.allclose(f(pair(b, 1), disp(np.full((H, W), 5, np.float32))).left, 5) and f.cuts == 1
    f.reset()
    assert np.allclose(f(pair(b, 2), disp(np.full((H, W), 2, np.float32))).left, 2)


def test_zero_confidence_estimate_barely_moves_the_history():
    img = np.full((H, W, 3), 0.5, np.float32)
    f = TemporalFilter(TemporalConfig(mode="on"))
    for i in range(6):
        f(pair(img, i), disp(np.zeros((H, W), np.float32)))
    out = f(pair(img, 6), disp(np.full((H, W), 4, np.float32), conf=0.0))
    assert np.all(out.left < 0.1)


def test_flicker_metric_and_gt_static_mask():
    seq = moving_layers_sequence(frames=3, width=96, height=64, noise=0.0)
    static = [None] + [static_mask_from_gt(seq.gt[t - 1], seq.gt[t]) for t in (1, 2)]
    assert 0.5 < static[1].mean() < 1.0  # moving layers and their margins are left out
    assert flicker(seq.gt, static)["flicker"] == 0.0
    jitter = [g + (t % 2) * 0.5 for t, g in enumerate(seq.gt)]
    assert flicker(jitter, static)["flicker"] == pytest.approx(0.5)


def test_temporal_setting_and_auto_mode(tmp_path):
    cfg = build_config([tmp_path / "a.mp4"], {"temporal": "off"})
    assert cfg.temporal.mode == "off" and not cfg.temporal.active_for("video")
    auto = TemporalConfig()
    assert auto.active_for("video") and auto.active_for("frames") and not auto.active_for("pair")
    with pytest.raises(S2VError, match="--temporal"):
        TemporalConfig(mode="maybe")


def test_shift_prev_is_the_scene_point_of_a_pan():
    a = np.arange(5 * 8, dtype=np.float32).reshape(5, 8)
    s = shift_prev(a, 2.0)
    assert np.array_equal(s[:, :6], a[:, 2:]) and np.isnan(s[:, 6:]).all()
    assert np.allclose(shift_prev(a, 0.5)[:, :7], (a[:, :7] + a[:, 1:]) / 2)


def test_pan_flicker_is_removed_by_the_motion_compensated_filter():
    """Camera pan of 1.5 px/frame, GT + per-frame noise as the estimate: at the same scene point the
    flow-compensated history flickers much less than the uncompensated one and stays unbiased."""
    pan = 1.5
    seq = moving_layers_sequence(frames=12, width=128, height=72, pan=pan, noise=0.01)
    rng = np.random.default_rng(1)
    static = [None] + [static_mask_from_gt(seq.gt[t - 1], seq.gt[t], pan=pan) for t in range(1, 12)]
    results = {}
    for flow in (False, True):
        f = TemporalFilter(TemporalConfig(mode="on", flow=flow))
        outs = []
        for t in range(12):
            d = (seq.gt[t] + 0.3 * rng.standard_normal(seq.gt[t].shape)).astype(np.float32)
            c = np.ones_like(d)
            est = Disparity(d, d.copy(), c, c > 0, c, c > 0, DisparityRange(-16, 16), "test")
            outs.append(f(StereoPair(seq.left[t], seq.right[t], index=t), est).left)
        results[flow] = flicker(outs, static, pan)["flicker"]
        err = np.mean(
            [np.abs(o - g)[m].mean() for o, g, m in zip(outs[1:], seq.gt[1:], static[1:], strict=True)]
        )
        assert err < 0.3
    raw = 0.3 * 2 / np.sqrt(np.pi)  # E|n_t - n_(t-1)| for independent N(0, 0.3) noise
    assert results[True] < 0.6 * results[False] and results[True] < 0.5 * raw


def _panning_clip(frames: int = 6) -> list[tuple[StereoPair, Disparity]]:
    seq = moving_layers_sequence(frames=frames, width=128, height=72, pan=1.5, noise=0.01)
    rng = np.random.default_rng(3)
    out = []
    for t in range(frames):
        d = (seq.gt[t] + 0.3 * rng.standard_normal(seq.gt[t].shape)).astype(np.float32)
        c = rng.uniform(0, 1, d.shape).astype(np.float32)
        est = Disparity(d, d + 0.1, c, c > 0, c, c > 0, DisparityRange(-16, 16), "test")
        out.append((StereoPair(seq.left[t], seq.right[t], index=t), est))
    return out


@pytest.mark.parametrize("jump", [0.0, 1.0])
def test_the_compiled_blend_gives_the_numpy_maps(jump):
    """The default engine blends in one compiled pass (its own vectorised exp): the numpy
    reference's maps to float32 rounding, frame after frame of a pan; with the disparity-jump
    test (numpy only) the very same maps."""
    cfg = TemporalConfig(mode="on", jump=jump)
    fast, ref = TemporalFilter(cfg), TemporalFilter(cfg, engine="numpy")
    for p, est in _panning_clip():
        a, b = fast(p, est), ref(p, est)
        for x, y in ((a.left, b.left), (a.right, b.right)):
            assert x.dtype == np.float32
            if jump:
                assert np.array_equal(x, y)
            else:
                np.testing.assert_allclose(x, y, rtol=0, atol=2e-5)
    with pytest.raises(ValueError, match="engine"):
        TemporalFilter(cfg, engine="opencv")


def test_the_exp_of_the_blend_is_numpys_to_an_ulp():
    from stereo2view.temporal_kernel import _exp_row

    x = np.linspace(-100, 0, 200_001, dtype=np.float32)
    out, k = np.empty_like(x), np.empty(x.shape, np.int32)
    _exp_row(x, out, k)
    ref = np.exp(x)
    normal = x >= -87
    np.testing.assert_allclose(out[normal], ref[normal], rtol=3e-7, atol=0)
    assert (out[~normal] == 0).all() and out[-1] == 1.0


def test_a_shared_motion_tracker_gives_the_filters_own_maps():
    """The pipeline computes one flow per frame for every consumer: a filter handed a
    tracker's motions gives the maps of a filter tracking the frames itself; a motion whose
    previous frame is not the filter's last one is used without its flow."""
    from stereo2view.temporal import Motion, MotionTracker

    clip = _panning_clip()
    cfg = TemporalConfig(mode="on")
    own, shared, tracker = TemporalFilter(cfg), TemporalFilter(cfg), MotionTracker()
    for p, est in clip:
        a, b = own(p, est), shared(p, est, tracker.step(p))
        assert np.array_equal(a.left, b.left) and np.array_equal(a.right, b.right)
    skipped, unmoved, tracker = TemporalFilter(cfg), TemporalFilter(cfg), MotionTracker()
    for p, est in clip[:3]:
        m = tracker.step(p)
        skipped(p, est, m)
        unmoved(p, est, m)
    tracker.step(clip[3][0])  # a frame the filters do not see
    m = tracker.step(clip[4][0])
    a = skipped(clip[4][0], clip[4][1], m)  # its flow is to frame 3
    b = unmoved(clip[4][0], clip[4][1], Motion(m.seq, m.seq - 2, None))  # to frame 2, no flow
    assert m.previous == m.seq - 1 and m.flow is not None and np.array_equal(a.left, b.left)

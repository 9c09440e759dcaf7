"""The temporal filter at segment starts: warmed up on the frames before, as a resumed run is."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from stereo2view.config import build_config
from stereo2view.pipeline import _Loop
from stereo2view.temporal import TemporalFilter
from stereo2view.temporal_prior import TemporalPrior
from stereo2view.types import Disparity, DisparityRange, StereoPair

H, W, N = 24, 32, 20
RANGE = DisparityRange(-8, 8)


class _NoisyBackend:
    """A fixed scene (a step edge) with per-frame noise: each frame's map depends on its index."""

    def estimate(self, pair: StereoPair, drange: DisparityRange) -> Disparity:
        rng = np.random.default_rng(pair.index)
        d = np.where(np.arange(W) < W // 2, 2.0, 5.0).astype(np.float32) + np.zeros((H, 1), np.float32)
        left = d + rng.normal(0, 0.3, (H, W)).astype(np.float32)
        right = d + rng.normal(0, 0.3, (H, W)).astype(np.float32)
        one = np.ones((H, W), np.float32)
        return Disparity(left, right, one, one > 0, one, one > 0, drange, "noisy")


def _pairs() -> list[StereoPair]:
    rng = np.random.default_rng(0)
    img = rng.random((H, W, 3)).astype(np.float32)
    return [StereoPair(img, img, index=i) for i in range(N)]


def _loop(segment_frames: int) -> _Loop:
    cfg = build_config(["in.mp4"], {"segment_frames": segment_frames, "temporal": "on"})
    return _Loop(cfg, _NoisyBackend(), RANGE, [], TemporalFilter(cfg.temporal), [], {"disparity": 0.0}, None)


def test_segment_start_state_equals_a_resumed_run():
    """Frames from a segment start on are the same whether the run went through the frames before
    or started there after its warm-up, also when the warm-up spans several segments; and a
    segment's first frame is filtered with the history of the ``warmup`` frames before it."""
    pairs = _pairs()
    backend = _NoisyBackend()
    for seg in (3, 8):
        whole = _loop(seg)
        ref = [whole.estimate(p, pair) for p, pair in enumerate(pairs)]
        assert whole.warmup == 8
        for start in range(seg, N, seg):
            resumed = _loop(seg)
            for p in range(max(0, start - resumed.warmup), start):
                resumed.warm(p, pairs[p])  # what the loop does before ``start``
            for p in range(start, N):
                out, want = resumed.estimate(p, pairs[p]), ref[p]
                assert out is not None and want is not None
                assert np.array_equal(out.left, want.left) and np.array_equal(out.right, want.right)
            warmed = TemporalFilter(whole.tfilter.cfg if whole.tfilter else None)
            for p in range(max(0, start - 8), start + 1):
                expected = warmed(pairs[p], backend.estimate(pairs[p], RANGE))
            assert ref[start] is not None and np.array_equal(ref[start].left, expected.left)
            assert not np.array_equal(expected.left, backend.estimate(pairs[start], RANGE).left)
        assert len(whole.warmers) <= -(-whole.warmup // seg)  # only the segment starts ahead


def test_the_filter_smooths_within_a_segment():
    loop = _loop(8)
    pairs = _pairs()[:8]
    outs = [loop.estimate(p, pair) for p, pair in enumerate(pairs)]
    raw = [_NoisyBackend().estimate(pair, RANGE).left for pair in pairs]
    filtered = [o.left for o in outs if o is not None]
    assert np.abs(np.diff(filtered, axis=0)).mean() < 0.6 * np.abs(np.diff(raw, axis=0)).mean()


class _StickyBackend(_NoisyBackend):
    """Takes a prior (as the learned backends do): its map is the mean of the prior and a fresh
    noisy one, so each frame's map depends on the whole chain of frames before it."""

    temporal_prior = True

    def __init__(self) -> None:
        self.priors: list[int] = []  # the frames estimated with a prior

    def estimate_with_carry(self, pair, drange, prior=None) -> tuple[Disparity, TemporalPrior]:
        d = super().estimate(pair, drange)
        if prior is not None:
            self.priors.append(pair.index)
            d = replace(d, left=0.5 * (d.left + prior.left), right=0.5 * (d.right + prior.right))
        return d, TemporalPrior(d.left, d.right)


def test_the_prior_chain_restarts_where_every_run_of_a_segment_starts_reading():
    """The previous frame's maps reach the backend with the filter on; the chain restarts
    ``warmup`` frames before each segment start, so a resumed run gives the same frames; off
    with ``--no-temporal-prior``."""
    pairs = _pairs()
    seg = 12
    cfg = build_config(["in.mp4"], {"segment_frames": seg, "temporal": "on"})
    whole = _Loop(
        cfg, _StickyBackend(), RANGE, [], TemporalFilter(cfg.temporal), [], {"disparity": 0.0}, None
    )
    ref = [whole.estimate(p, pair) for p, pair in enumerate(pairs)]
    assert whole.warmup == 8
    restarts = {p for p in range(N) if p == 0 or (p + 8) % seg == 0}  # 0, 4, 16
    assert set(range(N)) - set(whole.backend.priors) == restarts
    resumed = _Loop(
        cfg, _StickyBackend(), RANGE, [], TemporalFilter(cfg.temporal), [], {"disparity": 0.0}, None
    )
    for p in range(seg - 8, seg):
        resumed.warm(p, pairs[p])
    for p in range(seg, N):
        out, want = resumed.estimate(p, pairs[p]), ref[p]
        assert out is not None and want is not None and np.array_equal(out.left, want.left)
    off = build_config(["in.mp4"], {"segment_frames": seg, "temporal": "on", "temporal_prior": False})
    plain = _Loop(
        off, _StickyBackend(), RANGE, [], TemporalFilter(off.temporal), [], {"disparity": 0.0}, None
    )
    for p, pair in enumerate(pairs):
        plain.estimate(p, pair)
    assert plain.backend.priors == []

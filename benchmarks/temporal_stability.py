"""Temporal stability of the disparity (and the middle view) before/after the temporal filter.

Three clips: the generated moving-layers sequence with exact signed GT
(:func:`stereo2view.synthetic.moving_layers_sequence`, sensor noise), once with a static
camera (``generated``) and once with a camera pan of ``--pan`` px/frame (``panning``: flicker is
measured at the same scene point, i.e. frame ``t - 1`` resampled at ``x + pan``), and the first
frames of a real SBS clip (default ../shared/data/dev/sbs3d/MaryOculus.mp4, downscaled).
For each backend and filter setting it prints flicker (mean |d_t - d_{t-1}| px at static pixels,
see :mod:`stereo2view.evaluation.temporal`), EPE / bad-2 against GT (generated clip), and the
flicker of the synthesized middle view (grey levels in [0, 1] x 255) at the same pixels. With the
filter on, a backend that takes a prior (the learned ones) estimates each frame with the previous
one's maps (:class:`stereo2view.temporal_prior.PriorChain`, as the pipeline does); ``on-noprior``
without.

    python benchmarks/temporal_stability.py [--video PATH] [--frames 24] [--scale 0.25] [--pan 1.5]
        [--backends sgbm] [--no-real] [--size 160x96] [--seeds 1] > out.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from stereo2view.config import TemporalConfig
from stereo2view.disparity.base import create_backend
from stereo2view.evaluation.temporal import (
    accuracy,
    flicker,
    static_mask_from_gt,
    static_mask_from_images,
)
from stereo2view.io.source import open_stereo_source
from stereo2view.synthesis.views import synthesize_views
from stereo2view.synthetic import moving_layers_sequence
from stereo2view.temporal import MotionTracker, TemporalFilter
from stereo2view.temporal_prior import PriorChain
from stereo2view.types import DisparityRange, StereoPair

DEFAULT_VIDEO = Path(__file__).resolve().parents[2] / "shared/data/dev/sbs3d/MaryOculus.mp4"
SETTINGS = {
    "off": None,
    "on-noflow": TemporalConfig(mode="on", flow=False),  # the filter before motion compensation
    "on+flow-always": TemporalConfig(mode="on", flow=True, flow_select=0.0),  # flow, no selection
    "on-noprior": TemporalConfig(mode="on", prior=False),  # learned: no previous-frame candidate
    "on": TemporalConfig(mode="on"),  # the default: flow with per-pixel selection (and the prior)
}


def real_pairs(path: Path, frames: int, scale: float) -> list[StereoPair]:
    out = []
    with open_stereo_source([str(path)], layout="sbs", frames=frames) as src:
        for p in src:
            if scale != 1:
                size = (round(p.width * scale) // 2 * 2, round(p.height * scale) // 2 * 2)
                l, r = (cv2.resize(x, size, interpolation=cv2.INTER_AREA) for x in (p.left, p.right))
                p = StereoPair(l, r, index=p.index)
            out.append(p)
    return out


def run_clip(pairs, drange, backends, gts=None, static=None, pan=0.0) -> dict:
    res = {}
    for name in backends:
        backend = create_backend(name)
        raw = []
        t0 = time.perf_counter()
        for p in pairs:
            raw.append(backend.estimate(p, drange))
        est_s = (time.perf_counter() - t0) / len(pairs)
        prior = getattr(backend, "temporal_prior", False)
        # One flow per frame for the chain and the filter, as in the pipeline.
        motions = {
            f: [tracker.step(p) for p in pairs]
            for f, tracker in ((f, MotionTracker(f)) for f in (True, False))
        }
        chained = (
            {f: chained_estimates(backend, pairs, drange, motions[f]) for f in (True, False)}
            if prior
            else None
        )
        for label, cfg in SETTINGS.items():
            if cfg is not None and not cfg.prior and chained is None:
                continue  # the same as "on" for a backend without a prior
            filt = TemporalFilter(cfg) if cfg is not None else None
            ests = chained[cfg.flow] if cfg is not None and cfg.prior and chained is not None else raw
            t0 = time.perf_counter()
            ms = motions[cfg.flow] if cfg is not None else motions[False]
            disps = [filt(p, d, m) if filt else d for p, d, m in zip(pairs, ests, ms, strict=True)]
            filt_ms = 1000 * (time.perf_counter() - t0) / len(pairs)
            lefts = [d.left for d in disps]
            views = [synthesize_views(p, d, [0.5])[0].image * 255 for p, d in zip(pairs, disps, strict=True)]
            row = {
                **flicker(lefts, static, pan),
                "view_flicker": flicker(views, static, pan)["flicker"],
                "filter_ms": round(filt_ms, 2),
                "estimate_ms": round(1000 * est_s, 1),
            }
            if gts is not None:
                row.update(accuracy(lefts, gts))
            res[f"{name}/{label}"] = {k: round(v, 4) if isinstance(v, float) else v for k, v in row.items()}
    return res


def chained_estimates(backend, pairs, drange, motions) -> list:
    """Each frame estimated with the previous one's maps as its prior (what the pipeline does
    with the temporal filter on; ``motions``: each frame's, from a ``MotionTracker``)."""
    chain, out = PriorChain(), []
    for p, m in zip(pairs, motions, strict=True):
        disp, carry = backend.estimate_with_carry(p, drange, chain.prior(p, m))
        out.append(disp)
        chain.update(p, carry, m)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--video", type=Path, default=DEFAULT_VIDEO)
    ap.add_argument("--frames", type=int, default=24)
    ap.add_argument("--scale", type=float, default=0.25, help="downscale of the real clip's eyes")
    ap.add_argument(
        "--range", nargs=2, type=float, default=(-24, 24), help="search range of the real clip (scaled px)"
    )
    ap.add_argument("--backends", default="sgbm,semidense")
    ap.add_argument("--pan", type=float, default=1.5, help="camera pan of the panning clip, px/frame")
    ap.add_argument("--no-real", action="store_true", help="skip the real clip")
    ap.add_argument("--size", default="160x96", help="size of the generated clips, WxH")
    ap.add_argument(
        "--seeds",
        type=int,
        default=1,
        help="generated clips per camera (seeds 0..N-1): figures are their means",
    )
    args = ap.parse_args(argv)
    backends = args.backends.split(",")
    width, height = (int(v) for v in args.size.lower().split("x"))
    report: dict = {}

    for key, pan in (("generated", 0.0), ("panning", args.pan)):
        runs = []
        for seed in range(args.seeds):
            seq = moving_layers_sequence(frames=args.frames, width=width, height=height, seed=seed, pan=pan)
            pairs = [
                StereoPair(l, r, index=i) for i, (l, r) in enumerate(zip(seq.left, seq.right, strict=True))
            ]
            static = [np.zeros_like(seq.gt[0], bool)] + [
                static_mask_from_gt(seq.gt[t - 1], seq.gt[t], pan=pan) for t in range(1, len(seq.gt))
            ]
            lo, hi = seq.range
            gt_views = [
                synthesize_views(p, _gt_disp(g, p), [0.5])[0].image * 255
                for p, g in zip(pairs, seq.gt, strict=True)
            ]
            runs.append(
                {
                    "gt_view_flicker": round(flicker(gt_views, static, pan)["flicker"], 4),
                    **run_clip(
                        pairs,
                        DisparityRange(np.floor(lo) - 4, np.ceil(hi) + 4),
                        backends,
                        seq.gt,
                        static,
                        pan,
                    ),
                }
            )
        report[key] = {
            "clip": f"moving layers {width}x{height}, {args.frames} frames, noise 0.015, camera pan "
            f"{pan:g} px/frame, seeds 0..{args.seeds - 1}" + (" (means)" if args.seeds > 1 else ""),
            **_mean_of(runs),
        }

    if args.video.is_file() and not args.no_real:
        pairs = real_pairs(args.video, args.frames, args.scale)
        static = [np.zeros(pairs[0].left.shape[:2], bool)] + [
            static_mask_from_images(pairs[t - 1].left, pairs[t].left) for t in range(1, len(pairs))
        ]
        report["real"] = {
            "clip": f"{args.video.name} first {len(pairs)} frames, eyes {pairs[0].width}x{pairs[0].height}",
            **run_clip(pairs, DisparityRange(*args.range), backends, None, static),
        }
    json.dump(report, sys.stdout, indent=1)
    print()
    return 0


def _mean_of(runs: list[dict]) -> dict:
    """``runs`` (one report per seed) with every number replaced by its mean over the runs (one
    run: as it is)."""
    if len(runs) == 1:
        return runs[0]

    def mean(values):
        first = values[0]
        if isinstance(first, dict):
            return {k: mean([v[k] for v in values]) for k in first}
        if isinstance(first, (int, float)):
            return round(float(np.mean(values)), 4)
        return first

    return mean(runs)


def _gt_disp(gt: np.ndarray, pair: StereoPair):
    """A Disparity from the left GT (the right map forward-warped, holes from the left map)."""
    from stereo2view.types import Disparity

    h, w = gt.shape
    right = np.full((h, w), -np.inf, np.float32)
    xs = np.arange(w)
    for y in range(h):
        xr = np.round(xs - gt[y]).astype(int)
        ok = (xr >= 0) & (xr < w)
        np.maximum.at(right[y], xr[ok], gt[y][ok])
    right = np.where(np.isfinite(right), right, gt).astype(np.float32)
    one = np.ones((h, w), np.float32)
    return Disparity(gt, right, one, one > 0, one, one > 0, DisparityRange(-32, 32), "gt")


if __name__ == "__main__":
    sys.exit(main())

"""How well one view plus the disparity explains the other view of a real stereo photo (no GT).

    python benchmarks/photo_consistency.py [--inputs PATH ...] [--video-frames 3] [--scale 0.5]
        [--datasets middlebury2006 ...] [--backends sgbm learned learned:work_pixels=518400]
        [--json out.json]

For real 3D photos and clips there is no ground truth, but the other view is a real image: a map
that is right predicts it. Per pair and backend (the range: the dataset's default, else the
automatic estimate of :func:`stereo2view.disparity.autorange.estimate_range`, as the CLI does):

* ``right_from_left``: PSNR (dB, RGB in [0, 1]) of the right view against the left view sampled
  along the right-referenced map, ``L(x + d_R(x))`` (linear in x), over the right pixels whose
  sample lies inside the left view; ``left_from_right`` the mirror, ``R(x - d_L(x))``;
* ``right_forward``: PSNR of the right view against the left view forward-warped along
  ``d_L`` to position 1 (:func:`stereo2view.synthesis.warp.forward_warp`, z-buffered), over the
  pixels it covers (the disocclusions, which no map can explain, are left out), and
  ``forward_cover`` the % covered.

Occluded pixels count against every map alike. ``--inputs`` takes what the CLI takes (a packed
still such as ``.jps``, two images, a packed video: ``--video-frames`` evenly spread frames);
``--scale`` resizes the pairs first (both views alike). Defaults: the real 3D photo and clip of
``../shared/data/dev/sbs3d`` (skipped when absent) and Middlebury 2006's pairs, whose GT maps
(occlusions filled from the background) are scored too, as ``gt``: on them a right map does not
score best (sharp GT edges split mixed-colour pixels; a background value in an occlusion
predicts the other view's foreground), so these scores are a check on real photos where no GT
exists, not an accuracy measure.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np
from _backends import backend_from_spec

from stereo2view.disparity.autorange import default_range, estimate_range
from stereo2view.evaluation.datasets import iter_samples
from stereo2view.evaluation.image_metrics import psnr
from stereo2view.evaluation.view_eval import gt_disparity
from stereo2view.io.source import open_stereo_source
from stereo2view.synthesis.warp import forward_warp
from stereo2view.types import Disparity, DisparityRange, StereoPair

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "dev" / "sbs3d"
DEFAULT_INPUTS = (SHARED / "demo_robot.jps", SHARED / "MaryOculus.mp4")


def sample_along(src: np.ndarray, x_src: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``src`` (``(H, W, 3)``) read at columns ``x_src`` (``(H, W)`` float px, linear), and the
    mask of positions inside ``[0, W - 1]``."""
    h, w = x_src.shape
    ys = np.repeat(np.arange(h, dtype=np.float32)[:, None], w, axis=1)
    out = cv2.remap(src, x_src.astype(np.float32), ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return out, (x_src >= 0) & (x_src <= w - 1)


def scores(pair: StereoPair, disp: Disparity) -> dict[str, float]:
    """The module docstring's scores of ``disp`` (``d = x_L - x_R`` px) on ``pair``."""
    xs = np.arange(pair.width, dtype=np.float32)[None, :]
    r_hat, r_in = sample_along(pair.left, xs + disp.right)  # x_L = x_R + d_R
    l_hat, l_in = sample_along(pair.right, xs - disp.left)  # x_R = x_L - d_L
    fwd = forward_warp(pair.left, disp.left, 1.0)
    cover = ~fwd.holes
    return {
        "right_from_left": psnr(r_hat, pair.right, r_in),
        "left_from_right": psnr(l_hat, pair.left, l_in),
        "right_forward": psnr(np.ascontiguousarray(fwd.image, dtype=np.float32), pair.right, cover),
        "forward_cover": float(100.0 * cover.mean()),
    }


def _scaled(pair: StereoPair, scale: float) -> StereoPair:
    if scale == 1.0:
        return pair
    size = (max(8, round(pair.width * scale)), max(8, round(pair.height * scale)))
    views = [cv2.resize(v, size, interpolation=cv2.INTER_AREA) for v in (pair.left, pair.right)]
    return StereoPair(views[0], views[1], index=pair.index, dtype=pair.dtype)


Item = tuple[str, StereoPair, DisparityRange, Disparity | None]  # name, pair, range, GT maps


def real_pairs(paths: list[Path], video_frames: int, scale: float) -> list[Item]:
    """``(name, pair, range, None)`` of each input that exists: stills whole, videos at
    ``video_frames`` evenly spread frames; the range estimated as the CLI does."""
    out: list[Item] = []
    for path in paths:
        if not path.exists():
            print(f"skipped (absent): {path}", file=sys.stderr)
            continue
        with open_stereo_source([path]) as src:
            n = src.info.frame_count or 1
            wanted = {round(i * (n - 1) / max(1, video_frames - 1)) for i in range(min(video_frames, n))}
            pairs = [(i, p) for i, p in enumerate(src) if i in wanted]
        for i, pair in pairs:
            pair = _scaled(pair, scale)
            est = estimate_range([pair], fallback=default_range(pair.width))
            name = path.name if n == 1 else f"{path.name}#{i}"
            out.append((name, pair, est.range, None))
    return out


KEYS = ("right_from_left", "left_from_right", "right_forward", "forward_cover")


def means(per: dict[str, dict], backends: list[str]) -> dict[str, dict[str, float]]:
    """Each backend's mean scores over all pairs, and over the pairs with GT maps beside the GT
    maps' own (what a right map gets on this measure)."""

    def avg(source: str, names: list[str]) -> dict[str, float]:
        return {k: float(np.mean([per[n][source][k] for n in names])) for k in KEYS}

    out = {b: avg(b, list(per)) for b in backends}
    with_gt = [n for n in per if "gt" in per[n]]
    if with_gt:
        out["gt (pairs with GT)"] = avg("gt", with_gt)
        out.update({f"{b} (pairs with GT)": avg(b, with_gt) for b in backends})
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--inputs", nargs="*", type=Path, default=list(DEFAULT_INPUTS))
    ap.add_argument("--video-frames", type=int, default=3)
    ap.add_argument("--scale", type=float, default=1.0, help="resize the real pairs first")
    ap.add_argument("--datasets", nargs="*", default=["middlebury2006"])
    ap.add_argument(
        "--backends",
        nargs="+",
        default=["sgbm", "learned"],
        metavar="NAME[:KEY=VALUE,...]",
        help="backends, each with its options (e.g. learned:work_pixels=518400); the spec is its label",
    )
    ap.add_argument("--json", type=Path, help="write the results here too")
    args = ap.parse_args()
    sizes: dict[str, dict] = {}
    items = real_pairs(list(args.inputs), args.video_frames, args.scale)
    for ds in args.datasets:
        for s in iter_samples(ds):
            gt = gt_disparity(s) if s.gt_right is not None else None
            items.append((f"{ds}/{s.name}", s.pair, s.default_range, gt))
    backends = {spec: backend_from_spec(spec) for spec in args.backends}
    per: dict[str, dict] = {}
    for name, pair, drange, gt in items:
        sizes[name] = {"size": [pair.width, pair.height], "range": [drange.dmin, drange.dmax]}
        per[name] = {} if gt is None else {"gt": scores(pair, gt)}
        for b_name, backend in backends.items():
            t0 = time.perf_counter()
            disp = backend.estimate(pair, drange)
            per[name][b_name] = {**scores(pair, disp), "seconds": time.perf_counter() - t0}
        got = per[name]
        row = "  ".join(f"{b}: {got[b]['right_from_left']:.2f} / {got[b]['right_forward']:.2f}" for b in got)
        print(f"{name:32s} {row}", file=sys.stderr)
    mean = means(per, list(backends))
    versions = {b: getattr(v, "version", "") for b, v in backends.items()}
    result = {"pairs": per, "inputs": sizes, "mean": mean, "backends": versions}
    text = json.dumps(result, indent=1)
    if args.json:
        args.json.write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())

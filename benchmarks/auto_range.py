"""Auto-range benchmark: the ``--range auto`` choice against ground-truth disparity ranges.

Usage (from the repository root)::

    python benchmarks/auto_range.py [--json] [--data-root DIR] [--reference-sgbm]

For every DEV scene with ground truth (Middlebury 2006 x7, Middlebury 2003 Cones, MiddEval3
Motorcycle, scikit-image motorcycle, KITTI 2015 frame, SceneFlow sample) it prints the GT
min/max and p0.5/p99.5, the auto range (:func:`stereo2view.disparity.autorange.estimate_range`
on the one pair), its width and its coverage: the fraction of GT pixels (known disparity) inside
the range. The SBS material without GT (``sbs3d/MaryOculus.mp4``: 5 frames spread over the
clip, ``sbs3d/demo_robot.jps``) gets the auto range only, plus, with ``--reference-sgbm``, the
p0.5/p99.5 of SGBM's left-right-checked pixels searched over a wide range (+-W/4) at half size,
and their coverage. Then a JSON list of the rows.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from stereo2view.disparity.autorange import estimate_range, sample_selection
from stereo2view.evaluation.datasets import data_root, dataset_available, iter_samples
from stereo2view.io.source import open_stereo_source
from stereo2view.types import DisparityRange

GT_DATASETS = ("middlebury2006", "middlebury2003", "middlebury2014q", "motorcycle", "kitti2015", "sceneflow")


def _coverage(d: np.ndarray, r: DisparityRange) -> float:
    d = d[np.isfinite(d)]
    return float(((d >= r.dmin) & (d <= r.dmax)).mean()) if d.size else float("nan")


def _gt_stats(d: np.ndarray) -> dict:
    d = d[np.isfinite(d)]
    p = np.percentile(d, (0.5, 99.5))
    return {
        "gt_min": round(float(d.min()), 2),
        "gt_max": round(float(d.max()), 2),
        "gt_p0.5": round(float(p[0]), 2),
        "gt_p99.5": round(float(p[1]), 2),
    }


def _reference_sgbm(pairs) -> np.ndarray:
    """Left-right-checked SGBM disparities over +-W/4 at half size (a rough reference, no GT)."""
    from stereo2view.disparity.base import create_backend

    be = create_backend("sgbm", downscale=2)
    out = []
    for pair in pairs:
        lim = float(pair.width // 4)
        disp = be.estimate(pair, DisparityRange(-lim, lim))
        out.append(disp.left[disp.valid])
    return np.concatenate(out)


def rows(root=None, reference: bool = False) -> list[dict]:
    out = []
    for name in GT_DATASETS:
        if not dataset_available(name, root):
            print(f"skipping {name}: not found", file=sys.stderr)
            continue
        for s in iter_samples(name, root):
            t0 = time.perf_counter()
            est = estimate_range([s.pair])
            secs = time.perf_counter() - t0
            out.append(
                {
                    "scene": f"{name}/{s.name}",
                    **_gt_stats(s.gt),
                    "auto": [est.range.dmin, est.range.dmax],
                    "width": est.range.width,
                    "coverage": round(_coverage(s.gt, est.range), 4),
                    "matches": est.n_matches,
                    "frames": est.frames_used,
                    "fallback": est.fallback,
                    "seconds": round(secs, 2),
                }
            )
    base = data_root(root) / "sbs3d"
    for file, layout, count in (("MaryOculus.mp4", "sbs", 5), ("demo_robot.jps", "auto", 1)):
        path = base / file
        if not path.is_file():
            print(f"skipping {file}: not found", file=sys.stderr)
            continue
        with open_stereo_source([path], layout=layout) as src:
            n = src.info.frame_count

        offset, k, stride = sample_selection(n, count=count)
        with open_stereo_source([path], layout=layout, start=offset, frames=k, step=stride) as src:
            pairs = list(src)
        t0 = time.perf_counter()
        est = estimate_range(pairs)
        secs = time.perf_counter() - t0
        row = {
            "scene": f"sbs3d/{file}",
            "auto": [est.range.dmin, est.range.dmax],
            "width": est.range.width,
            "matches": est.n_matches,
            "frames": est.frames_used,
            "fallback": est.fallback,
            "match_p0.5": est.percentiles.get("p0.5"),
            "match_p99.5": est.percentiles.get("p99.5"),
            "seconds": round(secs, 2),
        }
        if reference:
            ref = _reference_sgbm(pairs)
            p = np.percentile(ref, (0.5, 99.5))
            row.update(
                {
                    "ref_p0.5": round(float(p[0]), 2),
                    "ref_p99.5": round(float(p[1]), 2),
                    "ref_coverage": round(_coverage(ref, est.range), 4),
                }
            )
        out.append(row)
    return out


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


def table(rs: list[dict]) -> str:
    cols = [
        "scene",
        "gt_min",
        "gt_max",
        "gt_p0.5",
        "gt_p99.5",
        "auto",
        "width",
        "coverage",
        "matches",
        "ref_p0.5",
        "ref_p99.5",
        "ref_coverage",
        "seconds",
    ]
    cols = [c for c in cols if any(c in r for r in rs)]
    cells = [
        [_fmt(f"{r['auto'][0]:g}..{r['auto'][1]:g}" if c == "auto" else r.get(c)) for c in cols] for r in rs
    ]
    widths = [max(len(c), *(len(row[i]) for row in cells)) for i, c in enumerate(cols)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(cols, widths, strict=True))]
    lines += ["  ".join(v.ljust(w) for v, w in zip(row, widths, strict=True)) for row in cells]
    gt = [r["coverage"] for r in rs if "coverage" in r]
    if gt:
        lines.append(
            f"GT scenes: {len(gt)}, coverage mean {np.mean(gt):.4f}, min {min(gt):.4f}, "
            f">= 0.99 on {sum(c >= 0.99 for c in gt)}"
        )
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", action="store_true", help="print only the JSON")
    ap.add_argument("--data-root", default=None, help="folder holding the DEV datasets")
    ap.add_argument("--reference-sgbm", action="store_true", help="SGBM reference on the SBS inputs")
    args = ap.parse_args(argv)
    rs = rows(args.data_root, args.reference_sgbm)
    if not args.json:
        print(table(rs))
        print()
    print(json.dumps(rs, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

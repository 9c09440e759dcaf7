"""View-synthesis speed at 1920x1080: seconds per view for 2 and 9 views of one frame (warm).

Input: Middlebury 2006 Aloe (view1/view5 + GT disparities) resized to 1920x1080, disparities
scaled with the width and shifted by minus their median so that they have both signs like a
converged 3D movie; a random texture + a synthetic layered scene when the data is absent.
Views: 2 = positions (0.25, 0.75) (a 3D-movie conversion), 9 = evenly spaced in [-0.25, 1.25]
(a multi-view display, with extrapolation). Each timing is the minimum over ``--repeat`` runs of
``synthesize_views(pair, disp, positions)``, divided by the number of views; ``per_extra_view_s``
is ``(t9 - t2) / 7``, the cost of one more view once the per-frame work is done.

``--baseline PKG_DIR`` also times another copy of the package (e.g. the previous commit checked
out with ``git show HEAD:stereo2view/synthesis/<file>``) imported as ``<PKG_DIR>/oldsyn``.
Prints one JSON object.

    nice -n 5 python benchmarks/speed_synthesis.py [--repeat 3] [--threads 1] [--baseline /tmp/oldpkg]
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without installing

from stereo2view.disparity.postprocess import fill_from_background
from stereo2view.types import Disparity, DisparityRange, StereoPair

DATA = Path(__file__).resolve().parents[2] / "shared/data/dev/middlebury2006_third/Aloe"
W, H = 1920, 1080
POSITIONS = {2: [0.25, 0.75], 9: list(np.linspace(-0.25, 1.25, 9))}


def frame() -> tuple[StereoPair, Disparity, str]:
    """A 1080p stereo frame with dense left/right disparities (px at 1080p, both signs)."""
    if (DATA / "view1.png").is_file():
        views, maps = [], []
        for v, dname in (("view1.png", "disp1.png"), ("view5.png", "disp5.png")):
            img = cv2.imread(str(DATA / v))[:, :, ::-1]
            raw = cv2.imread(str(DATA / dname), cv2.IMREAD_GRAYSCALE).astype(np.float32) / 3.0
            scale = W / img.shape[1]
            views.append(cv2.resize(img, (W, H), interpolation=cv2.INTER_LINEAR).astype(np.float32) / 255)
            filled = fill_from_background(raw, raw > 0)
            maps.append(cv2.resize(filled, (W, H), interpolation=cv2.INTER_NEAREST) * scale)
        centre = float(np.median(maps[0]))
        dl, dr = (m - centre for m in maps)
        source = "middlebury2006_third/Aloe resized"
    else:
        rng = np.random.default_rng(0)
        tex = cv2.resize(rng.uniform(0, 1, (H // 8, W // 8 + 40, 3)).astype(np.float32), (W + 320, H))
        dl = np.full((H, W), -20.0, np.float32)
        dl[300:800, 600:1200] = 60.0
        x = np.arange(W)
        left = tex[:, x + 160]
        right = np.where((dl > 0)[..., None], tex[:, x + 160], tex[:, x + 140])
        views = [np.ascontiguousarray(left), np.ascontiguousarray(right)]
        dr = dl.copy()
        source = "synthetic"
    pair = StereoPair(np.ascontiguousarray(views[0]), np.ascontiguousarray(views[1]))
    ones, valid = np.ones((H, W), np.float32), np.ones((H, W), bool)
    disp = Disparity(
        dl.astype(np.float32),
        dr.astype(np.float32),
        ones,
        valid,
        ones,
        valid,
        DisparityRange(-200, 200),
        "gt",
    )
    return pair, disp, source


def time_views(synthesize_views, pair, disp, repeat: int) -> dict:
    """Wall and process-CPU seconds (min over ``repeat``); CPU time is the steadier figure on a
    shared machine (it does not count the time other jobs hold the cores)."""
    out: dict = {}
    for clock, fn in (("wall", time.perf_counter), ("cpu", time.process_time)):
        res = {}
        for k, positions in POSITIONS.items():
            synthesize_views(pair, disp, positions[:1])  # warm-up
            best = min(_timed(fn, synthesize_views, pair, disp, positions) for _ in range(repeat))
            res[f"{k}_views_s_per_view"] = round(best / k, 4)
            res[f"{k}_views_s_per_frame"] = round(best, 3)
        res["per_extra_view_s"] = round((res["9_views_s_per_frame"] - res["2_views_s_per_frame"]) / 7, 4)
        out[clock] = res
    return out


def _timed(clock, fn, *args) -> float:
    t0 = clock()
    fn(*args)
    return clock() - t0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--threads", type=int, default=0, help="cv2 threads (0 = OpenCV default)")
    ap.add_argument("--baseline", type=Path, help="directory holding a package 'oldsyn' to time too")
    args = ap.parse_args(argv)
    if args.threads:
        cv2.setNumThreads(args.threads)
    from stereo2view.synthesis.views import synthesize_views

    pair, disp, source = frame()
    result: dict = {
        "size": f"{W}x{H}",
        "input": source,
        "positions": {k: [round(p, 4) for p in v] for k, v in POSITIONS.items()},
    }
    result["after"] = time_views(synthesize_views, pair, disp, args.repeat)
    if args.baseline:
        sys.path.insert(0, str(args.baseline))
        old = importlib.import_module("oldsyn.views")
        result["before"] = time_views(old.synthesize_views, pair, disp, max(1, args.repeat // 2))
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

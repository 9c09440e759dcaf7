"""View-synthesis quality on Middlebury 2006 (third size): view3 from view1 + view5 at p = 0.5.

``--targets view0 view6`` scores the extrapolated views instead (view k is at position
``(k - 1) / 4``: view0 at -0.25, view6 at 1.25). ``--set engine=numpy`` runs the numpy reference
synthesizer (the implementation before the compiled kernels), so one run can compare both.

Disparities: ``gt`` uses disp1/3 (left) and disp5/3 (right), unknown (0) pixels filled from the
background (:func:`stereo2view.disparity.postprocess.fill_from_background`); ``sgbm`` uses the
classical backend over ``--range``. PSNR (peak 1, whole image, RGB) against the real view3.
Prints one JSON object: per-scene PSNR and the mean for each disparity source.

    python benchmarks/synthesis_quality.py [--data DIR] [--disparity gt sgbm] [--hole-fill background]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without installing

from stereo2view.disparity.postprocess import fill_from_background
from stereo2view.disparity.sgbm import SGBMBackend
from stereo2view.synthesis.views import SynthesisConfig, synthesize_view
from stereo2view.types import Disparity, DisparityRange, StereoPair

DEFAULT_DATA = Path(__file__).resolve().parents[2] / "shared/data/dev/middlebury2006_third"
SCENES = ("Aloe", "Bowling1", "Cloth1", "Flowerpots", "Lampshade1", "Midd1", "Rocks1")


def read_rgb(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise FileNotFoundError(path)
    return np.ascontiguousarray(img[:, :, ::-1], dtype=np.float32) / 255.0


def gt_disparity(scene: Path, drange: DisparityRange) -> Disparity:
    maps = []
    for name in ("disp1.png", "disp5.png"):
        raw = cv2.imread(str(scene / name), cv2.IMREAD_GRAYSCALE).astype(np.float32) / 3.0
        maps.append((fill_from_background(raw, raw > 0), raw > 0))
    (dl, vl), (dr, vr) = maps
    return Disparity(dl, dr, vl.astype(np.float32), vl, vr.astype(np.float32), vr, drange, "gt")


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = float(np.mean((np.clip(a, 0, 1) - b) ** 2))
    return 10.0 * np.log10(1.0 / max(mse, 1e-12))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA)
    ap.add_argument("--disparity", nargs="+", default=["gt", "sgbm"], choices=["gt", "sgbm"])
    ap.add_argument("--range", default="0:96", help="sgbm search range MIN:MAX, px")
    ap.add_argument("--scenes", nargs="+", default=list(SCENES))
    ap.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE", help="SynthesisConfig overrides")
    ap.add_argument("--targets", nargs="+", default=["view3"], help="views to synthesize and score")
    args = ap.parse_args(argv)
    if not args.data.is_dir():
        print(json.dumps({"error": f"no data at {args.data}"}))
        return 2
    over = {}
    fields = {f.name: f.type for f in dataclasses.fields(SynthesisConfig)}
    for item in args.set:
        k, v = item.split("=", 1)
        typ = {"float": float, "int": int, "str": str}[str(fields[k])]
        over[k] = typ(v)
    cfg = SynthesisConfig(**over)
    lo, hi = (float(v) for v in args.range.split(":"))
    drange = DisparityRange(lo, hi)
    result: dict = {"config": dataclasses.asdict(cfg), "range": str(drange)}
    for source in args.disparity:
        rows = {}
        t_syn = 0.0
        for name in args.scenes:
            scene = args.data / name
            pair = StereoPair(read_rgb(scene / "view1.png"), read_rgb(scene / "view5.png"))
            disp = gt_disparity(scene, drange) if source == "gt" else SGBMBackend().estimate(pair, drange)
            for tname in args.targets:
                target = read_rgb(scene / f"{tname}.png")
                pos = (int(tname[4:]) - 1) / 4.0
                t0 = time.perf_counter()
                view = synthesize_view(pair, disp, pos, cfg)
                t_syn += time.perf_counter() - t0
                rows[name if len(args.targets) == 1 else f"{name}/{tname}"] = {
                    "psnr": round(psnr(view.image, target), 2),
                    "holes": round(float(view.holes.mean()), 4),
                }
        result[source] = {
            "scenes": rows,
            "mean_psnr": round(float(np.mean([r["psnr"] for r in rows.values()])), 2),
            "synthesis_s_per_view": round(t_syn / len(rows), 3),
        }
        for tname in args.targets if len(args.targets) > 1 else ():
            vals = [r["psnr"] for k, r in rows.items() if k.endswith("/" + tname)]
            result[source][f"mean_psnr_{tname}"] = round(float(np.mean(vals)), 2)
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Transfer check of a training checkpoint on the dev scenes (to stop a run that does not
transfer, not to pick constants: held-out scenes judge the result).

    python scripts/eval_checkpoint.py runs/full/last.pt [--datasets middlebury2006 ...] [--sgbm]

Prints, per dataset, dense bad-2 / EPE over all GT pixels (plain protocol) of the checkpoint's
completed map and, with ``--sgbm``, of sgbm in the same run; appends a JSON line to
``<checkpoint folder>/dev_transfer.jsonl``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from stereo2view.disparity.learned import EDGE_MEDIAN, FINAL_MEDIAN
from stereo2view.disparity.subpixel import SMOOTH_SIGMA
from stereo2view.evaluation.disparity_eval import evaluate_disparity

DEFAULT_SETS = ("middlebury2006", "middlebury2003", "motorcycle", "middlebury2014q", "kitti2015")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checkpoint", type=Path)
    ap.add_argument("--datasets", nargs="+", default=list(DEFAULT_SETS))
    ap.add_argument("--sgbm", action="store_true", help="score sgbm in the same run")
    ap.add_argument("--protocols", nargs="+", default=["plain"])
    ap.add_argument("--upsampling", choices=("convex", "bilinear", "fill"), default="convex")
    ap.add_argument("--keep-semidense", action="store_true", help="stage 2 only fills the holes")
    ap.add_argument("--no-refine", action="store_true", help="skip the local-cost refinement")
    ap.add_argument(
        "--propagation",
        type=int,
        nargs=2,
        default=(3, 2),
        metavar=("HALF", "FULL"),
        help="census propagation rounds at half and full resolution (0 0: off)",
    )
    ap.add_argument(
        "--no-occlusion-fill", action="store_true", help="keep the completed maps where the views disagree"
    )
    ap.add_argument(
        "--final-median",
        type=int,
        choices=(0, 3, 5),
        default=FINAL_MEDIAN,
        help="median over the final maps (0: off)",
    )
    ap.add_argument(
        "--edge-median",
        type=int,
        default=EDGE_MEDIAN,
        metavar="RADIUS",
        help="window radius of the colour-guided weighted median at depth edges (0: off)",
    )
    ap.add_argument("--no-subpixel", action="store_true", help="no sub-pixel parabola fit of the final maps")
    ap.add_argument(
        "--smooth",
        type=float,
        default=SMOOTH_SIGMA,
        metavar="PX",
        help="disparity sigma of the range-bilateral smoothing of the final maps (0: off)",
    )
    args = ap.parse_args()
    import torch

    ck = torch.load(args.checkpoint, map_location="cpu", weights_only=False)
    step = ck["step"]
    names = ["learned"] + (["sgbm"] if args.sgbm else [])
    t = time.time()
    res = evaluate_disparity(
        args.datasets,
        names,
        args.protocols,
        backend_kwargs={
            "learned": {
                "weights": str(args.checkpoint),
                "device": "cpu",
                "upsampling": args.upsampling,
                "keep_semidense": args.keep_semidense,
                "refinement": not args.no_refine,
                "occlusion_fill": not args.no_occlusion_fill,
                "propagation": tuple(args.propagation),
                "final_median": args.final_median,
                "edge_median": args.edge_median,
                "subpixel": not args.no_subpixel,
                "smooth": args.smooth,
            }
        },
    )
    rows = {}
    for dname, d in res["datasets"].items():
        for b in names:
            for proto in args.protocols:
                m = d["mean"][b][proto]["dense"]["all"]
                rows[f"{dname}/{b}/{proto}"] = {"bad2": round(m["bad2"], 3), "epe": round(m["epe"], 3)}
                print(f"{dname:18s} {b:8s} {proto:6s} bad2 {m['bad2']:6.2f}  epe {m['epe']:6.3f}")
    line = {
        "step": step,
        "upsampling": args.upsampling + ("+keep" if args.keep_semidense else ""),
        "occlusion_fill": not args.no_occlusion_fill,
        "propagation": args.propagation,
        "final_median": args.final_median,
        "edge_median": args.edge_median,
        "subpixel": not args.no_subpixel,
        "smooth": args.smooth,
        "refine": bool(ck["config"].get("completion", {}).get("refine")) and not args.no_refine,
        "seconds": round(time.time() - t, 1),
        "results": rows,
    }
    with (args.checkpoint.parent / "dev_transfer.jsonl").open("a") as fh:
        fh.write(json.dumps(line) + "\n")


if __name__ == "__main__":
    main()

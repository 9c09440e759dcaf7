"""The learned backend with its compiled inference steps against their references, in one process.

    python benchmarks/kernels_ab.py [--size 1920x1080] [--rounds 12] [--json out.json]

On a machine whose speed drifts (a shared host: a bf16 matmul's rate can move by 2x within
seconds), runs in separate processes or minutes apart cannot resolve a 5 % change. Here each
round times one ``estimate`` of the 1080p clip frame (``speed_pipeline.py``'s, rows fitted once)
with every reference path, then one with every compiled path, alternating; the figures are
the minimum and median over the rounds, per variant and per stage (``stage_seconds``).

Variants:

* ``reference``: the networks' inputs by ``_to_tensor`` and the normalisation, the completion's
  refinement input by torch in bands and its decoders' upsampling by ``interpolate`` + ``cat``
  (``CompletionNet.engine = "torch"`` on the inference copy), the convex weights made whole and
  laid out before the upsampling (``convex_upsample2(x, _upweights(x2))``), the sub-pixel fit by
  OpenCV (``refine_subpixel(engine="opencv")``);
* ``compiled``: the defaults (``input_kernel``, ``completion_kernel``, the banded upsampling,
  ``subpixel_kernel``).

Both give the same maps to float rounding (tests: ``test_completion_model``, ``test_subpixel``);
the JSON has the largest difference of the left maps and the share of pixels off by more than
1 px (the chain's discrete steps, census choices and the left-right check, turn a rounding
difference into a different candidate here and there).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np
import torch
from speed_pipeline import clip_frame

from stereo2view.disparity import learned, subpixel
from stereo2view.disparity.base import create_backend
from stereo2view.disparity.model import completion
from stereo2view.disparity.vertical import fit_row_offset
from stereo2view.heap import retain_freed_memory
from stereo2view.types import DisparityRange


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--size", default="1920x1080")
    ap.add_argument("--range", type=float, nargs=2, default=(-100, 100))
    ap.add_argument("--rounds", type=int, default=12)
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args()
    retain_freed_memory()  # as the CLI does
    w, h = map(int, a.size.lower().split("x"))
    pair, drange = clip_frame(w, h), DisparityRange(*a.range)
    be = create_backend("learned", device="cpu")
    be.fix_row_offset(fit_row_offset([pair]))
    fast = be.net.completion._fast
    banded = completion.CompletionNet._upsample_banded
    compiled_fit = subpixel.refine_subpixel

    def whole(self, x, x2):  # the reference: weights made whole, then the upsampling
        return completion.convex_upsample2(x, self._upweights(x2))

    def opencv_fit(*args, **kwargs):
        return compiled_fit(*args, **{**kwargs, "engine": "opencv"})

    compiled_inputs = learned._network_inputs

    def torch_inputs(img, divisor, mean, std, dtype):  # the steps the compiled pass replaces
        t = learned._to_tensor(img, divisor)
        return t, (t - mean).div_(std).to(dtype).contiguous(memory_format=torch.channels_last)

    def use(variant: str) -> None:
        ref = variant == "reference"
        fast.engine = "torch" if ref else "auto"
        completion.CompletionNet._upsample_banded = whole if ref else banded  # type: ignore[method-assign]
        subpixel.refine_subpixel = opencv_fit if ref else compiled_fit
        learned._network_inputs = torch_inputs if ref else compiled_inputs

    variants = ("reference", "compiled")
    totals: dict[str, list[float]] = {v: [] for v in variants}
    stages: dict[str, list[dict[str, float]]] = {v: [] for v in variants}
    maps = {}
    try:
        for v in variants:  # warm-up: compiles, oneDNN primitives
            use(v)
            maps[v] = be.estimate(pair, drange).left
        for _ in range(a.rounds):
            for v in variants:
                use(v)
                t = time.perf_counter()
                be.estimate(pair, drange)
                totals[v].append(time.perf_counter() - t)
                stages[v].append(dict(be.stage_seconds))
    finally:
        use("compiled")
    diff = np.abs(maps["reference"] - maps["compiled"])
    out: dict[str, object] = {
        "size": [w, h],
        "range": [drange.dmin, drange.dmax],
        "rounds": a.rounds,
        "max_abs_diff_left_px": float(diff.max()),
        "pct_left_px_off_by_over_1px": round(100 * float((diff > 1).mean()), 4),
    }
    for v in variants:
        names = stages[v][0].keys()
        out[v] = {
            "total_min_s": round(min(totals[v]), 3),
            "total_median_s": round(statistics.median(totals[v]), 3),
            "stages_min_s": {k: round(min(s[k] for s in stages[v]), 3) for k in names},
            "stages_median_s": {k: round(statistics.median(s[k] for s in stages[v]), 3) for k in names},
        }
    text = json.dumps(out, indent=1)
    print(text)
    if a.json:
        a.json.write_text(text + "\n")


if __name__ == "__main__":
    main()

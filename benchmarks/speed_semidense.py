"""Speed of the semi-dense stage on a 1080p pair, split by step, with sgbm as the baseline.

    python benchmarks/speed_semidense.py --size 1920x1080 --range -100 100 --repeat 3 [--threads 2]

Prints JSON: per-step seconds (features for both views, correlation + regression for both
reference views in row chunks, upsampling + left-right check + threshold), the whole semi-dense
stage (``estimate_raw``), the full backend call with background filling (``estimate``), peak RSS,
and the sgbm backend's ``estimate`` on the same pair in the same run.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np
import torch

from stereo2view.disparity.base import create_backend
from stereo2view.disparity.learned import _to_tensor
from stereo2view.disparity.model.semidense import candidate_range, cost_volumes, regress
from stereo2view.evaluation.speed import peak_rss_mib
from stereo2view.synthetic import synthetic_pair
from stereo2view.types import DisparityRange


def _best(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--size", default="1920x1080")
    ap.add_argument("--range", type=float, nargs=2, default=(-100, 100))
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--no-sgbm", action="store_true")
    a = ap.parse_args()
    if a.threads:
        torch.set_num_threads(a.threads)
    w, h = map(int, a.size.lower().split("x"))
    drange = DisparityRange(*a.range)
    pair, gt = synthetic_pair(w, h, drange)
    sd = create_backend("semidense")
    net = sd.net
    sd.estimate(pair, drange)  # warm-up
    left, right = _to_tensor(pair.left, net.divisor), _to_tensor(pair.right, net.divisor)
    kmin, kmax = candidate_range(drange.dmin, drange.dmax)
    with torch.inference_mode():
        t_feat = _best(lambda: (net._extract_fused(left), net._extract_fused(right)), a.repeat)
        fl, fr = net._extract_fused(left).float(), net._extract_fused(right).float()
        scale = net.log_scale.exp()

        def corr():
            d = kmax - kmin + 1
            rows = max(1, int((64 << 20) // (fl.shape[-1] * d * 4 * 6)))
            for y in range(0, fl.shape[2], rows):
                cl, cr = cost_volumes(
                    fl[:, :, y : y + rows], fr[:, :, y : y + rows], kmin, kmax, scale, math.ceil(w / 4)
                )
                regress(cl, kmin)
                regress(cr, kmin)

        t_corr = _best(corr, a.repeat)
    t_raw = _best(lambda: sd.estimate_raw(pair, drange), a.repeat)
    t_full = _best(lambda: sd.estimate(pair, drange), a.repeat)
    raw = sd.estimate_raw(pair, drange)
    valid = raw["valid_left"]
    err = np.abs(raw["d_left"] - gt)
    out = {
        "size": [w, h],
        "range": [drange.dmin, drange.dmax],
        "threads": torch.get_num_threads(),
        "semidense": {
            "version": sd.version,
            "features_both_views_s": round(t_feat, 3),
            "correlation_regression_both_refs_s": round(t_corr, 3),
            "upsample_checks_s": round(max(t_raw - t_feat - t_corr, 0.0), 3),
            "semidense_stage_s": round(t_raw, 3),
            "estimate_with_fill_s": round(t_full, 3),
            "density_pct": round(100 * float(valid.mean()), 2),
            "bad2_valid_pct": round(100 * float((err[valid] > 2).mean()), 2),
        },
    }
    if not a.no_sgbm:
        sg = create_backend("sgbm")
        sg.estimate(pair, drange)
        out["sgbm"] = {"estimate_s": round(_best(lambda: sg.estimate(pair, drange), a.repeat), 3)}
    out["peak_rss_mib"] = round(peak_rss_mib(), 1)
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()

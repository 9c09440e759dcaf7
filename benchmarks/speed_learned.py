"""Speed of the full learned model at 1080p, split by stage, with its FLOP floor, and sgbm beside it.

    python benchmarks/speed_learned.py --size 1920x1080 --range -100 100 --repeat 3 \
        [--weights learned_v1] [--pipeline-frames 30] [--json out.json]

The pair (``--pair``): ``clip`` (default), the first frame of ``speed_pipeline.py``'s 1080p clip
(scikit-image's motorcycle, upscaled 3x, right view moved 80 px), uncompressed; or ``synthetic``
(:func:`stereo2view.synthetic.synthetic_pair`). The post-processing's time depends on the maps:
the edge median works only where a map steps (28 % of the clip frame's pixels, 5 % of the
synthetic pair's), so the stages are timed as they run inside the backend on this pair.

Prints JSON:
* ``stages_s``: ``LearnedBackend.stage_seconds`` of its fastest ``estimate`` (rows fitted once, as
  the pipeline runs it): features (both views), correlation + regression (both reference views,
  with the narrowed second pass), completion with refinement and convex upsampling (both views),
  stage 1's maps at input size, the census propagation (stage-1 seeds, block matching), the
  occlusion fill, the final median, the colour-guided median at depth edges, the sub-pixel polish
  (:mod:`stereo2view.disparity.subpixel`), the confidence, and ``total``; best of ``--repeat``;
* ``isolated_s``: parts timed alone on the same pair: the completion without and with the
  local-cost refinement (its cost is the difference), and the propagation on the network's maps
  with the compiled choice step and with its numpy reference (same output: the baseline of the
  compiled one);
* ``gflop``: model GFLOPs per frame (torch's FLOP counter: convolutions and matmuls; the
  correlation counted as its matmuls), ``matmul_gflops``: this machine's measured rate (fp32 and
  bf16 2048^3 matmuls), ``precision``: what the backend's nets run in here (``bf16`` where the CPU
  computes it natively, else ``fp32``: :mod:`stereo2view.disparity.model.precision`) and
  ``floor_s``: the time the FLOPs imply at that precision's rate;
* ``sgbm_s``: the sgbm backend on the same pair in the same run;
* with ``--pipeline-frames N``: ``benchmarks/speed_pipeline.py`` on an N-frame 1080p SBS clip for
  ``learned`` and ``sgbm`` (decode, disparity, synthesis of one view pair, encode; per frame);
* ``fast``: the same for the ``fast`` preset's backend options (``work_pixels``: the chain on a
  smaller working frame, :mod:`stereo2view.disparity.work_scale`): ``backend_estimate`` and, with
  ``--pipeline-frames``, its pipeline;
* ``row_fit``: the fit of the pair's row offset (:mod:`stereo2view.disparity.vertical`) that each
  backend call makes, and ``*_rows_fitted_once``: the calls with the offset fitted once, as the
  pipeline runs them;
* ``peak_rss_mib`` of this process.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import torch
from _backends import stage1_outputs
from torch.utils.flop_counter import FlopCounterMode, conv_flop_count, register_flop_formula

from stereo2view.config import load_preset
from stereo2view.disparity.base import create_backend
from stereo2view.disparity.model.semidense import candidate_range, upsample_to_input
from stereo2view.disparity.propagation import channel_mean, propagate_views
from stereo2view.disparity.vertical import fit_row_offset
from stereo2view.evaluation.speed import peak_rss_mib
from stereo2view.heap import retain_freed_memory
from stereo2view.synthetic import synthetic_pair
from stereo2view.types import DisparityRange

if hasattr(torch.ops.mkldnn, "_convolution_pointwise"):  # the inference copies' fused convolutions

    @register_flop_formula(torch.ops.mkldnn._convolution_pointwise)
    def _pointwise_conv_flop(x_shape, *args, out_shape=None, **kwargs) -> int:
        """FLOPs of oneDNN's conv + post-op (torch's counter does not know it): the convolution's.
        Arguments after the input: ``(weight, bias, ...)``, or ``(other, weight, ...)`` for the
        binary overload, whose eighth is the binary op's name."""
        w_shape = args[1] if len(args) > 7 and isinstance(args[7], str) else args[0]
        return conv_flop_count(x_shape, w_shape, out_shape, transposed=False)


def _best(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def _fastest_stages(backend, pair, drange, repeat: int) -> dict[str, float]:
    """``backend.stage_seconds`` of its fastest ``estimate`` of ``pair`` in ``repeat`` calls."""
    best: dict[str, float] = {}
    for _ in range(repeat):
        backend.estimate(pair, drange)
        if not best or backend.stage_seconds["total"] < best["total"]:
            best = backend.stage_seconds
    return best


def matmul_rate(dtype: torch.dtype, n: int = 2048) -> float:
    a, b = torch.randn(n, n, dtype=dtype), torch.randn(n, n, dtype=dtype)
    torch.matmul(a, b)
    t = _best(lambda: torch.matmul(a, b), 3)
    return 2 * n**3 / t / 1e9


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--size", default="1920x1080")
    ap.add_argument("--range", type=float, nargs=2, default=(-100, 100))
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--pair", choices=("clip", "synthetic"), default="clip")
    ap.add_argument("--weights", default="learned_v1")
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--pipeline-frames", type=int, default=0)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument(
        "--system-malloc",
        action="store_true",
        help="leave glibc's malloc as it is (the CLI keeps freed memory)",
    )
    a = ap.parse_args()
    if not a.system_malloc:
        retain_freed_memory()  # as the CLI does (stereo2view.heap)
    if a.threads:
        torch.set_num_threads(a.threads)
    w, h = map(int, a.size.lower().split("x"))
    drange = DisparityRange(*a.range)
    if a.pair == "clip":
        from speed_pipeline import clip_frame  # this folder's pipeline benchmark: the same frame

        pair = clip_frame(w, h)
    else:
        pair, _ = synthetic_pair(w, h, drange)
    be = create_backend("learned", weights=a.weights, device="cpu")
    net = be.net
    s1 = net.stage1
    be.estimate(pair, drange)  # warm-up (oneDNN primitives)
    kmin, kmax = candidate_range(drange.dmin, drange.dmax)
    with torch.inference_mode():
        lt, rt, fl, fr, reg_l, reg_r = stage1_outputs(net, pair, drange)

        def complete():
            return net.complete(lt, rt, fl, fr, reg_l, reg_r, with_scales=False, fused=True)

        t_comp = _best(complete, a.repeat)
        net.completion.use_refine = False
        t_comp_only = _best(complete, a.repeat)
        net.completion.use_refine = True
        c = complete()
        n_l, n_r = c.left.full[0, :h, :w].numpy(), c.right_mirrored.full[0].flip(-1)[:h, :w].numpy()
        g_l, g_r = channel_mean(pair.left), channel_mean(pair.right)  # the backend's greys
        seeds = tuple(upsample_to_input(r, h, w)[0][0].float().numpy() for r in (reg_l, reg_r))
        propagate_views(g_l, g_r, n_l, n_r, *be.propagation, seeds=seeds)  # compiles (cached after)
        t_prop = _best(lambda: propagate_views(g_l, g_r, n_l, n_r, *be.propagation, seeds=seeds), a.repeat)
        t_prop_np = _best(
            lambda: propagate_views(g_l, g_r, n_l, n_r, *be.propagation, seeds=seeds, engine="numpy"),
            a.repeat,
        )
        with FlopCounterMode(display=False) as fc_feat:
            s1.extract(lt)
        with FlopCounterMode(display=False) as fc_comp:
            complete()

    stages_fitting = _fastest_stages(be, pair, drange, a.repeat)  # fits the pair's rows each call
    rows = fit_row_offset([pair])
    be.fix_row_offset(rows)  # as the pipeline runs it: fitted once per run
    stages = _fastest_stages(be, pair, drange, a.repeat)
    d = kmax - kmin + 1
    hq, wq = fl.shape[-2:]
    corr_flop = 2 * 2 * hq * wq * fl.shape[1] * d  # both reference views, one dot product per candidate
    gflop = {
        "features": 2 * fc_feat.get_total_flops() / 1e9,
        "correlation": corr_flop / 1e9,
        "completion": fc_comp.get_total_flops() / 1e9,
    }
    gflop["total"] = sum(gflop.values())
    rates = {"fp32": matmul_rate(torch.float32), "bf16": matmul_rate(torch.bfloat16)}
    precision = "bf16" if be.bf16 else "fp32"  # the nets' copies run in this (bf16="auto")
    fast_opts = dict(load_preset("fast").settings.get("options", {}))
    fast = create_backend("learned", weights=a.weights, device="cpu", **fast_opts)
    fast.estimate(pair, drange)
    t_fast = _fastest_stages(fast, pair, drange, a.repeat)["total"]
    fast.fix_row_offset(rows)
    t_fast_fixed = _fastest_stages(fast, pair, drange, a.repeat)["total"]
    sgbm = create_backend("sgbm")
    sgbm.estimate(pair, drange)
    t_sgbm = _best(lambda: sgbm.estimate(pair, drange), a.repeat)
    out = {
        "size": [w, h],
        "range": [drange.dmin, drange.dmax],
        "threads": torch.get_num_threads(),
        "system_malloc": a.system_malloc,
        "weights": be.version,
        "stages_s": {k: round(v, 3) for k, v in stages.items()},
        "isolated_s": {
            "completion_without_refinement": round(t_comp_only, 3),
            "completion_with_refinement": round(t_comp, 3),
            "refinement": round(t_comp - t_comp_only, 3) if net.completion.refine else 0.0,
            "propagation_on_network_maps": round(t_prop, 3),
            "propagation_numpy_reference": round(t_prop_np, 3),
        },
        "backend_estimate": round(stages_fitting["total"], 3),
        "row_fit": round(stages_fitting["row_fit"], 3),
        "backend_estimate_rows_fitted_once": round(stages["total"], 3),
        "gflop": {k: round(v, 2) for k, v in gflop.items()},
        "matmul_gflops": {k: round(v, 1) for k, v in rates.items()},
        "precision": precision,
        "floor_s": round(gflop["total"] / rates[precision], 3),
        "fast": {
            "options": fast_opts,
            "backend_estimate": round(t_fast, 3),
            "backend_estimate_rows_fitted_once": round(t_fast_fixed, 3),
        },
        "sgbm_s": round(t_sgbm, 3),
        "peak_rss_mib": round(peak_rss_mib(), 1),
    }
    if a.pipeline_frames:
        script = Path(__file__).with_name("speed_pipeline.py")
        out["pipeline"] = {}
        runs = {"learned": ("learned", {}), "sgbm": ("sgbm", {}), "learned_fast": ("learned", fast_opts)}
        for label, (model, opts) in runs.items():
            r = subprocess.run(
                [
                    sys.executable,
                    str(script),
                    "--frames",
                    str(a.pipeline_frames),
                    "--model",
                    model,
                    "--range",
                    *map(str, a.range),
                    *(["--system-malloc"] if a.system_malloc else []),
                    *[f"--model-option={k}={v}" for k, v in opts.items()],
                ],
                capture_output=True,
                text=True,
                check=True,
            )
            out["pipeline"][label] = json.loads(r.stdout)
    text = json.dumps(out, indent=2)
    print(text)
    if a.json:
        a.json.write_text(text + "\n")


if __name__ == "__main__":
    main()

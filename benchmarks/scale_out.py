"""Segment-parallel scaling on a local Ray instance (issue #11): wall time of one 720p conversion
computed in one process, by 1 Ray worker and by 2 Ray workers, the per-segment overhead and the
Ray start-up cost.

    python benchmarks/scale_out.py --frames 200 --segment-frames 25 --json out.json

Makes (once, cached in --work) a 2560x720 SBS H.264 + AAC clip (benchmarks/_clips.py) and runs,
in this order, each with one thread per process (``--threads 1``):

- ``single``: :func:`stereo2view.pipeline.run` in this process, the whole clip as one job;
- ``single_segmented``: the same, one ``--segment k/N`` job per segment in turn (same process,
  model loaded once), then ``join``: the cost of splitting (each segment's start-up, temporal
  warm-up and video part) without Ray;
- ``ray1`` and ``ray2``: :func:`stereo2view.executor.run_ray` with 1 and 2 actors.

Prints JSON: wall seconds of each, the speed-up of 2 workers over 1, the per-segment overhead
``(single_segmented - single) / segments`` and Ray's start-up (``ray.init`` until the cluster
answers; the actors' model loads are inside the first segments). The machine's core count bounds
the speed-up: compare ``ray2`` with ``os.cpu_count()``.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

from _clips import pan_clip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--segment-frames", type=int, default=25)
    ap.add_argument("--model", default="sgbm")
    ap.add_argument("--range", type=float, nargs=2, default=(-48, 48))
    ap.add_argument("--runs", default="single,single_segmented,ray1,ray2")
    ap.add_argument("--work", type=Path, default=Path("/tmp/s2v_bench"))
    ap.add_argument("--json", type=Path)
    a = ap.parse_args()

    from stereo2view.config import build_config
    from stereo2view.executor import run_ray
    from stereo2view.io.segments import join_output, segment_count
    from stereo2view.io.video import VideoReader
    from stereo2view.pipeline import _backend, run

    a.work.mkdir(parents=True, exist_ok=True)
    clip = pan_clip(a.work / f"m720_{a.frames}_SBS.mp4", a.frames, 1280, 720)
    n_seg = segment_count(a.frames, a.segment_frames)

    def config(name: str, **extra):
        settings = {"range": tuple(a.range), "model": a.model, "threads": 1}
        settings["segment_frames"] = a.segment_frames
        settings.update(extra)
        return build_config([clip], settings, output=a.work / f"scale_{name}")

    report: dict = {
        "clip": str(clip),
        "frames": a.frames,
        "segment_frames": a.segment_frames,
        "segments": n_seg,
        "model": a.model,
        "range": list(a.range),
        "cpu_count": os.cpu_count(),
        "runs": {},
    }
    outputs: dict[str, Path] = {}
    for name in a.runs.split(","):
        t0 = time.perf_counter()
        extra = {}
        if name == "single":
            res = run(config(name))
        elif name == "single_segmented":
            cfg0 = config(name, segment=f"1/{n_seg}")
            backend = _backend(cfg0)
            for k in range(1, n_seg + 1):
                res = run(config(name, segment=f"{k}/{n_seg}"), backend=backend)
            for p in res.outputs:
                if p.suffix in {".mp4", ".mkv", ".mov"}:
                    join_output(p)
        elif name.startswith("ray"):
            workers = int(name[3:])
            res = run_ray(config(name, executor="ray", workers=workers), workers=workers)
            extra = {"ray_startup_s": round(res.seconds.get("ray_startup", float("nan")), 2)}
        else:
            raise SystemExit(f"unknown run {name!r}")
        wall = time.perf_counter() - t0
        video = next(p for p in res.outputs if p.suffix in {".mp4", ".mkv", ".mov"})
        outputs[name] = video
        frames = VideoReader(video).frame_count
        report["runs"][name] = {
            "wall_s": round(wall, 1),
            "s_per_frame": round(wall / a.frames, 3),
            "output_frames": frames,
            **extra,
        }
        print(name, report["runs"][name], flush=True)

    r = report["runs"]
    if "ray1" in r and "ray2" in r:
        report["speedup_2_over_1_workers"] = round(r["ray1"]["wall_s"] / r["ray2"]["wall_s"], 2)
    if "single" in r and "single_segmented" in r:
        report["per_segment_overhead_s"] = round(
            (r["single_segmented"]["wall_s"] - r["single"]["wall_s"]) / n_seg, 2
        )
    if "single" in r and "ray1" in r:
        report["ray1_over_single"] = round(r["ray1"]["wall_s"] / r["single"]["wall_s"], 3)
    report["outputs_identical_frames"] = _same_frames(list(outputs.values()))
    text = json.dumps(report, indent=2)
    print(text)
    if a.json:
        a.json.write_text(text + "\n")


def _same_frames(videos: list[Path]) -> bool | None:
    """Whether every output decodes to the same frames as the first (``None``: fewer than two);
    streamed frame by frame."""
    import numpy as np

    from stereo2view.io.video import VideoReader

    if len(videos) < 2:
        return None
    for v in videos[1:]:
        try:
            for x, y in zip(VideoReader(videos[0]), VideoReader(v), strict=True):
                if not np.array_equal(x.image, y.image):
                    return False
        except ValueError:  # different frame counts
            return False
    return True


if __name__ == "__main__":
    main()

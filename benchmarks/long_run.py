"""Memory over a long clip: resident memory every 100 frames of one conversion, and whether it
stays flat (issue #11: peak RSS after 2,000 frames of 720p within 5 % of the peak after 100).

    python benchmarks/long_run.py --frames 2000 --model sgbm --range -48 48 --json out.json

Makes (once, cached in --work) a 2560x720 SBS H.264 + AAC clip (benchmarks/_clips.py), converts
it with ``stereo2view.pipeline.run`` (comfort preset: two views, SBS video with the audio copied)
and samples the process's current RSS (VmRSS) and peak RSS (getrusage) every 100 frames.
Prints JSON: the samples, peak after 100 frames, peak at the end, their ratio, seconds per frame.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from _clips import pan_clip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=2000)
    ap.add_argument("--model", default="sgbm")
    ap.add_argument("--preset", default="comfort")
    ap.add_argument("--range", type=float, nargs=2, default=(-48, 48))
    ap.add_argument("--every", type=int, default=100)
    ap.add_argument("--work", type=Path, default=Path("/tmp/s2v_bench"))
    ap.add_argument("--json", type=Path)
    a = ap.parse_args()

    from stereo2view.config import build_config
    from stereo2view.evaluation.speed import current_rss_mib, peak_rss_mib
    from stereo2view.io.video import VideoReader
    from stereo2view.pipeline import run

    a.work.mkdir(parents=True, exist_ok=True)
    clip = pan_clip(a.work / f"m720_{a.frames}_SBS.mp4", a.frames, 1280, 720)
    out = a.work / f"long_{a.model}"
    cfg = build_config([clip], {"range": tuple(a.range), "model": a.model}, preset=a.preset, output=out)
    samples: list[dict[str, float]] = []
    t0 = time.perf_counter()

    def progress(done: int, total: int | None) -> None:
        if done and (done % a.every == 0 or done == total):
            samples.append(
                {
                    "frame": done,
                    "rss_mib": round(current_rss_mib() or float("nan"), 1),
                    "peak_rss_mib": round(peak_rss_mib(), 1),
                    "seconds": round(time.perf_counter() - t0, 1),
                }
            )
            print(json.dumps(samples[-1]), file=sys.stderr, flush=True)

    res = run(cfg, progress)
    wall = time.perf_counter() - t0
    video = next(p for p in res.outputs if p.suffix in {".mp4", ".mkv", ".mov"})
    reader = VideoReader(video)
    first = next(s for s in samples if s["frame"] >= min(a.every, a.frames))
    last = samples[-1]
    report = {
        "clip": str(clip),
        "frames": a.frames,
        "model": a.model,
        "preset": a.preset,
        "range": list(a.range),
        "wall_s": round(wall, 1),
        "wall_per_frame_s": round(wall / a.frames, 3),
        "seconds_per_frame": {k: round(v / a.frames, 3) for k, v in res.seconds.items()},
        "peak_rss_mib_after_first": first["peak_rss_mib"],
        "peak_rss_mib_at_end": last["peak_rss_mib"],
        "peak_growth_pct": round(100 * (last["peak_rss_mib"] / first["peak_rss_mib"] - 1), 2),
        "rss_growth_pct": round(100 * (last["rss_mib"] / first["rss_mib"] - 1), 2),
        "output_frames": reader.frame_count,
        "output_has_audio": reader.has_audio,
        "samples": samples,
    }
    text = json.dumps(report, indent=2)
    print(text)
    if a.json:
        a.json.write_text(text + "\n")


if __name__ == "__main__":
    main()

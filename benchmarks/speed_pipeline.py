"""Seconds per 1080p frame through the whole pipeline, split by stage, and peak memory.

    python benchmarks/speed_pipeline.py --frames 100 --model sgbm --preset comfort --range -100 100

Makes (once, cached in --work) a 3840x1080 SBS H.264 clip with an AAC track from scikit-image's
motorcycle pair (upscaled 3x, right view shifted so disparities are signed, panned), runs
``stereo2view.pipeline.run`` on it and prints JSON: ``RunResult.seconds`` per stage and per
frame, frames/s, peak RSS, and whether the output kept every frame and the audio. The wall time
a frame includes the setup (model, sampled frames, range, row fit: ``setup_s``);
``steady_per_frame_s`` is a movie's rate, from the frames written after the first
``STEADY_AFTER``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import cv2
import numpy as np

STEADY_AFTER = 4  # frames: the steady per-frame time is measured after these


def _clip_views() -> tuple[np.ndarray, np.ndarray]:
    """The clip's uint8 source views: scikit-image's motorcycle upscaled 3x, the right view moved
    80 px (``d - 80``: its range fits -100..100)."""
    from skimage import data

    from stereo2view.samples import _shift_right

    left, right, _ = data.stereo_motorcycle()
    left = cv2.resize(left, None, fx=3, fy=3, interpolation=cv2.INTER_CUBIC)
    right = _shift_right(cv2.resize(right, None, fx=3, fy=3, interpolation=cv2.INTER_CUBIC), 80)
    return left, right


def _crops(n: int, width: int, left_width: int) -> np.ndarray:
    return np.linspace(80, left_width - width, n).astype(int)


def make_clip(path: Path, n: int) -> Path:
    from stereo2view.samples import write_sbs_video

    if path.exists():
        return path
    left, right = _clip_views()
    y0 = (left.shape[0] - 1080) // 2
    frames = (
        np.concatenate([left[y0 : y0 + 1080, x : x + 1920], right[y0 : y0 + 1080, x : x + 1920]], 1)
        for x in _crops(n, 1920, left.shape[1])
    )
    write_sbs_video(path, frames, crf=18)
    return path


def clip_frame(width: int = 1920, height: int = 1080):  # -> StereoPair (imported late, as above)
    """The clip's first frame as a float32 pair, before the video encoding (``width x height``
    crops of the same views; 1920x1080 is the clip's own frame)."""
    from stereo2view.types import StereoPair

    left, right = _clip_views()
    x, y0 = int(_crops(2, width, left.shape[1])[0]), (left.shape[0] - height) // 2
    views = (v[y0 : y0 + height, x : x + width].astype(np.float32) / np.float32(255) for v in (left, right))
    return StereoPair(*(np.ascontiguousarray(v) for v in views))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--model", default="sgbm")
    ap.add_argument("--preset", default="comfort")
    ap.add_argument("--range", type=float, nargs=2, default=(-100, 100))
    ap.add_argument("--work", type=Path, default=Path("/tmp/s2v_speed"))
    ap.add_argument(
        "--system-malloc",
        action="store_true",
        help="leave glibc's malloc as it is (the CLI keeps freed memory)",
    )
    ap.add_argument(
        "--no-temporal-prior",
        action="store_true",
        help="the learned backends without the previous frame's maps (their cost, measured)",
    )
    ap.add_argument(
        "--model-option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="keyword argument of the backend, repeatable (as the CLI's; e.g. work_pixels=518400)",
    )
    ap.add_argument("--encoder-preset", default=None, help="x264 preset (the CLI's --encoder-preset)")
    a = ap.parse_args()
    if not a.system_malloc:
        from stereo2view.heap import retain_freed_memory

        retain_freed_memory()  # as the CLI does

    from stereo2view.config import build_config
    from stereo2view.evaluation.speed import peak_rss_mib
    from stereo2view.io.video import VideoReader
    from stereo2view.pipeline import run

    a.work.mkdir(parents=True, exist_ok=True)
    clip = make_clip(a.work / f"m1080_{a.frames}_SBS.mp4", a.frames)
    out = a.work / f"out_{a.model}"
    flags = {"range": tuple(a.range), "model": a.model, "temporal_prior": not a.no_temporal_prior}
    if a.model_option:
        flags["options"] = a.model_option
    if a.encoder_preset:
        flags["encoder_preset"] = a.encoder_preset
    cfg = build_config([clip], flags, preset=a.preset, output=out)
    done_at: dict[int, float] = {}  # frames written -> when

    def progress(done: int, _total: int | None) -> None:
        done_at.setdefault(done, time.perf_counter())

    t0 = time.perf_counter()
    res = run(cfg, progress)
    wall = time.perf_counter() - t0
    n = a.frames
    # A movie's frames: after the setup (model, sampling, range, row fit) and the first frames
    # (caches, allocations); the wall per frame above includes them.
    k0 = min(STEADY_AFTER, n - 1)
    steady = (done_at[n] - done_at[k0]) / (n - k0) if n in done_at and k0 in done_at else None
    video = next(p for p in res.outputs if p.suffix in {".mp4", ".mkv", ".mov"})
    reader = VideoReader(video)
    from stereo2view.disparity.model.precision import cpu_has_native_bf16

    print(
        json.dumps(
            {
                "clip": str(clip),
                "frames": n,
                "model": a.model,
                "preset": a.preset,
                "model_options": a.model_option,
                "encoder_preset": cfg.output.encoder_preset,
                "range": list(a.range),
                "cpu": _cpu_model(),
                "cpu_native_bf16": cpu_has_native_bf16(),  # the learned nets' precision (bf16="auto")
                "system_malloc": a.system_malloc,
                "temporal_prior": not a.no_temporal_prior,
                "seconds_total": {k: round(v, 2) for k, v in res.seconds.items()},
                "seconds_per_frame": {k: round(v / n, 3) for k, v in res.seconds.items()},
                "wall_per_frame_s": round(wall / n, 3),
                "setup_s": round(done_at[0] - t0, 2) if 0 in done_at else None,
                "steady_per_frame_s": None if steady is None else round(steady, 3),
                "steady_after_frames": k0,
                "frames_per_s": round(n / wall, 3),
                "peak_rss_mib": round(peak_rss_mib(), 1),
                "output": str(video),
                "output_frames": reader.frame_count,
                "output_has_audio": reader.has_audio,
            },
            indent=2,
        )
    )


def _cpu_model() -> str | None:
    """The CPU's model name (``/proc/cpuinfo``), where the system says."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return None


if __name__ == "__main__":
    main()

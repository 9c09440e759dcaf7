"""Whole-pipeline frames/s with ``--preset lookingglass`` on a 1080p SBS clip, before and after.

Each revision (``--old-rev``, default ``cb486cc``: before the display quilts and the compiled
synthesizer; ``--new-rev``, default ``HEAD``) is extracted with ``git archive`` into a temporary
folder and run in its own Python process (``stereo2view.pipeline.run`` on the same clip, same
settings: sgbm over ``--range``, 48 views, the preset's quilt). The clip is the 3840x1080 SBS
H.264 clip of ``speed_pipeline.py`` (cached in ``--work``). Reported per revision: frames/s (wall
of ``run``), seconds per frame by stage, CPU seconds (user + system, all threads of the process)
and CPU utilisation = CPU / wall (cores busy on average; this machine has ``os.cpu_count()``),
the output size and codec. A one-frame run first warms each revision up (numba compilation in
the fresh extract, codec start) and is not counted. Stage seconds are each stage's own time; with
overlapping stages (``new``) they add up to more than the wall time. Prints one JSON object.

    python benchmarks/speed_pipeline_lookingglass.py [--frames 6] [--old-rev cb486cc] [--new-rev HEAD]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tarfile
import tempfile
from io import BytesIO
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

DRIVER = r"""
import json, resource, sys, time
from pathlib import Path
sys.path.insert(0, sys.argv[1])
import stereo2view
from stereo2view.config import build_config
from stereo2view.io.video import VideoReader
from stereo2view.pipeline import run
clip, out, n = Path(sys.argv[2]), Path(sys.argv[3]), int(sys.argv[4])
settings = {"range": (float(sys.argv[5]), float(sys.argv[6])), "model": "sgbm", "frames": n}
warm = build_config([clip], {**settings, "frames": 1}, preset="lookingglass", output=out / "warm")
run(warm)  # compiles the numba kernels (a fresh extract has no cache), opens the codecs
cfg = build_config([clip], settings, preset="lookingglass", output=out)
r0 = resource.getrusage(resource.RUSAGE_SELF)
t0 = time.perf_counter()
res = run(cfg)
wall = time.perf_counter() - t0
r1 = resource.getrusage(resource.RUSAGE_SELF)
cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
video = next(p for p in res.outputs if p.suffix in {".mp4", ".mkv", ".mov"})
rd = VideoReader(video)
print(json.dumps({
    "package": str(Path(stereo2view.__file__).parent),
    "frames": n,
    "frames_per_s": round(n / wall, 4),
    "wall_s": round(wall, 2),
    "cpu_s": round(cpu, 2),
    "cpu_utilisation_cores": round(cpu / wall, 2),
    "seconds_per_frame": {k: round(v / n, 3) for k, v in res.seconds.items()},
    "output": f"{video.name} {rd.width}x{rd.height}, {rd.frame_count} frames",
}))
"""


def extract(rev: str, into: Path) -> Path:
    """The package at ``rev`` laid out as installed (``stereo2view/presets`` from ``presets/``)."""
    data = subprocess.run(
        ["git", "-C", str(ROOT), "archive", rev, "stereo2view", "presets"], check=True, capture_output=True
    ).stdout
    with tarfile.open(fileobj=BytesIO(data)) as t:
        t.extractall(into, filter="data")
    (into / "presets").rename(into / "stereo2view" / "presets")
    return into


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=6)
    ap.add_argument("--old-rev", default="cb486cc")
    ap.add_argument("--new-rev", default="HEAD")
    ap.add_argument("--range", type=float, nargs=2, default=(-100, 100))
    ap.add_argument("--work", type=Path, default=Path("/tmp/s2v_speed"))
    args = ap.parse_args(argv)
    from speed_pipeline import make_clip

    args.work.mkdir(parents=True, exist_ok=True)
    clip = make_clip(args.work / f"m1080_{args.frames}_SBS.mp4", args.frames)
    res: dict = {"clip": f"{clip.name} (3840x1080 SBS)", "preset": "lookingglass", "model": "sgbm"}
    res["cpu_count"] = os.cpu_count()
    with tempfile.TemporaryDirectory() as tmp:
        for tag, rev in (("old", args.old_rev), ("new", args.new_rev)):
            pkg = extract(rev, Path(tmp) / tag)
            out = Path(tmp) / f"out_{tag}"
            p = subprocess.run(
                [
                    sys.executable,
                    "-c",
                    DRIVER,
                    str(pkg),
                    str(clip),
                    str(out),
                    str(args.frames),
                    *map(str, args.range),
                ],
                capture_output=True,
                text=True,
                cwd=tmp,
            )
            if p.returncode != 0:
                res[tag] = {"rev": rev, "error": p.stderr.strip().splitlines()[-3:]}
                continue
            res[tag] = {"rev": rev, **json.loads(p.stdout.strip().splitlines()[-1])}
    if "frames_per_s" in res.get("old", {}) and "frames_per_s" in res.get("new", {}):
        res["speedup"] = round(res["new"]["frames_per_s"] / res["old"]["frames_per_s"], 1)
    print(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

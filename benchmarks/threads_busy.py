"""``--model semidense`` beside a busy process: wall time with each thread setting.

    python benchmarks/threads_busy.py --size 960x540 --frames 3 --threads default,1

Writes a frame folder of generated pairs (:func:`stereo2view.synthetic.layered_scene`, exact
signed disparities), then runs ``stereo2view DIR --model semidense --export disparity`` as a
subprocess, once per thread setting, first on a quiet machine and then beside a busy process
(``--busy`` workers, default one per core, spinning in pure Python). ``default`` is a run without
``--threads`` and without ``OMP_NUM_THREADS`` (every pool sized to the cores: what every run did
before ``--threads`` existed, and what the default still is). Prints JSON: seconds per frame,
total wall time and the run's own disparity-stage seconds per setting and load.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def _spin(stop) -> None:  # a busy process: one core's worth of pure-Python work
    x = 0
    while not stop.is_set():
        for _ in range(10000):
            x += 1


def make_frames(folder: Path, w: int, h: int, n: int) -> Path:
    from stereo2view.io.frames import write_image
    from stereo2view.synthetic import layered_scene

    for eye in ("left", "right"):
        (folder / eye).mkdir(parents=True, exist_ok=True)
    for i in range(n):
        left, right, _ = layered_scene(w, h, -24, 32, rect=(w // 3 + 4 * i, h // 4, w // 3, h // 2), seed=i)
        write_image(folder / "left" / f"b.{1001 + i}.png", left, np.uint8)
        write_image(folder / "right" / f"b.{1001 + i}.png", right, np.uint8)
    return folder


def convert(frames: Path, out: Path, threads: str) -> dict:
    cli = Path(sys.executable).with_name("stereo2view")
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    args = [str(cli), str(frames), "--model", "semidense", "--range", "-48", "48", "--export", "disparity"]
    args += ["--temporal", "off", "-o", str(out), "-v"] + (
        [] if threads == "default" else ["--threads", threads]
    )
    t = time.perf_counter()
    p = subprocess.run(args, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t
    if p.returncode:
        raise SystemExit(p.stderr)
    m = re.search(r"disparity ([0-9.]+)s", p.stderr)
    return {"wall_s": round(wall, 2), "disparity_s": float(m.group(1)) if m else None}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", default="960x540")
    ap.add_argument("--frames", type=int, default=3)
    ap.add_argument("--threads", default="default,1", help="comma-separated: default and/or numbers")
    ap.add_argument("--busy", type=int, default=os.cpu_count() or 2, help="spinning worker processes")
    ap.add_argument(
        "--quiet-too", action="store_true", help="also time each setting without the busy process"
    )
    a = ap.parse_args(argv)
    w, h = (int(v) for v in a.size.lower().split("x"))
    settings = [s.strip() for s in a.threads.split(",") if s.strip()]
    results: dict = {"size": a.size, "frames": a.frames, "cores": os.cpu_count(), "busy_workers": a.busy}
    with tempfile.TemporaryDirectory() as td:
        frames = make_frames(Path(td) / "shot", w, h, a.frames)
        convert(frames, Path(td) / "warm", "1")  # numba/torch caches warm, files in the page cache
        loads = (["quiet"] if a.quiet_too else []) + ["busy"]
        for load in loads:
            stop = mp.Event()
            spinners = [
                mp.Process(target=_spin, args=(stop,)) for _ in range(a.busy if load == "busy" else 0)
            ]
            for s in spinners:
                s.start()
            try:
                for th in settings:
                    r = convert(frames, Path(td) / f"o_{load}_{th}", th)
                    r["s_per_frame"] = round(r["wall_s"] / a.frames, 2)
                    results[f"{load}/threads={th}"] = r
            finally:
                stop.set()
                for s in spinners:
                    s.join()
    print(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

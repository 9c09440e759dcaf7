"""Views per frame, old vs new in one run: extra 1080p view, and a 48-view Looking Glass quilt.

The "old" synthesizer is the package at ``--old-rev`` (default ``cb486cc``, before the compiled
kernels), extracted with ``git archive`` into a temporary folder and imported as ``s2v_old``;
"new" is this checkout. Same 1080p frame and disparities for both (see ``speed_synthesis.py``:
Middlebury Aloe resized, signed disparities). Figures are the minimum over ``--repeat`` runs,
wall and process-CPU seconds (the CPU figure counts only this process, steadier on a shared
machine). Disparity estimation is excluded throughout.

* ``per_extra_view_s``: ``(t(9 views) - t(2 views)) / 7`` at 1920x1080.
* ``quilt_48_s``: 48 views of the Portrait quilt (8x6 at 3360x3360) from the 1080p frame, composed
  into the quilt frame. Old: every view at 1920x1080, tiled into a 15360x6480 quilt (what
  ``--preset lookingglass`` did); new: ``--quilt portrait`` (views rendered at the tile).

``--also REV`` adds a third column (e.g. the first compiled kernel, ``e7167e9``).

    python benchmarks/speed_views.py [--repeat 3] [--old-rev cb486cc] [--also e7167e9]
"""

from __future__ import annotations

import argparse
import importlib
import json
import subprocess
import sys
import tarfile
import tempfile
import time
from io import BytesIO
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

import numpy as np  # noqa: E402
from speed_synthesis import frame  # noqa: E402

from stereo2view.displays import compose_quilt, quilt_spec, resize_for_views  # noqa: E402
from stereo2view.synthesis.views import synthesize_views  # noqa: E402

P2 = [0.25, 0.75]
P9 = [float(p) for p in np.linspace(-0.25, 1.25, 9)]
P48 = [i / 47 for i in range(48)]


def old_package(rev: str, into: Path, name: str = "s2v_old"):
    """``stereo2view`` at ``rev`` imported as package ``name``: (views module, layouts module)."""
    data = subprocess.run(
        ["git", "-C", str(ROOT), "archive", rev, "stereo2view"], check=True, capture_output=True
    ).stdout
    with tarfile.open(fileobj=BytesIO(data)) as t:
        t.extractall(into, filter="data")
    (into / "stereo2view").rename(into / name)
    sys.path.insert(0, str(into))
    return importlib.import_module(f"{name}.synthesis.views"), importlib.import_module(f"{name}.io.layouts")


def best(fn, repeat: int) -> dict:
    out = {}
    for name, clock in (("wall", time.perf_counter), ("cpu", time.process_time)):
        ts = []
        for _ in range(repeat):
            t0 = clock()
            fn()
            ts.append(clock() - t0)
        out[name] = min(ts)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--old-rev", default="cb486cc")
    ap.add_argument(
        "--also",
        metavar="REV",
        help="also time the package at REV (e.g. an intermediate commit), reported as 'also'; its quilt "
        "is rendered at the tile size when REV has stereo2view.displays",
    )
    ap.add_argument("--skip-old-quilt", action="store_true", help="the old 48 full-size views take ~15 s")
    args = ap.parse_args(argv)
    pair, disp, source = frame()
    res: dict = {"size": f"{pair.width}x{pair.height}", "input": source}
    with tempfile.TemporaryDirectory() as tmp:
        old_views, old_layouts = old_package(args.old_rev, Path(tmp) / "old")
        runs = [("old", old_views.synthesize_views), ("new", synthesize_views)]
        if args.also:
            also_views, _ = old_package(args.also, Path(tmp) / "also", "s2v_also")
            runs.insert(1, ("also", also_views.synthesize_views))
            res["also_rev"] = args.also
        for _, fn in runs:  # compile / warm up
            fn(pair, disp, [0.5])
        for tag, fn in runs:
            t2 = best(lambda fn=fn: fn(pair, disp, P2), args.repeat)
            t9 = best(lambda fn=fn: fn(pair, disp, P9), args.repeat)
            res[tag] = {
                "per_extra_view_s": {k: round((t9[k] - t2[k]) / 7, 4) for k in t2},
                "2_views_s": {k: round(v, 3) for k, v in t2.items()},
                "9_views_s": {k: round(v, 3) for k, v in t9.items()},
            }
        spec = quilt_spec(48, (pair.width, pair.height), "portrait")

        def new_quilt():
            p, d = resize_for_views(pair, disp, spec.render_size)
            return compose_quilt([v.image for v in synthesize_views(p, d, P48)], spec)

        def old_quilt():
            vs = old_views.synthesize_views(pair, disp, P48)
            return old_layouts.quilt([v.image for v in vs], 8, 6)[0]

        if args.also:
            also_displays = importlib.import_module("s2v_also.displays")  # a REV without it fails here

            def also_quilt():
                p, d = also_displays.resize_for_views(pair, disp, spec.render_size)
                return also_displays.compose_quilt(
                    [v.image for v in also_views.synthesize_views(p, d, P48)], spec
                )

            also_quilt()
            res["also"]["quilt_48_s"] = {k: round(v, 3) for k, v in best(also_quilt, args.repeat).items()}
        q = new_quilt()
        res["new"]["quilt_48_s"] = {k: round(v, 3) for k, v in best(new_quilt, args.repeat).items()}
        res["new"]["quilt_size"] = (
            f"{q.shape[1]}x{q.shape[0]}, views {spec.render_size[0]}x{spec.render_size[1]}"
        )
        if not args.skip_old_quilt:
            res["old"]["quilt_48_s"] = {k: round(v, 3) for k, v in best(old_quilt, 1).items()}
            res["old"]["quilt_size"] = f"{8 * pair.width}x{6 * pair.height}, views {pair.width}x{pair.height}"
    for k in ("wall", "cpu"):
        o, n = res["old"]["per_extra_view_s"][k], res["new"]["per_extra_view_s"][k]
        res.setdefault("speedup_per_extra_view", {})[k] = round(o / max(n, 1e-9), 1)
        if args.also:
            a = res["also"]["per_extra_view_s"][k]
            res.setdefault("speedup_per_extra_view_vs_also", {})[k] = round(a / max(n, 1e-9), 1)
    print(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

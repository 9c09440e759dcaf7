"""The learned chain's parts timed alone on the inputs they get inside the backend (1080p clip frame).

    python benchmarks/speed_chain_parts.py [--repeat 5] [--json out.json]

The backend runs once on the first frame of ``speed_pipeline.py``'s clip (−100..100); the inputs
of the propagation, the occlusion fill and the colour-guided edge median are captured on the way,
then each part (both views, as the backend runs it) and the completion network are timed alone,
best of ``--repeat``. Whole-backend times on a 2-core VM drift by up to a quarter between runs;
parts timed alone drift less, so this is the script for an A/B of one change: run it on both
commits, alternately, e.g. the older one's package from a worktree:

    git worktree add /tmp/base <commit>
    PYTHONPATH=/tmp/base python benchmarks/speed_chain_parts.py   # "package": /tmp/base/...
    python benchmarks/speed_chain_parts.py

Prints JSON: ``seconds`` per part, ``package`` (the path the package was imported from).
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from _backends import stage1_outputs

import stereo2view
import stereo2view.disparity.learned as learned_module
from stereo2view.disparity.base import create_backend
from stereo2view.heap import retain_freed_memory
from stereo2view.types import DisparityRange

PARTS = {  # the backend module's names of the parts captured
    "propagation": "propagate_views",
    "occlusion_fill": "fill_inconsistent",
    "edge_median": "edge_weighted_median_views",
}


def _best(fn: Callable[[], Any], repeat: int) -> float:
    fn()  # warm-up (compiled kernels, oneDNN primitives)
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return round(min(times), 3)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args()
    retain_freed_memory()  # as the CLI does
    torch.set_num_threads(a.threads)
    from speed_pipeline import clip_frame  # this folder's pipeline benchmark: the same frame

    pair, drange = clip_frame(1920, 1080), DisparityRange(-100, 100)
    captured: dict[str, tuple[Callable[..., Any], tuple, dict]] = {}

    def capture(part: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            captured.setdefault(part, (fn, args, kwargs))
            return fn(*args, **kwargs)

        return wrapper

    originals = {name: getattr(learned_module, name) for name in PARTS.values()}
    for part, name in PARTS.items():
        setattr(learned_module, name, capture(part, originals[name]))
    try:
        be = create_backend("learned", device="cpu")
        be.estimate(pair, drange)
    finally:
        for name, fn in originals.items():
            setattr(learned_module, name, fn)
    seconds = {part: _best(lambda c=captured[part]: c[0](*c[1], **c[2]), a.repeat) for part in PARTS}
    with torch.inference_mode():
        inputs = stage1_outputs(be.net, pair, drange)
        complete = be.net.complete
        seconds["completion"] = _best(lambda: complete(*inputs, with_scales=False, fused=True), a.repeat)
    out = {"package": str(Path(stereo2view.__file__).parent), "threads": a.threads, "seconds": seconds}
    text = json.dumps(out, indent=2)
    print(text)
    if a.json:
        a.json.write_text(text + "\n")


if __name__ == "__main__":
    main()

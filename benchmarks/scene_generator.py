"""Throughput of the procedural scene generator (one process, one core), as used in training.

python benchmarks/scene_generator.py --scenes 64 --size 192 384
"""

from __future__ import annotations

import argparse
import json
import time

import cv2
import numpy as np

from stereo2view.training.data import make_batch
from stereo2view.training.scenes import SceneConfig
from stereo2view.training.textures import TexturePool


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", type=int, default=64)
    ap.add_argument("--size", type=int, nargs=2, default=(192, 384), metavar=("H", "W"))
    a = ap.parse_args()
    cv2.setNumThreads(1)
    t0 = time.perf_counter()
    pool = TexturePool()
    t_pool = time.perf_counter() - t0
    cfg = SceneConfig(height=a.size[0], width=a.size[1])
    batches = a.scenes // 8
    t0 = time.perf_counter()
    for i in range(batches):
        make_batch(np.random.default_rng([0, i]), pool, 8, cfg)
    dt = time.perf_counter() - t0
    print(
        json.dumps(
            {
                "textures": len(pool),
                "pool_load_s": round(t_pool, 2),
                "size": list(a.size),
                "scenes": batches * 8,
                "scenes_per_s": round(batches * 8 / dt, 2),
                "ms_per_scene": round(1000 * dt / (batches * 8), 1),
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()

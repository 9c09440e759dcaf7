"""Dense accuracy when the views are not what a matcher expects: the right view moved down by part
of a pixel or one pixel (imperfect rectification) or exposed differently (gain and gamma), or
both views grey (monochrome cameras).

    python benchmarks/robustness.py [--datasets middlebury2006 ...] \
        [--backends sgbm sgbm:align_rows=true learned learned:align_rows=false]
        [--variants plain down0.5 down1 exposure grey noise] [--json out.json]

Per dataset, backend and variant of the right view: the mean dense bad-2 % over all GT pixels
(KITTI: D1 %), against the unchanged left view's GT (a vertical move of the right view leaves
``d = x_L - x_R`` as it is). Variants: ``plain``; ``down0.5`` / ``down1`` (the right view's
content moved down 0.5 / 1 px, linear); ``exposure`` (``0.7 * R^1.3``); ``grey`` (both views
grey, as from monochrome cameras); ``noise`` (Gaussian noise of sigma 0.02 on both views). A backend spec is
``NAME[:KEY=VALUE,...]``, its options as ``--model-option`` takes them; the spec is its label.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
from _backends import backend_from_spec

from stereo2view.evaluation.datasets import dataset_available, iter_samples
from stereo2view.evaluation.metrics import disparity_metrics
from stereo2view.types import StereoPair

DATASETS = ("middlebury2006", "middlebury2003", "motorcycle", "middlebury2014q", "kitti2015")


def moved_down(img: np.ndarray, dy: float) -> np.ndarray:
    """``img`` with its content ``dy`` px lower (linear, borders replicated)."""
    h, w = img.shape[:2]
    m = np.float32([[1, 0, 0], [0, 1, dy]])
    return cv2.warpAffine(img, m, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def grey(img: np.ndarray) -> np.ndarray:
    """``img`` as a grey picture in three equal channels (a monochrome camera's, as ETH3D's)."""
    g = cv2.cvtColor(np.ascontiguousarray(img, np.float32), cv2.COLOR_RGB2GRAY)
    return np.repeat(g[..., None], 3, axis=2)


def noisy(img: np.ndarray, seed: int, sigma: float = 0.02) -> np.ndarray:
    """``img`` with Gaussian sensor noise of ``sigma`` (about 5 of 255 levels), the same draw
    every run."""
    noise = np.random.default_rng(seed).normal(0.0, sigma, img.shape).astype(np.float32)
    return np.clip(img + noise, 0.0, 1.0)


Change = Callable[[StereoPair], StereoPair]
VARIANTS: dict[str, Change] = {
    "plain": lambda p: p,
    "down0.5": lambda p: replace(p, right=moved_down(p.right, 0.5)),
    "down1": lambda p: replace(p, right=moved_down(p.right, 1.0)),
    "exposure": lambda p: replace(
        p, right=np.clip(0.7 * np.power(np.clip(p.right, 0, 1), 1.3), 0, 1).astype(np.float32)
    ),
    "grey": lambda p: replace(p, left=grey(p.left), right=grey(p.right)),
    "noise": lambda p: replace(p, left=noisy(p.left, 1), right=noisy(p.right, 2)),
}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--datasets", nargs="+", default=list(DATASETS))
    ap.add_argument("--backends", nargs="+", default=["sgbm", "sgbm:align_rows=true", "learned"])
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    ap.add_argument("--json", type=Path)
    a = ap.parse_args()
    backends = {spec: backend_from_spec(spec) for spec in a.backends}
    out: dict[str, dict] = {}
    for ds in a.datasets:
        if not dataset_available(ds):
            print(f"skipped (absent): {ds}", file=sys.stderr)
            continue
        key = "d1" if ds.startswith("kitti") else "bad2"
        variants = {v: VARIANTS[v] for v in a.variants}
        scores: dict[str, dict[str, list[float]]] = {v: {b: [] for b in backends} for v in variants}
        for s in iter_samples(ds):
            for variant, change in variants.items():
                pair = change(s.pair)
                for spec, backend in backends.items():
                    d = backend.estimate(pair, s.default_range)
                    scores[variant][spec].append(disparity_metrics(d.left, s.gt)[key])
        means = {v: {b: float(np.mean(x)) for b, x in r.items()} for v, r in scores.items()}
        out[ds] = {"metric": key, **means}
        row = "  ".join(f"{v}: " + " ".join(f"{out[ds][v][b]:.2f}" for b in backends) for v in variants)
        print(f"{ds:16s} {row}", file=sys.stderr)
    text = json.dumps({"backends": list(backends), "datasets": out}, indent=1)
    if a.json:
        a.json.write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())

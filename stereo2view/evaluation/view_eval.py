"""View-synthesis evaluation on multi-view sets (Middlebury 2006: 7 views).

Convention: position ``p`` = 0 is the left source view, 1 the right one; a left pixel at ``x``
appears at ``x - p * d`` in view ``p``. On Middlebury 2006 the sources are view1 (p = 0) and
view5 (p = 1), so view0..view6 sit at ``p = -0.25, 0, 0.25, 0.5, 0.75, 1, 1.25``: view2/3/4 are
interpolated, view0/view6 extrapolated.

Sources:

* ``gt``: the GT maps (disp1 / disp5) as a :class:`~stereo2view.types.Disparity`, unknown
  pixels filled from the background (:func:`~stereo2view.disparity.postprocess.fill_from_background`).
* ``dissolve``: the cross-dissolve baseline ``(1 - p) * L + p * R``, clipped to ``[0, 1]``.
* any registered backend name: its estimate over the dataset's default range.

Every disparity source goes through :func:`stereo2view.synthesis.views.synthesize_view`.
Scores (:mod:`.image_metrics`; SSIM on luminance) are given over the whole view (``psnr``,
``ssim``) and over ``both`` = the target pixels visible in both sources: the GT non-occluded
mask of the left view (GT left-right check) forward-warped to ``p`` along the GT, keeping target
pixels that only non-occluded left pixels cover. ``holes`` is the % of pixels the synthesizer
filled; ``both_px`` the % of pixels in ``both``.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from ..disparity.base import list_backends
from ..disparity.postprocess import fill_from_background
from ..errors import S2VError
from ..synthesis.views import synthesize_view
from ..synthesis.warp import forward_warp
from ..types import Disparity, View
from .datasets import EvalSample, get_dataset, iter_samples
from .disparity_eval import create_backends, mean_tree
from .image_metrics import psnr, ssim

log = logging.getLogger(__name__)

SPECIAL_SOURCES = ("gt", "dissolve")


def gt_disparity(sample: EvalSample) -> Disparity:
    """The sample's GT (left and right) as a dense :class:`Disparity` (backend ``"gt"``)."""
    if sample.gt_right is None:
        raise S2VError(f"{sample.dataset}/{sample.name} has no right-view GT for the gt source")
    maps = []
    for d in (sample.gt, sample.gt_right):
        valid = np.isfinite(d)
        maps.append((fill_from_background(d, valid), valid))
    (left, vl), (right, vr) = maps
    return Disparity(
        left,
        right,
        vl.astype(np.float32),
        vl,
        vr.astype(np.float32),
        vr,
        sample.default_range,
        backend="gt",
        version=sample.dataset,
    )


def visible_in_both(sample: EvalSample, position: float) -> np.ndarray:
    """Target pixels at ``position`` that both source views see (bool ``(H, W)``, module doc)."""
    if sample.nocc is None:
        raise S2VError(f"{sample.dataset}/{sample.name} has no non-occluded mask")
    d = fill_from_background(sample.gt, np.isfinite(sample.gt))
    m = np.repeat(sample.nocc.astype(np.float32)[:, :, None], 3, axis=2)  # (H, W, 3)
    warped = forward_warp(m, d, position)
    return ~warped.holes & (warped.image[:, :, 0] > 0.999)


def dissolve(sample: EvalSample, position: float) -> View:
    """Cross-dissolve baseline ``(1 - p) L + p R`` clipped to ``[0, 1]``; no holes."""
    img = (1.0 - position) * sample.pair.left + position * sample.pair.right
    return View(np.clip(img, 0.0, 1.0).astype(np.float32), np.zeros(sample.gt.shape, bool), position)


def score_view(view: View, target: np.ndarray, both: np.ndarray) -> dict[str, float]:
    """PSNR/SSIM of ``view`` against ``target`` over all pixels and over ``both``."""
    return {
        "psnr": psnr(view.image, target),
        "ssim": ssim(view.image, target),
        "psnr_both": psnr(view.image, target, both),
        "ssim_both": ssim(view.image, target, both),
        "holes": float(100.0 * view.holes.mean()),
        "both_px": float(100.0 * both.mean()),
    }


def evaluate_views(
    dataset: str = "middlebury2006",
    sources: Iterable[str] = ("gt", "sgbm", "dissolve"),
    positions: Iterable[float] | None = None,
    *,
    root: str | None = None,
    samples: tuple[str, ...] | None = None,
    backend_kwargs: Mapping[str, Mapping[str, Any]] | None = None,
) -> dict[str, Any]:
    """Synthesize the dataset's real intermediate/outer views from its two sources and score them.

    ``positions``: default every extra view the dataset has (Middlebury 2006: -0.25, 0.25, 0.5,
    0.75, 1.25). Returns ``{"config": ..., "samples": {sample: {source: {position: scores}}},
    "mean": {source: {position: scores}}}`` with positions as strings (``"0.5"``) and the scores
    of :func:`score_view`.
    """
    sources = list(sources)
    spec = get_dataset(dataset)
    if not any(f.views for f in spec.samples):
        raise S2VError(f"dataset {dataset} has no extra views to synthesize; use middlebury2006")
    unknown = [s for s in sources if s not in SPECIAL_SOURCES and s not in list_backends()]
    if unknown:
        choices = ", ".join([*SPECIAL_SOURCES, *list_backends()])
        raise S2VError(f"unknown view source {unknown[0]!r}; choose from: {choices}")
    backends = create_backends([s for s in sources if s not in SPECIAL_SOURCES], backend_kwargs)
    wanted = None if positions is None else [float(p) for p in positions]
    per_sample: dict[str, Any] = {}
    for sample in iter_samples(dataset, root, samples):
        pos_list = [p for p in sorted(sample.views) if p not in (0.0, 1.0)] if wanted is None else wanted
        missing = [p for p in pos_list if p not in sample.views]
        if missing:
            raise S2VError(f"{dataset}/{sample.name} has no real view at position {missing[0]:g}")
        both = {p: visible_in_both(sample, p) for p in pos_list}
        rec: dict[str, Any] = {}
        for src in sources:
            if src == "dissolve":
                disp = None
            elif src == "gt":
                disp = gt_disparity(sample)
            else:
                disp = backends[src].estimate(sample.pair, sample.default_range)
            rec[src] = {}
            for p in pos_list:
                view = dissolve(sample, p) if disp is None else synthesize_view(sample.pair, disp, p)
                rec[src][f"{p:g}"] = score_view(view, sample.views[p], both[p])
            log.info(
                "%s/%s %s: PSNR %s dB",
                dataset,
                sample.name,
                src,
                " ".join(f"{k}:{v['psnr']:.2f}" for k, v in rec[src].items()),
            )
        per_sample[sample.name] = rec
    mean = {src: mean_tree([r[src] for r in per_sample.values()]) for src in sources}
    return {
        "config": {
            "dataset": dataset,
            "sources": sources,
            "versions": {n: getattr(b, "version", "") for n, b in backends.items()},
        },
        "samples": per_sample,
        "mean": mean,
    }

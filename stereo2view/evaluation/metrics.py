"""Disparity error metrics (pure numpy).

Convention: ``pred`` and ``gt`` are ``(H, W)`` disparities in px at the same resolution and with
the same sign (``d = x_L - x_R``); ``gt`` has NaN where unknown. The error is ``pred - gt``.

Keys of a metrics dict (percentages are in ``[0, 100]``):

* ``epe``: mean ``|err|`` (px).
* ``bad1``/``bad2``/``bad3``: % of pixels with ``|err| > 1 / 2 / 3`` px.
* ``d1``: KITTI D1, % of pixels with ``|err| > 3`` px **and** ``|err| > 0.05 * |gt|``.
* ``density``: % of the region's GT pixels that the prediction covers (100 for dense maps).
* ``npx``: number of pixels scored.

The region is the GT pixels (optionally AND a mask such as non-occluded); a semi-dense prediction
is scored on its valid pixels inside the region only, and ``density`` says how many those are.
Empty sets give NaN errors.
"""

from __future__ import annotations

import numpy as np

BAD_THRESHOLDS = (1.0, 2.0, 3.0)
METRIC_KEYS = ("epe", "bad1", "bad2", "bad3", "d1", "density", "npx")


def disparity_metrics(
    pred: np.ndarray,
    gt: np.ndarray,
    mask: np.ndarray | None = None,
    valid: np.ndarray | None = None,
) -> dict[str, float]:
    """Error metrics of ``pred`` against ``gt`` (see the module docstring).

    ``mask``: bool region to score in addition to "GT known" (e.g. non-occluded pixels).
    ``valid``: bool pixels the prediction claims (semi-dense); non-finite predictions are never
    covered. All arrays ``(H, W)``.
    """
    if pred.shape != gt.shape or pred.ndim != 2:
        raise ValueError(f"prediction {pred.shape} and GT {gt.shape} must be equal (H, W) shapes")
    region = np.isfinite(gt)
    for name, m in (("mask", mask), ("valid", valid)):
        if m is not None and (m.shape != gt.shape or m.dtype != np.bool_):
            raise ValueError(f"{name} must be a bool array of shape {gt.shape}")
    if mask is not None:
        region &= mask
    scored = region & np.isfinite(pred)
    if valid is not None:
        scored &= valid
    n_region = int(region.sum())
    n = int(scored.sum())
    out: dict[str, float] = {"density": 100.0 * n / n_region if n_region else float("nan"), "npx": float(n)}
    if n == 0:
        out.update({k: float("nan") for k in ("epe", "bad1", "bad2", "bad3", "d1")})
        return {k: out[k] for k in METRIC_KEYS}
    g = gt[scored].astype(np.float64)
    err = np.abs(pred[scored].astype(np.float64) - g)  # (n,)
    out["epe"] = float(err.mean())
    for t in BAD_THRESHOLDS:
        out[f"bad{t:g}"] = float(100.0 * (err > t).mean())
    out["d1"] = float(100.0 * ((err > 3.0) & (err > 0.05 * np.abs(g))).mean())
    return {k: out[k] for k in METRIC_KEYS}


def region_metrics(
    pred: np.ndarray, gt: np.ndarray, nocc: np.ndarray | None = None, valid: np.ndarray | None = None
) -> dict[str, dict[str, float]]:
    """Metrics over ``all`` GT pixels and, when ``nocc`` is given, over ``noc`` (non-occluded) ones."""
    out = {"all": disparity_metrics(pred, gt, valid=valid)}
    if nocc is not None:
        out["noc"] = disparity_metrics(pred, gt, mask=nocc, valid=valid)
    return out

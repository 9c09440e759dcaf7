"""Temporal stability: a flicker metric, static-pixel masks and a moving-layers test sequence.

Flicker of a disparity sequence ``d_0..d_{T-1}`` (``(H, W)`` float32, ``d = x_L - x_R`` px, left
view) is the mean over frames ``t >= 1`` of ``mean |d_t - d_{t-1}|`` over the pixels whose scene
point is static between ``t - 1`` and ``t``:

* with ground truth (:func:`static_mask_from_gt`): GT disparity unchanged and no GT change within
  ``margin`` px (pixels near moving edges are left out);
* on real footage (:func:`static_mask_from_images`): the left image barely changed (blurred grey
  change below ``threshold``, also dilated by ``margin``). This is the same cue the temporal filter
  uses, so on real clips it measures "static where the filter may act"; the GT mask does not.

The test sequence these metrics are run on is
:func:`stereo2view.synthetic.moving_layers_sequence`. With a camera pan of ``pan`` px/frame (the
picture moves left), "the same scene point" in frame ``t - 1`` is at ``x + pan``:
:func:`flicker` and :func:`static_mask_from_gt` take the same ``pan`` and compare frame ``t`` with
frame ``t - 1`` resampled there (:func:`shift_prev`, linear; pixels within ``margin`` of a GT change
are left out, so the resampling never mixes two surfaces in the score).
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from .metrics import disparity_metrics

__all__ = [
    "static_mask_from_gt",
    "static_mask_from_images",
    "flicker",
    "accuracy",
    "shift_prev",
]


def shift_prev(prev: np.ndarray, pan: float) -> np.ndarray:
    """Frame ``t - 1`` (``(H, W)`` or ``(H, W, C)``) resampled at the pixels of frame ``t`` for a
    pan of ``pan`` px/frame to the left: ``out(x) = prev(x + pan)`` (linear; beyond the right
    border NaN, so those pixels never count as static)."""
    if pan == 0:
        return prev
    h, w = prev.shape[:2]
    mx = np.broadcast_to(np.arange(w, dtype=np.float32)[None, :] + np.float32(pan), (h, w))
    my = np.broadcast_to(np.arange(h, dtype=np.float32)[:, None], (h, w))
    out = cv2.remap(
        np.ascontiguousarray(prev, np.float32),
        np.ascontiguousarray(mx),
        np.ascontiguousarray(my),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,  # NaN borders would leak through the zero-weight taps
    )
    out[:, mx[0] > w - 1] = np.nan
    return out


def static_mask_from_gt(
    gt_prev: np.ndarray, gt_cur: np.ndarray, margin: int = 3, tol: float = 1e-3, pan: float = 0.0
) -> np.ndarray:
    """``(H, W)`` bool: GT disparity unchanged (``tol`` px) and no change within ``margin`` px;
    with ``pan``, frame ``t - 1`` is first resampled at the scene point (:func:`shift_prev`)."""
    changed = ~(np.abs(gt_cur - shift_prev(gt_prev, pan)) <= tol)  # NaN/inf GT counts as changed
    if margin > 0:
        k = np.ones((2 * margin + 1, 2 * margin + 1), np.uint8)
        changed = cv2.dilate(changed.astype(np.uint8), k) > 0
    return ~changed


def static_mask_from_images(
    prev: np.ndarray, cur: np.ndarray, threshold: float = 0.02, blur: float = 1.5, margin: int = 3
) -> np.ndarray:
    """``(H, W)`` bool: the blurred grey left image changed by less than ``threshold`` here and
    within ``margin`` px (``(H, W, 3)`` float32 inputs in ``[0, 1]``)."""
    g0 = cv2.GaussianBlur(prev.mean(axis=2, dtype=np.float32), (0, 0), blur)
    g1 = cv2.GaussianBlur(cur.mean(axis=2, dtype=np.float32), (0, 0), blur)
    changed = np.abs(g1 - g0) >= threshold
    if margin > 0:
        k = np.ones((2 * margin + 1, 2 * margin + 1), np.uint8)
        changed = cv2.dilate(changed.astype(np.uint8), k) > 0
    return ~changed


def flicker(seq: Sequence[np.ndarray], static: Sequence[np.ndarray], pan: float = 0.0) -> dict[str, float]:
    """Flicker of ``seq`` (``(H, W)`` or ``(H, W, C)`` per frame) at ``static[t]`` (mask of frame
    ``t`` vs ``t - 1``; ``static[0]`` is ignored): ``flicker`` mean |change| (px for disparity),
    ``flicker_p95`` its 95th percentile, ``static_pct`` the share of pixels scored. ``pan``: frame
    ``t - 1`` is compared at the same scene point (:func:`shift_prev`)."""
    if len(seq) != len(static) or len(seq) < 2:
        raise ValueError("flicker needs >= 2 frames and one mask per frame")
    diffs, frac = [], []
    for t in range(1, len(seq)):
        m = static[t]
        d = np.abs(seq[t].astype(np.float32) - shift_prev(seq[t - 1].astype(np.float32), pan))
        if d.ndim == 3:
            d = d.mean(axis=2)
        diffs.append(d[m])
        frac.append(m.mean())
    alld = np.concatenate(diffs)
    return {
        "flicker": float(alld.mean()) if alld.size else float("nan"),
        "flicker_p95": float(np.percentile(alld, 95)) if alld.size else float("nan"),
        "static_pct": 100.0 * float(np.mean(frac)),
    }


def accuracy(preds: Sequence[np.ndarray], gts: Sequence[np.ndarray]) -> dict[str, float]:
    """Mean over frames of EPE (px) and bad-2 (%) of ``preds`` against ``gts`` (all pixels with GT)."""
    rows = [disparity_metrics(p, g) for p, g in zip(preds, gts, strict=True)]
    return {
        "epe": float(np.mean([r["epe"] for r in rows])),
        "bad2": float(np.mean([r["bad2"] for r in rows])),
    }

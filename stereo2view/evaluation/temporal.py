"""Temporal stability: a flicker metric, static-pixel masks and a moving-layers test sequence.

Flicker of a disparity sequence ``d_0..d_{T-1}`` (``(H, W)`` float32, ``d = x_L - x_R`` px, left
view) is the mean over frames ``t >= 1`` of ``mean |d_t - d_{t-1}|`` over the pixels whose scene
point is static between ``t - 1`` and ``t``:

* with ground truth (:func:`static_mask_from_gt`): GT disparity unchanged and no GT change within
  ``margin`` px (pixels near moving edges are left out);
* on real footage (:func:`static_mask_from_images`): the left image barely changed (blurred grey
  change below ``threshold``, also dilated by ``margin``). This is the same cue the temporal filter
  uses, so on real clips it measures "static where the filter may act"; the GT mask does not.

:func:`moving_layers_sequence` renders a static camera looking at a signed, slanted background
(``d`` varies with the row, negative at the top = behind the screen) with fronto-parallel textured
layers, some moving horizontally by integer px per frame, one weakly textured, plus independent
Gaussian sensor noise per frame and eye, so that estimators really flicker on static content.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from .metrics import disparity_metrics

__all__ = [
    "LayerSpec",
    "MovingLayers",
    "moving_layers_sequence",
    "static_mask_from_gt",
    "static_mask_from_images",
    "flicker",
    "accuracy",
]


@dataclass(frozen=True)
class LayerSpec:
    """A fronto-parallel textured rectangle: left-view box ``(x, y, w, h)`` at frame 0, disparity
    ``d`` px, horizontal velocity ``vx`` px/frame, texture ``contrast`` (0.03 = nearly flat)."""

    x: int
    y: int
    w: int
    h: int
    d: float
    vx: int = 0
    contrast: float = 1.0


DEFAULT_LAYERS = (
    LayerSpec(14, 34, 40, 34, 6.0, vx=0),  # static object
    LayerSpec(60, 12, 30, 26, 10.0, vx=2),  # moving right
    LayerSpec(110, 50, 34, 30, 14.0, vx=-1),  # moving left, nearest
    LayerSpec(96, 8, 44, 22, 3.0, vx=0, contrast=0.06),  # static, weakly textured
)


@dataclass(frozen=True)
class MovingLayers:
    """A generated sequence: per frame ``left``/``right`` ``(H, W, 3)`` float32 in ``[0, 1]``
    (noisy), ``clean_left`` (noise-free) and ``gt`` ``(H, W)`` float32 exact left disparity."""

    left: list[np.ndarray]
    right: list[np.ndarray]
    clean_left: list[np.ndarray]
    gt: list[np.ndarray]
    range: tuple[float, float]


def _texture(rng: np.random.Generator, h: int, w: int, contrast: float) -> np.ndarray:
    """Multi-scale blurred noise ``(h, w, 3)`` around a random base colour."""
    t = np.zeros((h, w, 3), np.float32)
    for sigma, amp in ((0.8, 0.35), (2.5, 0.35), (7.0, 0.3)):
        n = rng.standard_normal((h, w, 3)).astype(np.float32)
        n = cv2.GaussianBlur(n, (0, 0), sigma)  # type: ignore[assignment]
        t += amp * n / (n.std() + 1e-6)
    base = rng.uniform(0.3, 0.7, 3).astype(np.float32)
    return np.clip(base + 0.12 * contrast * t, 0, 1)


def moving_layers_sequence(
    frames: int = 24,
    width: int = 160,
    height: int = 96,
    background: tuple[float, float] = (-8.0, 2.0),
    layers: Sequence[LayerSpec] = DEFAULT_LAYERS,
    noise: float = 0.015,
    seed: int = 0,
) -> MovingLayers:
    """Render the sequence (module docstring). ``background``: disparity at the top and bottom
    rows (linear in the row). ``noise``: std of the per-frame Gaussian sensor noise."""
    rng = np.random.default_rng(seed)
    pad = int(np.ceil(max(abs(background[0]), abs(background[1]), *(abs(ly.d) for ly in layers)))) + 2
    bg_tex = _texture(rng, height, width + 2 * pad, 1.0)
    d_bg = np.linspace(background[0], background[1], height, dtype=np.float32)  # (H,)
    tex = [_texture(rng, ly.h, ly.w, ly.contrast) for ly in layers]
    order = np.argsort([ly.d for ly in layers])  # far to near: nearer layers painted last
    xs = np.arange(width, dtype=np.float32)
    out = MovingLayers(
        [],
        [],
        [],
        [],
        (min(background[0], *(ly.d for ly in layers)), max(background[1], *(ly.d for ly in layers))),
    )
    for t in range(frames):
        views = []
        for eye in ("left", "right"):
            # view pixel x shows the surface point at left-view x_L = x + d (right eye) or x (left)
            mx = np.broadcast_to(
                xs[None, :] + pad + (d_bg[:, None] if eye == "right" else 0), (height, width)
            )
            my = np.broadcast_to(np.arange(height, dtype=np.float32)[:, None], (height, width))
            img = cv2.remap(
                bg_tex,
                np.ascontiguousarray(mx, np.float32),
                np.ascontiguousarray(my, np.float32),
                cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_REFLECT,
            )
            gt = np.repeat(d_bg[:, None], width, axis=1)
            for k in order:
                ly = layers[k]
                x0 = ly.x + ly.vx * t
                u = xs + (ly.d if eye == "right" else 0.0) - x0  # layer-texture column, float
                cols = (u >= 0) & (u <= ly.w - 1)
                if not cols.any():
                    continue
                ys = slice(max(ly.y, 0), min(ly.y + ly.h, height))
                ty = np.arange(ys.start - ly.y, ys.stop - ly.y, dtype=np.float32)
                um = np.broadcast_to(np.clip(u, 0, ly.w - 1)[None, :], (len(ty), width))
                vm = np.broadcast_to(ty[:, None], (len(ty), width))
                patch = cv2.remap(
                    tex[k],
                    np.ascontiguousarray(um, np.float32),
                    np.ascontiguousarray(vm, np.float32),
                    cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_REPLICATE,
                )
                sub = img[ys]
                sub[:, cols] = patch[:, cols]
                if eye == "left":
                    gt[ys, cols] = ly.d
            views.append((img, gt))
        (clean_l, gt), (clean_r, _) = views
        out.clean_left.append(clean_l)
        out.gt.append(gt.astype(np.float32))
        out.left.append(np.clip(clean_l + noise * rng.standard_normal(clean_l.shape, np.float32), 0, 1))
        out.right.append(np.clip(clean_r + noise * rng.standard_normal(clean_r.shape, np.float32), 0, 1))
    return out


def static_mask_from_gt(
    gt_prev: np.ndarray, gt_cur: np.ndarray, margin: int = 3, tol: float = 1e-3
) -> np.ndarray:
    """``(H, W)`` bool: GT disparity unchanged (``tol`` px) and no change within ``margin`` px."""
    changed = ~(np.abs(gt_cur - gt_prev) <= tol)  # NaN/inf GT counts as changed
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


def flicker(seq: Sequence[np.ndarray], static: Sequence[np.ndarray]) -> dict[str, float]:
    """Flicker of ``seq`` (``(H, W)`` or ``(H, W, C)`` per frame) at ``static[t]`` (mask of frame
    ``t`` vs ``t - 1``; ``static[0]`` is ignored): ``flicker`` mean |change| (px for disparity),
    ``flicker_p95`` its 95th percentile, ``static_pct`` the share of pixels scored."""
    if len(seq) != len(static) or len(seq) < 2:
        raise ValueError("flicker needs >= 2 frames and one mask per frame")
    diffs, frac = [], []
    for t in range(1, len(seq)):
        m = static[t]
        d = np.abs(seq[t].astype(np.float32) - seq[t - 1].astype(np.float32))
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

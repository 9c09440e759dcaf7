"""Procedural layered stereo scenes with exact signed ground truth.

A scene is a background surface plus foreground layers (polygons, ellipses, noise blobs, thin
poles and wires), each textured and carrying a smooth disparity field (a slanted plane plus a
low-frequency bump). Layers live in left-view coordinates; the right view samples each layer at
``x_L = x_R + d(x_L)`` (solved by fixed-point iteration) so both views and both ground-truth maps
are exact, with occlusion resolved per pixel by a z-buffer on ``d`` (larger = nearer).

Convention: ``disp_left(x_L) = x_L - x_R``, ``disp_right(x_R) = x_L - x_R`` (same sign), in px.
``occ_left`` is True where the left pixel is not visible in the right view (occluded or out of
frame); ``occ_right`` likewise.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .textures import TexturePool, procedural


@dataclass(frozen=True)
class Scene:
    """A rendered stereo scene; images ``(H, W, 3)`` float32 in [0, 1], maps ``(H, W)``."""

    left: np.ndarray
    right: np.ndarray
    disp_left: np.ndarray
    disp_right: np.ndarray
    occ_left: np.ndarray
    occ_right: np.ndarray


@dataclass(frozen=True)
class SceneConfig:
    height: int = 192
    width: int = 384
    min_layers: int = 2
    max_layers: int = 14
    photo_prob: float = 0.7  # chance a layer takes a photo crop instead of a procedural texture
    plain_bg_prob: float = 0.2  # chance the background is procedural (often flat) whatever photo_prob
    max_slant: float = 0.25  # |dd/dx| bound (keeps the right-view mapping invertible)


_REMAP = dict(interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)


def _shape_mask(rng: np.random.Generator, h: int, w: int, x0: int) -> np.ndarray:
    """A float32 mask ``(h, w)`` in {0, 1} of one foreground object, placed near the view."""
    m = np.zeros((h, w), np.uint8)
    kind = rng.choice(["poly", "ellipse", "blob", "thin", "rect"], p=[0.3, 0.2, 0.2, 0.18, 0.12])
    vw = w - 2 * x0  # view width inside the canvas
    cx = x0 + rng.uniform(-0.1, 1.1) * vw
    cy = rng.uniform(-0.1, 1.1) * h
    size = np.exp(rng.uniform(np.log(0.04), np.log(0.6))) * min(h, vw)
    if kind == "poly":
        n = rng.integers(3, 9)
        ang = np.sort(rng.uniform(0, 2 * np.pi, n))
        rad = size * rng.uniform(0.4, 1.0, n)
        pts = np.stack([cx + rad * np.cos(ang), cy + rad * np.sin(ang)], 1).astype(np.int32)
        cv2.fillPoly(m, [pts], 1)
    elif kind == "ellipse":
        axes = (max(1, int(size * rng.uniform(0.3, 1))), max(1, int(size * rng.uniform(0.3, 1))))
        cv2.ellipse(m, (int(cx), int(cy)), axes, rng.uniform(0, 180), 0, 360, 1, -1)
    elif kind == "blob":
        cell = max(4.0, size / 2)
        gh, gw = int(h / cell) + 2, int(w / cell) + 2
        g = cv2.resize(rng.random((gh, gw)).astype(np.float32), (w, h), interpolation=cv2.INTER_CUBIC)
        xx = np.arange(w, dtype=np.float32)[None, :]
        yy = np.arange(h, dtype=np.float32)[:, None]
        fall = np.exp(-(((xx - cx) ** 2 + (yy - cy) ** 2) / (2 * (1.5 * size) ** 2)))
        m = ((g * fall) > rng.uniform(0.25, 0.5)).astype(np.uint8)
    elif kind == "thin":
        for _ in range(rng.integers(1, 5)):
            ang = rng.uniform(0, np.pi) if rng.random() < 0.5 else np.pi / 2 + rng.normal(0, 0.15)  # type: ignore[assignment]
            length = rng.uniform(0.3, 1.5) * max(h, vw)
            dx, dy = np.cos(ang) * length / 2, np.sin(ang) * length / 2
            px, py = cx + rng.normal(0, size), cy + rng.normal(0, size)
            cv2.line(
                m, (int(px - dx), int(py - dy)), (int(px + dx), int(py + dy)), 1, int(rng.integers(1, 6))
            )
    else:
        w2, h2 = size * rng.uniform(0.3, 1.2), size * rng.uniform(0.3, 1.2)
        cv2.rectangle(m, (int(cx - w2), int(cy - h2)), (int(cx + w2), int(cy + h2)), 1, -1)
    return m.astype(np.float32)


def _disparity_field(
    rng: np.random.Generator,
    xx: np.ndarray,
    yy: np.ndarray,
    centre: tuple[float, float],
    extent: tuple[float, float],
    level: float,
    spread: float,
    max_slant: float,
) -> np.ndarray:
    """Smooth disparity field around ``level`` on canvas coordinates ``xx`` ``(1, w)``, ``yy`` ``(h, 1)``.

    A slanted plane through ``centre`` plus, sometimes, a low-frequency bump; ``extent`` is the
    view's (height, width) used to bound the slant so the right-view mapping stays invertible.
    """
    eh, ew = extent
    bx = rng.uniform(-1, 1) * min(max_slant, spread / max(ew, 1))
    by = rng.uniform(-1, 1) * min(max_slant, spread / max(eh, 1))
    d = level + bx * (xx - centre[1]) + by * (yy - centre[0])
    h, w = yy.shape[0], xx.shape[1]
    if rng.random() < 0.4:
        cell = rng.uniform(0.2, 0.6) * max(eh, ew)
        gh, gw = int(h / cell) + 2, int(w / cell) + 2
        bump = cv2.resize(
            rng.standard_normal((gh, gw)).astype(np.float32), (w, h), interpolation=cv2.INTER_CUBIC
        )
        amp = min(spread * 0.3, max_slant * cell * 0.3)  # bounded slope: mapping stays invertible
        d = d + amp * bump
    return np.broadcast_to(d, (h, w)).astype(np.float32)


def _texture(rng: np.random.Generator, pool: TexturePool | None, h: int, w: int, p: float) -> np.ndarray:
    if pool is not None and len(pool) and rng.random() < p:
        return pool.crop(rng, h, w)
    return procedural(rng, h, w)


def render_scene(
    rng: np.random.Generator,
    drange: tuple[float, float],
    pool: TexturePool | None,
    cfg: SceneConfig = SceneConfig(),
) -> Scene:
    """Render one scene whose disparities lie within ``drange = (lo, hi)`` px (signed)."""
    lo, hi = drange
    if lo >= hi:
        raise ValueError(f"empty disparity range {lo}..{hi}")
    h, w = cfg.height, cfg.width
    x0 = int(np.ceil(max(abs(lo), abs(hi)))) + 2  # canvas margin so the right view stays covered
    wc = w + 2 * x0
    n_fg = int(rng.integers(cfg.min_layers, cfg.max_layers + 1))
    # Layer depth levels: background at the far end, foreground spread towards the near end.
    span = hi - lo
    bg_level = lo + rng.uniform(0, 0.35) * span
    levels = np.sort(rng.uniform(bg_level, hi, n_fg))
    masks = [np.ones((h, wc), np.float32)] + [_shape_mask(rng, h, wc, x0) for _ in levels]
    spreads = [0.3 * span] + [0.25 * span] * n_fg
    all_levels = [bg_level, *levels]
    centre = (h / 2, x0 + w / 2)

    out = {
        view: (np.zeros((h, w, 3), np.float32), np.full((h, w), -np.inf, np.float32))
        for view in ("left", "right")
    }
    for i, mask in enumerate(masks):
        box = _bbox(mask, pad=2)
        if box is None:
            continue
        by0, by1, bx0, bx1 = box
        m_c = np.ascontiguousarray(mask[by0:by1, bx0:bx1])
        xx = np.arange(bx0, bx1, dtype=np.float32)[None, :]
        yy = np.arange(by0, by1, dtype=np.float32)[:, None]
        d_c = np.clip(
            _disparity_field(rng, xx, yy, centre, (h, w), all_levels[i], spreads[i], cfg.max_slant), lo, hi
        )
        plain_bg = i == 0 and rng.random() < cfg.plain_bg_prob  # a procedural (often flat) background
        tex = _texture(rng, None if plain_bg else pool, by1 - by0, bx1 - bx0, cfg.photo_prob)
        dmin_c, dmax_c = float(d_c.min()), float(d_c.max())
        for view in ("left", "right"):
            img, zbuf = out[view]
            # Window of view pixels the layer can reach (view x = canvas x - x0 - d for the right view).
            if view == "left":
                cx0, cx1 = bx0 - x0, bx1 - x0
            else:
                cx0, cx1 = int(np.floor(bx0 - x0 - dmax_c)) - 1, int(np.ceil(bx1 - x0 - dmin_c)) + 1
            cx0, cx1 = max(cx0, 0), min(cx1, w)
            if cx1 <= cx0:
                continue
            xs = np.arange(cx0, cx1, dtype=np.float32)[None, :].repeat(by1 - by0, 0) + np.float32(x0 - bx0)
            ys = np.arange(by1 - by0, dtype=np.float32)[:, None].repeat(cx1 - cx0, 1)
            mx = xs
            if view == "right":
                for _ in range(5):  # fixed point of x_L = x_R + d(x_L), in local layer coordinates
                    mx = xs + cv2.remap(d_c, mx, ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            d = cv2.remap(d_c, mx, ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            m = cv2.remap(m_c, mx, ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0) > 0.5
            zb = zbuf[by0:by1, cx0:cx1]
            win = m & (d > zb)
            if not win.any():
                continue
            col = cv2.remap(tex, mx, ys, **_REMAP)  # type: ignore[call-overload]
            img[by0:by1, cx0:cx1][win] = col[win]
            zb[win] = d[win]
    left, dl = out["left"]
    right, dr = out["right"]
    occ_l = _occlusion(dl, dr, sign=-1)
    occ_r = _occlusion(dr, dl, sign=+1)
    return Scene(left, right, dl, dr, occ_l, occ_r)


def _bbox(mask: np.ndarray, pad: int) -> tuple[int, int, int, int] | None:
    """``(y0, y1, x0, x1)`` of the mask's support, padded and clipped; None when empty."""
    rows = np.flatnonzero(mask.any(axis=1))
    if rows.size == 0:
        return None
    cols = np.flatnonzero(mask.any(axis=0))
    h, w = mask.shape
    return (
        int(max(rows[0] - pad, 0)),
        int(min(rows[-1] + 1 + pad, h)),
        int(max(cols[0] - pad, 0)),
        int(min(cols[-1] + 1 + pad, w)),
    )


def _occlusion(d_ref: np.ndarray, d_other: np.ndarray, sign: int, tol: float = 0.75) -> np.ndarray:
    """True where a pixel of the reference view has no consistent match in the other view.

    Left reference: the match is at ``x - d`` (``sign=-1``); right reference: at ``x + d``.
    """
    h, w = d_ref.shape
    xs = np.arange(w, dtype=np.float32)[None, :] + sign * d_ref
    inside = (xs >= 0) & (xs <= w - 1)
    x0 = np.clip(np.floor(xs).astype(np.int64), 0, w - 1)
    x1 = np.clip(x0 + 1, 0, w - 1)
    rows = np.arange(h)[:, None]
    ok = (np.abs(d_other[rows, x0] - d_ref) <= tol) | (np.abs(d_other[rows, x1] - d_ref) <= tol)
    return ~(inside & ok)


@dataclass(frozen=True)
class PhotometricConfig:
    max_blur: float = 1.2
    max_noise: float = 0.03
    jpeg_prob: float = 0.5
    vignette_prob: float = 0.3


def degrade_pair(
    rng: np.random.Generator,
    left: np.ndarray,
    right: np.ndarray,
    cfg: PhotometricConfig = PhotometricConfig(),
) -> tuple[np.ndarray, np.ndarray]:
    """Camera-like, partly asymmetric degradations: colour/gamma/gain, blur, noise, vignette, JPEG."""
    shared_gamma = rng.uniform(0.7, 1.4)
    shared_blur = rng.uniform(0, cfg.max_blur) if rng.random() < 0.6 else 0.0
    shared_noise = rng.uniform(0, cfg.max_noise)
    quality = int(rng.integers(30, 95)) if rng.random() < cfg.jpeg_prob else None
    outs = []
    for img in (left, right):
        x = np.clip(img, 0, 1) ** (shared_gamma * rng.uniform(0.9, 1.1))
        gain = rng.uniform(0.85, 1.15, 3).astype(np.float32) * rng.uniform(0.8, 1.2)
        x = x * gain + rng.uniform(-0.05, 0.05)
        sigma = shared_blur * rng.uniform(0.7, 1.3)
        if sigma > 0.2:
            x = cv2.GaussianBlur(x, (0, 0), sigma)
        if rng.random() < cfg.vignette_prob:
            h, w = x.shape[:2]
            yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
            r2 = ((xx - w / 2) / (w / 2)) ** 2 + ((yy - h / 2) / (h / 2)) ** 2
            x = x * (1 - rng.uniform(0, 0.35) * r2 / 2)[..., None]
        x = x + rng.normal(0, shared_noise * rng.uniform(0.7, 1.3), x.shape).astype(np.float32)
        x = np.clip(x, 0, 1).astype(np.float32)
        if quality is not None:
            q = int(np.clip(quality + rng.integers(-10, 11), 20, 98))
            ok, buf = cv2.imencode(".jpg", (x * 255 + 0.5).astype(np.uint8), [cv2.IMWRITE_JPEG_QUALITY, q])
            x = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED).astype(np.float32) / 255.0  # type: ignore[union-attr]
        outs.append(x)
    return outs[0], outs[1]


def sample_search_range(rng: np.random.Generator, width: int, limit: float = 192.0) -> tuple[int, int]:
    """A random signed search range ``(dmin, dmax)`` for one training batch (both signs appear)."""
    max_abs = min(limit, 0.45 * width)
    span = float(np.exp(rng.uniform(np.log(16), np.log(2 * max_abs))))
    lo = rng.uniform(-max_abs, max_abs - span)
    return int(np.floor(lo)), int(np.ceil(lo + span))


def sample_scene_range(rng: np.random.Generator, search: tuple[int, int]) -> tuple[float, float]:
    """A scene's disparity span inside the batch's search range (often narrower than it)."""
    lo, hi = search
    frac = rng.uniform(0.3, 1.0)
    span = (hi - lo) * frac
    a = lo + rng.uniform(0, (hi - lo) - span)
    return a, a + span


def sample_movie_ranges(
    rng: np.random.Generator, width: int, n: int, limit: float = 192.0
) -> tuple[tuple[int, int], list[tuple[float, float]]]:
    """A batch's search range and ``n`` scene ranges distributed like real footage.

    Real stereo spans a few % to ~25 % of the width (3D movies: a few %, converged, both signs;
    parallel rigs: ``d >= 0`` with the far end near 0), not the whole search range. So the scene
    span is drawn first (log-uniform 2-30 % of the width), placed converged or parallel, and the
    search range is that span plus random margins, sometimes a wide symmetric range (the model
    must give the same answer whatever the range). Each scene takes 60-100 % of the span.
    """
    max_abs = min(limit, 0.45 * width)
    span = max(6.0, float(np.exp(rng.uniform(np.log(0.02), np.log(0.30)))) * width)
    span = min(span, 1.6 * max_abs)
    if rng.random() < 0.35:  # parallel cameras: far end a little above 0
        lo = rng.uniform(0.0, 0.08) * width
    else:  # converged: the screen plane somewhere inside the span
        lo = -span * rng.uniform(0.1, 0.9) + rng.normal(0, 0.02) * width
    lo = float(np.clip(lo, -max_abs, max_abs - span))
    hi = lo + span
    if rng.random() < 0.2:
        wide = rng.uniform(max(abs(lo), abs(hi)) + 4, max(max_abs, max(abs(lo), abs(hi)) + 5))
        search = (-wide, wide)
    else:
        search = (lo - rng.uniform(2, 0.3 * span + 8), hi + rng.uniform(2, 0.3 * span + 8))
    search_i = (int(np.floor(max(search[0], -max_abs - 8))), int(np.ceil(min(search[1], max_abs + 8))))
    scenes = []
    for _ in range(n):
        s = span * rng.uniform(0.6, 1.0)
        a = lo + rng.uniform(0, span - s)
        scenes.append((a, a + s))
    return search_i, scenes

"""Texture sources for synthetic stereo scenes: photo crops and procedural patterns.

Photos come from a folder of natural images (``../shared/data/textures`` when present, see
``find_texture_root``) and from the images scikit-image ships. Every texture is an ``(H, W, 3)``
float32 RGB array in ``[0, 1]``.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import cv2
import numpy as np

log = logging.getLogger(__name__)

_IMAGE_EXT = {".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff"}
_SKIMAGE_NAMES = (
    "astronaut",
    "camera",
    "coffee",
    "chelsea",
    "rocket",
    "coins",
    "brick",
    "grass",
    "gravel",
    "moon",
    "page",
    "text",
    "hubble_deep_field",
    "immunohistochemistry",
    "retina",
    "cell",
    "colorwheel",
    "logo",
    "motorcycle_left",
)


def find_texture_root() -> Path | None:
    """``$STEREO2VIEW_TEXTURES`` or ``../shared/data/textures`` beside the repository, if present."""
    env = os.environ.get("STEREO2VIEW_TEXTURES")
    if env:
        return Path(env)
    here = Path(__file__).resolve()
    for parent in here.parents:
        cand = parent.parent / "shared" / "data" / "textures"
        if cand.is_dir():
            return cand
    return None


def _to_rgb_float(img: np.ndarray) -> np.ndarray:
    if img.ndim == 2:
        img = np.stack([img] * 3, axis=-1)
    img = img[..., :3]
    if img.dtype == np.uint8:
        return img.astype(np.float32) / 255.0
    if img.dtype == np.uint16:
        return img.astype(np.float32) / 65535.0
    img = img.astype(np.float32)
    return np.clip(img / max(float(img.max()), 1e-6), 0, 1) if img.max() > 1 else img


# The original files of ../shared/data/textures (MANIFEST.md, before its PROVENANCE.csv rows), all
# permissive: scikit-learn's CC BY 2.0 photos, scikit-image's public-domain/CC0 images, Kodak.
_ORIGINAL_PERMISSIVE = ("china.jpg", "flower.jpg", "skimage_", "kodim")
# Licence words of PROVENANCE.csv rows that carry no research-only or share-alike condition.
_PERMISSIVE_WORDS = (
    "kodak lossless",
    "public domain",
    "public-domain",
    "cc0",
    "cc-by-4.0",
    "cc-by-3.0",
    "cc by 2.0",
    "cc by 3.0",
    "attribution 2.0",
    "unsplash",
    "pexels",
    "bsd",
    "apache-2.0",
    "poly haven",
)


def is_permissive(licence: str) -> bool:
    """True for a PROVENANCE.csv licence free of research-only, GPL or share-alike terms."""
    text = licence.lower()
    if any(bad in text for bad in ("research", "non-commercial", "gpl", "-sa", "by-sa", "no sale")):
        return False
    return any(word in text for word in _PERMISSIVE_WORDS)


def permissive_texture_files(data_dir: Path) -> list[Path]:
    """Image files under ``data_dir`` (``../shared/data``) that are free to train shipped weights on:
    every file of ``textures_permissive/`` and the permissive rows of ``textures/`` (its original
    files and the PROVENANCE.csv rows whose licence passes :func:`is_permissive`)."""
    import csv

    files: list[Path] = []
    tex = data_dir / "textures"
    if tex.is_dir():
        files += [
            p
            for p in sorted(tex.iterdir())
            if p.suffix.lower() in _IMAGE_EXT and p.name.startswith(_ORIGINAL_PERMISSIVE)
        ]
        prov = tex / "PROVENANCE.csv"
        if prov.exists():
            with prov.open(newline="") as fh:
                files += [tex / r["file"] for r in csv.DictReader(fh) if is_permissive(r["license"])]
    perm = data_dir / "textures_permissive"
    if perm.is_dir():
        files += sorted(p for p in perm.rglob("*") if p.suffix.lower() in _IMAGE_EXT)
    return [p for p in files if p.exists()]


class TexturePool:
    """A cache of photos (uint8, long side at most ``max_side``) to crop textures from.

    ``files``: an explicit list of image files (e.g. :func:`permissive_texture_files`); otherwise
    every image under ``root``.
    """

    def __init__(
        self,
        root: Path | None = None,
        max_side: int = 640,
        use_skimage: bool = True,
        limit: int | None = None,
        files: list[Path] | None = None,
    ) -> None:
        self.images: list[np.ndarray] = []
        root = root if root is not None else find_texture_root()
        if files is not None or (root is not None and root.is_dir()):
            if files is None:
                files = sorted(p for p in root.rglob("*") if p.suffix.lower() in _IMAGE_EXT)  # type: ignore[union-attr]
            if limit is not None:
                files = files[:limit]
            for p in files:
                img = cv2.imread(str(p), cv2.IMREAD_COLOR)
                if img is None:
                    continue
                self.images.append(self._shrink(cv2.cvtColor(img, cv2.COLOR_BGR2RGB), max_side))
        if use_skimage:
            self.images.extend(self._skimage_images(max_side))
        log.info("texture pool: %d images (root %s)", len(self.images), root)

    @staticmethod
    def _shrink(img: np.ndarray, max_side: int) -> np.ndarray:
        s = max_side / max(img.shape[:2])
        if s < 1:
            img = cv2.resize(img, None, fx=s, fy=s, interpolation=cv2.INTER_AREA)
        return img

    @classmethod
    def _skimage_images(cls, max_side: int) -> list[np.ndarray]:
        try:
            from skimage import data
        except ImportError:
            return []
        out = []
        for name in _SKIMAGE_NAMES:
            try:
                img = getattr(data, name)()
            except Exception:  # an image whose optional download is missing
                continue
            img = (_to_rgb_float(np.asarray(img)) * 255).astype(np.uint8)
            out.append(cls._shrink(img, max_side))
        return out

    def __len__(self) -> int:
        return len(self.images)

    def crop(self, rng: np.random.Generator, h: int, w: int) -> np.ndarray:
        """A random crop of ``(h, w)``, randomly scaled, flipped and colour-jittered."""
        src = self.images[rng.integers(len(self.images))]
        scale = float(np.exp(rng.uniform(np.log(0.4), np.log(2.5))))
        sh, sw = src.shape[:2]
        # The region to take so that after scaling it covers (h, w).
        need_h, need_w = int(np.ceil(h / scale)), int(np.ceil(w / scale))
        if need_h > sh or need_w > sw:  # tile when the photo is too small at this scale
            reps = (int(np.ceil(need_h / sh)) + 1, int(np.ceil(need_w / sw)) + 1, 1)
            src = np.tile(np.concatenate([src, src[:, ::-1]], axis=1), reps)[: need_h * 2, : need_w * 2]
            sh, sw = src.shape[:2]
        y = rng.integers(0, sh - need_h + 1)
        x = rng.integers(0, sw - need_w + 1)
        tex = cv2.resize(src[y : y + need_h, x : x + need_w], (w, h), interpolation=cv2.INTER_LINEAR)
        if rng.random() < 0.5:
            tex = tex[:, ::-1]
        if rng.random() < 0.2:
            tex = tex[::-1]
        tex = tex.astype(np.float32) / 255.0
        return jitter_colour(rng, tex)


def jitter_colour(rng: np.random.Generator, tex: np.ndarray) -> np.ndarray:
    gains = rng.uniform(0.6, 1.4, size=3).astype(np.float32)
    out = tex * gains + rng.uniform(-0.15, 0.15)
    if rng.random() < 0.15:  # desaturate
        g = out.mean(axis=2, keepdims=True)
        out = g + (out - g) * rng.uniform(0, 0.5)
    return np.clip(out, 0, 1).astype(np.float32)


def _smooth_noise(rng: np.random.Generator, h: int, w: int, cell: float) -> np.ndarray:
    gh, gw = max(2, int(h / cell) + 2), max(2, int(w / cell) + 2)
    g = rng.random((gh, gw)).astype(np.float32)
    return cv2.resize(g, (w, h), interpolation=cv2.INTER_CUBIC)


def procedural(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """A procedural texture: noise, stripes, checkers, gradients, flat or a repeated tile."""
    kind = rng.choice(
        ["noise", "stripes", "checker", "gradient", "flat", "repeat", "dots"],
        p=[0.3, 0.15, 0.12, 0.12, 0.11, 0.12, 0.08],
    )
    c0 = rng.random(3).astype(np.float32)
    c1 = rng.random(3).astype(np.float32)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    if kind == "noise":
        t = np.zeros((h, w), np.float32)
        amp, total = 1.0, 0.0
        for cell in (64, 24, 8, 3, 1.2):
            if rng.random() < 0.8:
                t += amp * _smooth_noise(rng, h, w, cell)
                total += amp
            amp *= rng.uniform(0.4, 0.9)
        t = t / max(total, 1e-6)
    elif kind == "stripes":
        ang = rng.uniform(0, np.pi)
        period = rng.uniform(3, 40)
        t = 0.5 + 0.5 * np.sin((xx * np.cos(ang) + yy * np.sin(ang)) * 2 * np.pi / period)
        if rng.random() < 0.5:
            t = (t > 0.5).astype(np.float32)
    elif kind == "checker":
        s = rng.uniform(3, 32)
        t = ((np.floor(xx / s) + np.floor(yy / s)) % 2).astype(np.float32)
    elif kind == "gradient":
        ang = rng.uniform(0, 2 * np.pi)
        t = xx * np.cos(ang) + yy * np.sin(ang)
        t = (t - t.min()) / max(float(np.ptp(t)), 1e-6)
    elif kind == "flat":
        t = np.full((h, w), rng.random(), np.float32) + rng.normal(0, 0.01, (h, w)).astype(np.float32)
    elif kind == "dots":
        t = np.zeros((h, w), np.float32)
        n = int(h * w / rng.uniform(60, 400))
        ys, xs = rng.integers(0, h, n), rng.integers(0, w, n)
        t[ys, xs] = 1.0
        t = cv2.GaussianBlur(t, (0, 0), rng.uniform(0.7, 2.0))  # type: ignore[assignment]
        t = t / max(float(t.max()), 1e-6)
    else:  # repeat: a small random tile repeated, a hard case for matching
        th, tw = rng.integers(4, 24), rng.integers(4, 24)
        tile = rng.random((th, tw)).astype(np.float32)
        tile = cv2.GaussianBlur(tile, (0, 0), 0.8)  # type: ignore[assignment]
        t = np.tile(tile, (h // th + 1, w // tw + 1))[:h, :w]
    t = np.clip(t, 0, 1)[..., None]
    return (c0 * (1 - t) + c1 * t).astype(np.float32)

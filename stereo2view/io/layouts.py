"""Packed stereo layouts: split, pack, quilt and detect.

Convention: a *packed* frame holds both eyes in one image. ``SBS``/``TAB`` store each eye at full
resolution (the frame is twice as wide / tall as an eye); ``HSBS``/``HTAB`` squeeze each eye to
half width / height so the frame keeps the size of one eye. Unless ``swap_eyes`` is set, the left
eye comes first (left half, or top half).

Images are ``(H, W, C)`` arrays (normally float32 RGB, see :mod:`stereo2view.types`); these
functions work on any dtype and channel count and never copy more than needed.
"""

from __future__ import annotations

import logging
import math
import re
from collections.abc import Mapping, Sequence
from enum import Enum
from pathlib import Path

import cv2
import numpy as np

from stereo2view.errors import InputError

log = logging.getLogger(__name__)

__all__ = [
    "quilt_suffix",
    "Layout",
    "split_packed",
    "pack_pair",
    "quilt",
    "default_quilt_grid",
    "anaglyph",
    "ANAGLYPH_MATRICES",
    "detect_layout",
    "layout_from_tags",
    "layout_from_metadata",
    "layout_from_aspect",
]


class Layout(str, Enum):
    """How two eyes are packed in one frame."""

    SBS = "sbs"  # side by side, full width per eye
    HSBS = "hsbs"  # side by side, each eye squeezed to half width
    TAB = "tab"  # top and bottom, full height per eye
    HTAB = "htab"  # top and bottom, each eye squeezed to half height

    @property
    def horizontal(self) -> bool:
        """True for side-by-side layouts (the eyes are split along the width)."""
        return self in (Layout.SBS, Layout.HSBS)

    @property
    def half(self) -> bool:
        """True for the squeezed (half-resolution) layouts."""
        return self in (Layout.HSBS, Layout.HTAB)


def _as_layout(layout: Layout | str) -> Layout:
    try:
        return Layout(str(getattr(layout, "value", layout)).lower())
    except ValueError:
        names = ", ".join(m.value for m in Layout)
        raise InputError(f"unknown stereo layout {layout!r} (expected one of: {names})") from None


def split_packed(
    frame: np.ndarray, layout: Layout | str, swap_eyes: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Split a packed ``(H, W, C)`` frame into ``(left, right)`` views.

    Each view is returned at its *stored* resolution: for ``SBS``/``HSBS`` both are
    ``(H, W/2, C)``, for ``TAB``/``HTAB`` ``(H/2, W, C)``. Half layouts are **not** unsqueezed:
    the squeezed eyes are what the disparity estimator sees (disparity then is in stored pixels;
    un-squeezing is the caller's choice). The views are views into ``frame`` (no copy).

    ``swap_eyes``: the first half (left / top) holds the right eye (e.g. JPS, ``_RL`` files).

    Raises ``InputError`` if the split dimension is odd (the halves would differ in size).
    """
    layout = _as_layout(layout)
    if frame.ndim < 2:
        raise InputError(f"cannot split a frame of shape {frame.shape}")
    h, w = frame.shape[:2]
    if layout.horizontal:
        if w % 2:
            raise InputError(f"{layout.value} frame has odd width {w}: cannot split it into two equal halves")
        first, second = frame[:, : w // 2], frame[:, w // 2 :]
    else:
        if h % 2:
            raise InputError(
                f"{layout.value} frame has odd height {h}: cannot split it into two equal halves"
            )
        first, second = frame[: h // 2], frame[h // 2 :]
    return (second, first) if swap_eyes else (first, second)


def pack_pair(a: np.ndarray, b: np.ndarray, layout: Layout | str) -> np.ndarray:
    """Pack two same-size ``(H, W, C)`` views into one frame, ``a`` first (left / top).

    ``SBS`` -> ``(H, 2W, C)``, ``TAB`` -> ``(2H, W, C)``. ``HSBS``/``HTAB`` first resize each view
    to half width / height with ``cv2.INTER_AREA`` (rounded down; ``W`` resp. ``H`` should be even
    for an exact ``(H, W, C)`` result), so the frame keeps the size of one view.
    """
    layout = _as_layout(layout)
    if a.shape != b.shape:
        raise InputError(f"cannot pack views of different shapes {a.shape} and {b.shape}")
    h, w = a.shape[:2]
    if layout.half:
        size = (max(1, w // 2), h) if layout.horizontal else (w, max(1, h // 2))  # cv2 size is (W, H)
        a, b = (_resize(x, size) for x in (a, b))
    return np.concatenate([a, b], axis=1 if layout.horizontal else 0)


def _resize(img: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """``cv2.resize`` with INTER_AREA that keeps a trailing channel axis of length 1."""
    out = cv2.resize(img, size, interpolation=cv2.INTER_AREA)
    if img.ndim == 3 and out.ndim == 2:
        out = out[:, :, None]
    return out


#: Red-cyan anaglyph matrices: output RGB = M @ (L_r, L_g, L_b, R_r, R_g, R_b), applied to the
#: stored (gamma-encoded) values as ffmpeg's ``stereo3d`` does. ``dubois``: Eric Dubois'
#: least-squares red-cyan matrices (ffmpeg ``arcd``); ``color``: left red, right green+blue
#: (``arcc``); ``half``: left luma in red (``arch``); ``gray``: luma of both (``arcg``).
ANAGLYPH_MATRICES: dict[str, np.ndarray] = {
    "dubois": np.array(
        [
            [29891, 32800, 11559, -2849, -5763, -102],
            [-2627, -2479, -1033, 24804, 48080, -1209],
            [-997, -1350, -358, -4729, -7403, 80373],
        ],
        np.float32,
    )
    / np.float32(65536),
    "color": np.array([[1, 0, 0, 0, 0, 0], [0, 0, 0, 0, 1, 0], [0, 0, 0, 0, 0, 1]], np.float32),
    "half": np.array([[0.299, 0.587, 0.114, 0, 0, 0], [0, 0, 0, 0, 1, 0], [0, 0, 0, 0, 0, 1]], np.float32),
    "gray": np.array(
        [[0.299, 0.587, 0.114, 0, 0, 0], [0, 0, 0, 0.299, 0.587, 0.114], [0, 0, 0, 0.299, 0.587, 0.114]],
        np.float32,
    ),
}


def anaglyph(left: np.ndarray, right: np.ndarray, method: str = "dubois") -> np.ndarray:
    """Red-cyan anaglyph of two ``(H, W, 3)`` RGB views (left eye behind the red filter).

    Values in the stored scale (``[0, 1]`` floats or integers); the result has the input's dtype
    and is clipped to ``[0, 1]`` (floats) or the integer range. ``method``: a key of
    :data:`ANAGLYPH_MATRICES`.
    """
    if method not in ANAGLYPH_MATRICES:
        raise ValueError(f"unknown anaglyph method {method!r}; choose one of {', '.join(ANAGLYPH_MATRICES)}")
    if left.shape != right.shape or left.ndim != 3 or left.shape[2] != 3:
        raise ValueError(f"anaglyph needs two (H, W, 3) views of one shape, got {left.shape}, {right.shape}")
    m = ANAGLYPH_MATRICES[method]
    out = cv2.transform(np.ascontiguousarray(left, np.float32), m[:, :3])  # (H, W, 3)
    out += cv2.transform(np.ascontiguousarray(right, np.float32), m[:, 3:])  # type: ignore[arg-type]
    if np.issubdtype(left.dtype, np.integer):
        hi = np.iinfo(left.dtype).max
        return np.clip(np.rint(out), 0, hi).astype(left.dtype)
    return np.clip(out, 0.0, 1.0).astype(left.dtype, copy=False)


def default_quilt_grid(n: int) -> tuple[int, int]:
    """``(cols, rows)`` for ``n`` views: the Looking Glass grids 45 -> 5x9 (16"/32" gen-2
    portrait) and 48 -> 8x6 (Portrait), otherwise the most square grid with ``cols >= rows`` and
    ``cols * rows >= n``."""
    if n < 1:
        raise InputError(f"a quilt needs at least one view, got {n}")
    presets = {45: (5, 9), 48: (8, 6)}
    if n in presets:
        return presets[n]
    cols = math.ceil(math.sqrt(n))
    rows = math.ceil(n / cols)
    return cols, rows


def quilt(views: Sequence[np.ndarray], cols: int, rows: int) -> tuple[np.ndarray, str]:
    """Tile ``views`` (each ``(h, w, C)``, same shape) into a Looking Glass quilt.

    Convention: view 0 (the left-most camera) is the **bottom-left** tile; views go left to right,
    then rows upward, so the last view is top-right of the filled area. Unused tiles are zero.
    Returns ``(image (rows*h, cols*w, C), suffix)`` where ``suffix`` is the name tag Looking Glass
    software reads, ``_qs{cols}x{rows}a{aspect:.4g}`` with ``aspect = w / h`` of one view.
    """
    if not views:
        raise InputError("a quilt needs at least one view")
    if cols < 1 or rows < 1 or len(views) > cols * rows:
        raise InputError(f"{len(views)} views do not fit a {cols}x{rows} quilt")
    shape = views[0].shape
    if any(v.shape != shape for v in views):
        raise InputError("all quilt views must have the same shape")
    h, w = shape[:2]
    out = np.zeros((rows * h, cols * w, *shape[2:]), dtype=views[0].dtype)
    for i, v in enumerate(views):
        r, c = divmod(i, cols)
        y = (rows - 1 - r) * h  # row 0 is the bottom row
        out[y : y + h, c * w : (c + 1) * w] = v
    return out, quilt_suffix(cols, rows, w, h)


def quilt_suffix(cols: int, rows: int, view_width: int, view_height: int) -> str:
    """The name tag Looking Glass software reads: ``_qs{cols}x{rows}a{aspect:.4g}``, ``aspect``
    the width / height of one view as displayed."""
    return f"_qs{cols}x{rows}a{view_width / view_height:.4g}"


# ---------------------------------------------------------------------------------------------
# Detection

# Filename tags. A tag must be preceded by ``_ . -``/space (or start the name) and followed by one of
# those or the end. Layout tags name the packing; ``LR``/``RL`` name the eye order (and imply SBS alone).
_LAYOUT_TAGS: dict[str, Layout] = {
    "hsbs": Layout.HSBS,
    "half-sbs": Layout.HSBS,
    "halfsbs": Layout.HSBS,
    "sbs": Layout.SBS,
    "fsbs": Layout.SBS,
    "full-sbs": Layout.SBS,
    "htab": Layout.HTAB,
    "htb": Layout.HTAB,
    "hou": Layout.HTAB,
    "half-ou": Layout.HTAB,
    "half-tab": Layout.HTAB,
    "tab": Layout.TAB,
    "tb": Layout.TAB,
    "ou": Layout.TAB,
    "full-tab": Layout.TAB,
}
_ORDER_TAGS: dict[str, bool] = {"lr": False, "rl": True}
_TAG_RE = re.compile(
    r"(?<![^_.\- ])("
    + "|".join(sorted((re.escape(t) for t in (*_LAYOUT_TAGS, *_ORDER_TAGS)), key=len, reverse=True))
    + r")(?=[_.\- ]|$)",
    re.IGNORECASE,
)

# Stream-metadata stereo mode -> (layout, swap). Keys are normalised (lower case, ``-``/space -> ``_``).
# FFmpeg's Matroska demuxer exposes the ``stereo_mode`` tag by name (``left_right``, ``bottom_top``...);
# numbers are the Matroska StereoMode values; the remaining names are common spellings by other tools.
_STEREO_MODES: dict[str, tuple[Layout, bool]] = {
    "left_right": (Layout.SBS, False),
    "1": (Layout.SBS, False),
    "side_by_side": (Layout.SBS, False),
    "side_by_side_left": (Layout.SBS, False),
    "sbs": (Layout.SBS, False),
    "right_left": (Layout.SBS, True),
    "11": (Layout.SBS, True),
    "side_by_side_right": (Layout.SBS, True),
    "top_bottom": (Layout.TAB, False),
    "3": (Layout.TAB, False),
    "top_bottom_left": (Layout.TAB, False),
    "bottom_top": (Layout.TAB, True),
    "2": (Layout.TAB, True),
    "top_bottom_right": (Layout.TAB, True),
}
_MONO_MODES = {"mono", "0", "2d"}
# AVStereo3D types as found in frame side data (see ``video.py``): 1 side by side, 2 top-bottom.
_STEREO3D_TYPES = {"1": Layout.SBS, "side_by_side": Layout.SBS, "2": Layout.TAB, "top_bottom": Layout.TAB}


def layout_from_tags(path: str | Path) -> tuple[Layout, bool] | None:
    """``(layout, swap)`` from filename tags such as ``movie_HSBS.mkv`` or ``shot.RL.png``, or ``None``.

    Tags (case-insensitive): ``SBS``, ``HSBS`` (``Half-SBS``), ``TB``/``TAB``/``OU``,
    ``HTAB``/``HTB``/``HOU`` (``Half-OU``), ``LR`` (left first), ``RL`` (right first). A tag is
    preceded by ``_ . -`` or a space (or starts the name) and followed by one of those or the end.
    ``LR``/``RL`` alone mean ``SBS``; with a layout tag they only set the eye order
    (``clip_HSBS_RL`` -> ``(HSBS, True)``). The last tag of each kind wins.
    """
    p = Path(path)
    stem = p.name if p.is_dir() or not p.suffix else p.name[: -len(p.suffix)]
    layout: Layout | None = None
    swap: bool | None = None
    for tag in _TAG_RE.findall(stem):
        t = tag.lower()
        if t in _ORDER_TAGS:
            swap = _ORDER_TAGS[t]
        else:
            layout = _LAYOUT_TAGS[t]
    if layout is None and swap is None:
        return None
    return (layout or Layout.SBS), bool(swap)


def _norm(v: object) -> str:
    return re.sub(r"[\s\-]+", "_", str(v).strip().lower())


def layout_from_metadata(metadata: Mapping[str, object] | None) -> tuple[Layout, bool] | None:
    """``(layout, swap)`` from stream metadata, or ``None`` when it says nothing usable.

    Reads, case-insensitively, the ``stereo_mode`` tag (Matroska, as FFmpeg exposes it: names like
    ``left_right``/``right_left``/``top_bottom``/``bottom_top``, Matroska numbers ``1``/``11``/``3``/``2``,
    or spellings like ``side_by_side_left``), then ``stereo3d_type`` + ``stereo3d_inverted``
    (frame side data, as :class:`stereo2view.io.video.VideoReader` records it). A metadata layout is
    always full-resolution (``SBS``/``TAB``): containers do not say whether the eyes are squeezed.
    """
    if not metadata:
        return None
    md = {str(k).lower(): v for k, v in metadata.items()}
    mode = md.get("stereo_mode")
    if mode is not None:
        key = _norm(mode)
        if key in _STEREO_MODES:
            return _STEREO_MODES[key]
        if key not in _MONO_MODES:
            log.warning("unsupported stereo_mode %r in the stream metadata; ignoring it", mode)
    s3d = md.get("stereo3d_type")
    if s3d is not None and _norm(s3d) in _STEREO3D_TYPES:
        inverted = _norm(md.get("stereo3d_inverted", "0")) in ("1", "true", "yes")
        return _STEREO3D_TYPES[_norm(s3d)], inverted
    return None


def layout_from_aspect(width: int, height: int) -> Layout:
    """Guess a layout from the frame aspect ratio ``r = width / height`` (left eye first).

    Rule (a guess; name the layout when it matters):

    * ``r >= 3`` -> ``SBS`` (two widescreen eyes, e.g. 3840x1080, 2560x720);
    * ``1.9 <= r <= 2.1`` -> ``SBS`` (two square eyes, e.g. VR180/360 2048x1024, 5760x2880);
    * ``2.5 <= r < 3`` -> ``SBS`` (two 4:3 eyes, e.g. stereo cameras' 1280x480, 3840x1440 JPS);
    * ``2.1 < r < 2.5`` -> ``SBS`` when ``width > 1920`` (e.g. scope 3840x1600), else ``HSBS``
      (a cropped scope half-SBS rip, e.g. 1920x800);
    * ``r <= 1.1`` -> ``TAB`` (e.g. 1920x2160, VR360 3840x3840);
    * otherwise (a 16:9 or 4:3 frame) -> ``HSBS``, the common 3D-movie case. ``HTAB`` frames have
      the same shape and cannot be told apart: name them with a tag or ``layout=``.
    """
    if width <= 0 or height <= 0:
        raise InputError(f"invalid frame size {width}x{height}")
    r = width / height
    if r >= 2.5 or 1.9 <= r <= 2.1:
        return Layout.SBS
    if 2.1 < r < 2.5:
        return Layout.SBS if width > 1920 else Layout.HSBS
    if r <= 1.1:
        return Layout.TAB
    return Layout.HSBS


def detect_layout(
    path: str | Path, width: int, height: int, metadata: Mapping[str, object] | None = None
) -> tuple[Layout, bool]:
    """Detect the packed layout of a ``width x height`` frame; returns ``(layout, swap_eyes)``.

    Order: a filename tag (:func:`layout_from_tags`), then a ``.jps`` extension (``SBS``, right eye
    first), then stream metadata (:func:`layout_from_metadata`), then the aspect ratio
    (:func:`layout_from_aspect`, logged as a guess).
    """
    lay, swap, _ = detect_layout_source(path, width, height, metadata)
    return lay, swap


def detect_layout_source(
    path: str | Path, width: int, height: int, metadata: Mapping[str, object] | None = None
) -> tuple[Layout, bool, str]:
    """:func:`detect_layout` plus where the answer came from: ``"filename tag"``, ``"JPS
    extension"``, ``"stream metadata"`` or ``"aspect ratio"`` (a guess)."""
    p = Path(path)
    found = layout_from_tags(p)
    source = "filename tag"
    if found is None and p.suffix.lower() == ".jps":
        found, source = (Layout.SBS, True), "JPS extension"
    if found is None:
        found, source = layout_from_metadata(metadata), "stream metadata"
    if found is None:
        found, source = (layout_from_aspect(width, height), False), "aspect ratio"
        log.debug(  # the run's plan line says it once
            "%s: no layout tag or metadata; guessing %s from the %dx%d aspect ratio",
            p.name,
            found[0].value,
            width,
            height,
        )
    else:
        log.debug("%s: layout %s (swap=%s) from %s", p.name, found[0].value, found[1], source)
    return found[0], found[1], source

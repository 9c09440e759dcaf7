"""Looking Glass displays: quilt geometry, rendering each view at its tile size, a playable encoder.

A quilt is ``cols x rows`` tiles in one ``width x height`` frame; view 0 is the bottom-left tile
(:func:`stereo2view.io.layouts.quilt`). Tiles are ``width // cols`` by ``height // rows`` px,
anchored bottom-left; the remainder columns (right) and rows (top) stay black, as Looking Glass
software reads them. ``aspect`` is the display's view aspect (width / height), which the
display stretches each tile to; it goes into the name tag ``_qs{cols}x{rows}a{aspect}``.

Display figures are the manufacturer's (Looking Glass Factory documentation, "Quilts" /
"Quilt Settings by Device" and "Quilt Video Encoding"): Portrait 8x6 at 3360x3360, aspect 0.75
(4:3 portrait); Go 11x6 at 4092x4092, aspect 0.5625 (9:16); 16" and 32" gen-2 landscape 7x7,
aspect 16:9, at 4096x4096 and 8192x8192 (the documentation also lists 5999x5999 for the 16"
in real-time rendering; give ``--quilt-size 5999x5999`` for stills); 16"/32" gen-2 portrait
5x9, aspect 9:16.

Views are synthesized at the size they occupy in a tile (``render_size``), not at the input
size: the frame and its disparities are resized once per frame (disparities scaled with the
width), which is what makes 48 views per frame affordable. ``fit``: ``pad`` keeps the whole
picture (black bars where the input aspect differs from the display's), ``crop`` fills the
tile and cuts the centre.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, replace

import cv2
import numpy as np

from .errors import S2VError
from .io.layouts import quilt
from .types import Disparity, StereoPair

log = logging.getLogger(__name__)

__all__ = [
    "DISPLAYS",
    "QUILT_FITS",
    "Display",
    "QuiltSpec",
    "quilt_spec",
    "quilt_codec",
    "resize_for_views",
    "compose_quilt",
]

QUILT_FITS = ("pad", "crop")


@dataclass(frozen=True)
class Display:
    """A display's quilt: ``cols x rows`` views in a ``width x height`` frame, view ``aspect``."""

    name: str
    cols: int
    rows: int
    width: int
    height: int
    aspect: float
    description: str


#: Built-in displays (``--quilt NAME``); figures from Looking Glass's documentation.
DISPLAYS: dict[str, Display] = {
    d.name: d
    for d in (
        Display("portrait", 8, 6, 3360, 3360, 0.75, "Looking Glass Portrait"),
        Display("go", 11, 6, 4092, 4092, 0.5625, "Looking Glass Go"),
        Display("16-landscape", 7, 7, 4096, 4096, 16 / 9, 'Looking Glass 16" gen-2, landscape'),
        Display("16-portrait", 5, 9, 4096, 4096, 9 / 16, 'Looking Glass 16" gen-2, portrait'),
        Display("32-landscape", 7, 7, 8192, 8192, 16 / 9, 'Looking Glass 32" gen-2, landscape'),
        Display("32-portrait", 5, 9, 8192, 8192, 9 / 16, 'Looking Glass 32" gen-2, portrait'),
    )
}


@dataclass(frozen=True)
class QuiltSpec:
    """Resolved quilt geometry for one run.

    ``width x height``: quilt frame, px. ``tile``: ``(w, h)`` of one tile. ``render_size``:
    ``(w, h)`` the views are synthesized at (the tile, or the part of it the picture covers with
    ``fit = pad``; larger than the tile with ``crop``). ``aspect``: view aspect for the name.
    """

    cols: int
    rows: int
    width: int
    height: int
    aspect: float
    fit: str
    render_size: tuple[int, int]

    @property
    def tile(self) -> tuple[int, int]:
        return self.width // self.cols, self.height // self.rows

    @property
    def suffix(self) -> str:
        return f"_qs{self.cols}x{self.rows}a{self.aspect:.4g}"


def quilt_spec(
    n_views: int,
    source_size: tuple[int, int],
    display: str | None = None,
    grid: tuple[int, int] | None = None,
    size: tuple[int, int] | None = None,
    fit: str = "pad",
) -> QuiltSpec | None:
    """The quilt for ``n_views`` views of a source shown at ``source_size`` ``(w, h)`` px.

    ``display`` (a key of :data:`DISPLAYS`) gives grid, size and aspect; ``grid`` and ``size``
    override them. Without a display and a size, ``None``: the legacy full-size quilt (tiles at
    the source size, aspect of the source). ``grid`` alone (no size) is that legacy quilt too.
    """
    if fit not in QUILT_FITS:
        raise S2VError(f"unknown --quilt-fit {fit!r}; choose one of: {', '.join(QUILT_FITS)}")
    if display is None and size is None:
        return None
    d = None
    if display is not None:
        if display not in DISPLAYS:
            raise S2VError(f"unknown --quilt {display!r}; choose one of: {', '.join(DISPLAYS)}")
        d = DISPLAYS[display]
    cols, rows = grid or ((d.cols, d.rows) if d else _near_square(n_views))
    width, height = size or (d.width, d.height)  # type: ignore[union-attr]
    if cols * rows < n_views:
        raise S2VError(f"{n_views} views do not fit a {cols}x{rows} quilt (--quilt-grid)")
    tw, th = width // cols, height // rows
    if tw < 8 or th < 8:
        raise S2VError(f"a {width}x{height} quilt of {cols}x{rows} gives {tw}x{th} px tiles; too small")
    aspect = d.aspect if d is not None else tw / th
    sw, sh = source_size
    src_aspect = sw / sh
    # The tile shows ``aspect`` display units across tw px: units -> px is tw / aspect horizontally.
    if fit == "pad":
        if src_aspect >= aspect:
            rw, rh = tw, th * aspect / src_aspect
        else:
            rw, rh = tw * src_aspect / aspect, th
    else:
        if src_aspect >= aspect:
            rw, rh = tw * src_aspect / aspect, th
        else:
            rw, rh = tw, th * aspect / src_aspect
    render = (max(2, int(round(rw))), max(2, int(round(rh))))
    return QuiltSpec(cols, rows, width, height, float(aspect), fit, render)


def _near_square(n: int) -> tuple[int, int]:
    cols = math.ceil(math.sqrt(n))
    return cols, math.ceil(n / cols)


def resize_for_views(
    pair: StereoPair, disp: Disparity, size: tuple[int, int]
) -> tuple[StereoPair, Disparity]:
    """``pair`` and ``disp`` resized to ``size`` ``(w, h)``; disparities scaled by ``w / W``.

    Images with INTER_AREA (no aliasing when shrinking), disparities, confidences and masks with
    INTER_NEAREST (no mixed foreground/background values at depth edges).
    """
    w, h = size
    if (pair.width, pair.height) == (w, h):
        return pair, disp
    sx = np.float32(w / pair.width)
    interp = cv2.INTER_AREA if w <= pair.width and h <= pair.height else cv2.INTER_LINEAR

    def img(a):
        return cv2.resize(a, (w, h), interpolation=interp)

    def near(a):
        return cv2.resize(a, (w, h), interpolation=cv2.INTER_NEAREST)

    small = replace(pair, left=img(pair.left), right=img(pair.right))
    d = replace(
        disp,
        left=near(disp.left) * sx,
        right=near(disp.right) * sx,
        confidence=near(disp.confidence),
        confidence_right=near(disp.confidence_right),
        valid=near(disp.valid.astype(np.uint8)).astype(bool),
        valid_right=near(disp.valid_right.astype(np.uint8)).astype(bool),
    )
    return small, d


def _fit_tile(img: np.ndarray, spec: QuiltSpec) -> np.ndarray:
    """One view (at ``render_size``, or any size: it is resized first) padded/cropped to the tile."""
    tw, th = spec.tile
    rw, rh = spec.render_size
    if img.shape[1] != rw or img.shape[0] != rh:
        img = cv2.resize(img, (rw, rh), interpolation=cv2.INTER_AREA)
        img = img[:, :, None] if img.ndim == 2 else img
    h, w = img.shape[:2]
    out = np.zeros((th, tw, img.shape[2]), img.dtype)
    # centre: crop where larger, pad where smaller
    sy, sx = max(0, (h - th) // 2), max(0, (w - tw) // 2)
    dy, dx = max(0, (th - h) // 2), max(0, (tw - w) // 2)
    ch, cw = min(h, th), min(w, tw)
    out[dy : dy + ch, dx : dx + cw] = img[sy : sy + ch, sx : sx + cw]
    return out


def compose_quilt(views: list[np.ndarray], spec: QuiltSpec) -> np.ndarray:
    """``(height, width, C)`` quilt of ``views`` (view 0 bottom-left); remainder px black."""
    tiles = [_fit_tile(v, spec) for v in views]
    q, _ = quilt(tiles, spec.cols, spec.rows)
    if q.shape[:2] == (spec.height, spec.width):
        return q
    out = np.zeros((spec.height, spec.width, q.shape[2]), q.dtype)
    out[spec.height - q.shape[0] :, : q.shape[1]] = q  # tiles anchored bottom-left
    return out


# H.264 level 6.2 / HEVC level 6.2: largest frame (luma samples) and side (sqrt(8 * MaxFS)).
_H264_MAX_SAMPLES = 139264 * 256
_H264_MAX_SIDE = 16880
_HEVC_MAX_SAMPLES = 35651584
_HEVC_MAX_SIDE = 16888


def quilt_codec(width: int, height: int) -> str:
    """The encoder for a ``width x height`` quilt video that players can decode.

    libx264 (H.264, what Looking Glass lists for Portrait and Go) while the frame fits H.264's
    largest level (6.2: 139264 macroblocks, ~35.6 Mpx); larger frames (8192x8192, the 32"
    quilt) go to libx265 (HEVC, which Looking Glass requires for 8K quilts) with a warning that
    they exceed HEVC's level limits too and need a decoder without them (Looking Glass Studio).
    Raises ``S2VError`` past 16888 px a side, which no H.264/HEVC level carries.
    """
    if width % 2 or height % 2:
        raise S2VError(f"a {width}x{height} quilt video needs even sizes (yuv420p); use --quilt-size")
    if max(width, height) > _HEVC_MAX_SIDE:
        raise S2VError(
            f"a {width}x{height} quilt exceeds what H.264/HEVC can carry (at most {_HEVC_MAX_SIDE} px a "
            "side); give a smaller --quilt-size"
        )
    if width * height <= _H264_MAX_SAMPLES and max(width, height) <= _H264_MAX_SIDE:
        return "libx264"
    if width * height > _HEVC_MAX_SAMPLES:
        log.warning(
            "a %dx%d quilt exceeds HEVC level 6.2 (%d samples): encoded with libx265 as Looking Glass "
            "does for 8K quilts; common players will not decode it, Looking Glass software does",
            width,
            height,
            _HEVC_MAX_SAMPLES,
        )
    return "libx265"

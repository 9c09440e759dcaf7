"""Preview pictures: disparity / confidence maps with a legend, mask and hole overlays, sheets.

Pure functions (nothing is read or written here): every function returns an ``(H, W, 3)``
``uint8`` **RGB** image ready to be written as a PNG (``--preview`` of the convert command and
``scripts/make_docs_pictures.py`` use them).

Conventions:

* Disparity ``d = x_L - x_R`` in px at input resolution, left-referenced; larger ``d`` is nearer
  whatever its sign. ``d = 0`` is the zero-parallax (screen) level.
* Colour scale of a disparity preview (``limits``):

  - ``"range"`` (default): the :class:`~stereo2view.types.DisparityRange` that was searched, so
    every frame of a run, and every run with the same range, shares one scale;
  - ``"percentile"``: the 1st..99th percentiles of the finite (valid, if a mask is given) values,
    a per-image contrast stretch that ignores outliers;
  - ``(lo, hi)``: explicit limits in px.

* Colour map (``cmap="auto"``): a limit interval that contains 0 gets a **diverging** map
  (ColorBrewer RdBu: blue = behind the screen / far, near-white = 0 = screen, red = in front /
  near) whose two halves share one px-per-colour scale (``+-max(|lo|, |hi|)``), so equal
  saturation means equal ``|d|``; an interval on one side of 0 gets the perceptual sequential
  **viridis** (dark = far, yellow = near). The colour bar is labelled in px and marks 0 whenever
  it lies in the interval. Non-finite values (unknown ground truth) are drawn dark grey.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import cv2
import numpy as np

from .types import Disparity, DisparityRange, StereoPair, View

__all__ = [
    "CMAPS",
    "UNKNOWN_RGB",
    "FILLED_RGB",
    "colormap_lut",
    "disparity_limits",
    "pick_cmap",
    "colorize",
    "nice_ticks",
    "to_rgb8",
    "fit_width",
    "disparity_preview",
    "confidence_preview",
    "mask_overlay",
    "holes_overlay",
    "label_image",
    "contact_sheet",
    "frame_previews",
]

#: Colour of non-finite disparities (unknown ground truth).
UNKNOWN_RGB = (64, 64, 64)
#: Tint of filled pixels (semi-dense mask) and of view holes.
FILLED_RGB = (255, 0, 200)

_BG = (24, 24, 24)  # legend / sheet background
_FG = (235, 235, 235)  # legend text
_DIM = (170, 170, 170)  # secondary legend text
_FONT = cv2.FONT_HERSHEY_SIMPLEX
_MIN_CANVAS = 320  # narrower previews are padded so the legend stays readable

# ColorBrewer RdBu (11 classes), reversed: index 0 = dark blue (far) ... 10 = dark red (near).
_RDBU_R = (
    (5, 48, 97), (33, 102, 172), (67, 147, 195), (146, 197, 222), (209, 229, 240), (247, 247, 247),
    (253, 219, 199), (244, 165, 130), (214, 96, 77), (178, 24, 43), (103, 0, 31),
)  # fmt: skip
_CV2_MAPS = {"viridis": "COLORMAP_VIRIDIS", "magma": "COLORMAP_MAGMA", "turbo": "COLORMAP_TURBO"}
CMAPS = ("diverging", *_CV2_MAPS, "grey")


def colormap_lut(name: str) -> np.ndarray:
    """The ``(256, 3)`` uint8 RGB table of colour map ``name`` (one of :data:`CMAPS`)."""
    if name == "diverging":
        anchors = np.asarray(_RDBU_R, np.float32)
        t = np.linspace(0, len(anchors) - 1, 256)
        lut = np.stack([np.interp(t, np.arange(len(anchors)), anchors[:, c]) for c in range(3)], 1)
        return (lut + 0.5).astype(np.uint8)
    if name == "grey":
        return np.repeat(np.arange(256, dtype=np.uint8)[:, None], 3, 1)
    if name in _CV2_MAPS:
        ramp = np.arange(256, dtype=np.uint8)[:, None]  # (256, 1)
        bgr = cv2.applyColorMap(ramp, getattr(cv2, _CV2_MAPS[name]))  # (256, 1, 3) BGR
        return np.ascontiguousarray(bgr[:, 0, ::-1])
    raise ValueError(f"unknown colour map {name!r}; choose one of: {', '.join(CMAPS)}")


def disparity_limits(
    d: np.ndarray,
    limits: str | tuple[float, float] = "range",
    drange: DisparityRange | None = None,
    valid: np.ndarray | None = None,
    percentiles: tuple[float, float] = (1.0, 99.0),
) -> tuple[float, float]:
    """Colour-scale limits ``(lo, hi)`` in px for disparity map ``d`` (see the module docstring).

    ``limits="range"`` needs ``drange``; ``"percentile"`` uses the finite values of ``d``
    (restricted to ``valid`` when given, if any are valid). The result always has ``lo < hi``.
    """
    if isinstance(limits, str):
        if limits == "range":
            if drange is None:
                raise ValueError('limits="range" needs the disparity range')
            lo, hi = float(drange.dmin), float(drange.dmax)
        elif limits == "percentile":
            finite = np.isfinite(d)
            sel = finite & valid if valid is not None and (finite & valid).any() else finite
            if not sel.any():
                return -1.0, 1.0
            lo, hi = (float(v) for v in np.percentile(d[sel], percentiles))
        else:
            raise ValueError(f'limits must be "range", "percentile" or (lo, hi), got {limits!r}')
    else:
        lo, hi = (float(v) for v in limits)
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ValueError(f"colour-scale limits must be finite, got {lo}..{hi}")
    if hi <= lo:
        lo, hi = lo - 0.5, lo + 0.5
    return lo, hi


def pick_cmap(lo: float, hi: float, cmap: str = "auto") -> str:
    """``auto``: ``diverging`` when ``lo < 0 < hi`` (signed disparities), else ``viridis``."""
    if cmap != "auto":
        colormap_lut(cmap)  # validates the name
        return cmap
    return "diverging" if lo < 0 < hi else "viridis"


def _unit(values: np.ndarray, lo: float, hi: float, cmap: str) -> np.ndarray:
    """Values -> ``[0, 1]`` positions in the colour table (monotonic non-decreasing in value).

    The diverging map is centred on 0 with one scale for both signs (``+-max(|lo|, |hi|)``);
    other maps stretch ``[lo, hi]`` over the whole table.
    """
    v = np.clip(values.astype(np.float32, copy=False), lo, hi)
    if cmap == "diverging" and lo < 0 < hi:
        return 0.5 + 0.5 * v / max(-lo, hi)
    return (v - lo) / (hi - lo)


def colorize(values: np.ndarray, lo: float, hi: float, cmap: str) -> np.ndarray:
    """``(H, W)`` float values -> ``(H, W, 3)`` uint8 RGB through colour map ``cmap`` (a name of
    :data:`CMAPS`); values outside ``[lo, hi]`` are clipped, non-finite ones get
    :data:`UNKNOWN_RGB`."""
    if values.ndim != 2:
        raise ValueError(f"expected an (H, W) map, got shape {values.shape}")
    lut = colormap_lut(cmap)
    finite = np.isfinite(values)
    t = _unit(np.where(finite, values, lo), lo, hi, cmap)
    out = lut[np.clip(np.rint(t * 255), 0, 255).astype(np.intp)]  # (H, W, 3)
    out[~finite] = UNKNOWN_RGB
    return out


def nice_ticks(lo: float, hi: float, target: int = 6) -> list[float]:
    """Round tick values (steps of 1, 2, 2.5, 5 x 10^k) inside ``[lo, hi]``, 0 included when inside."""
    raw = (hi - lo) / max(target - 1, 1)
    mag = 10 ** math.floor(math.log10(raw)) if raw > 0 else 1.0
    step = next(m * mag for m in (1, 2, 2.5, 5, 10) if m * mag >= raw)
    first = math.ceil(lo / step - 1e-9) * step
    ticks = [round(first + i * step, 10) for i in range(int((hi - first) / step + 1e-9) + 1)]
    if lo <= 0 <= hi and all(abs(t) > 1e-9 for t in ticks):
        ticks = sorted([*ticks, 0.0])
    return ticks


def _fmt(v: float) -> str:
    return f"{v:.3g}" if abs(v) < 10 else f"{v:.0f}"


# ---------------------------------------------------------------------------------------------
# Small drawing helpers


def to_rgb8(img: np.ndarray) -> np.ndarray:
    """Image (``(H, W)``, ``(H, W, 1|3|4)``, float in ``[0, 1]`` or uint8/uint16) -> uint8 RGB."""
    a = np.asarray(img)
    if a.ndim == 2:
        a = a[:, :, None]
    if a.ndim != 3 or a.shape[2] not in (1, 3, 4):
        raise ValueError(f"expected an (H, W[, C]) image, got shape {a.shape}")
    a = a[:, :, :3]
    if a.shape[2] == 1:
        a = np.repeat(a, 3, 2)
    if a.dtype == np.uint8:
        return np.ascontiguousarray(a)
    if a.dtype == np.uint16:
        return (a // 257).astype(np.uint8)
    f = np.nan_to_num(a.astype(np.float32), nan=0.0)
    return (np.clip(f, 0.0, 1.0) * 255 + 0.5).astype(np.uint8)


def fit_width(img: np.ndarray, max_width: int | None) -> np.ndarray:
    """Downscale (area filter) so the width is at most ``max_width``; never upscales."""
    if max_width is None or img.shape[1] <= max_width:
        return img
    h, w = img.shape[:2]
    size = (max_width, max(1, round(h * max_width / w)))  # cv2 size is (W, H)
    return cv2.resize(img, size, interpolation=cv2.INTER_AREA)


def _font(width: int) -> tuple[float, int, int]:
    """``(scale, thickness, line height px)`` of legend text for a canvas ``width`` px wide."""
    scale = float(np.clip(width / 900.0, 0.4, 0.9))
    thick = 1 if scale < 0.75 else 2
    (_, th), base = cv2.getTextSize("Ag", _FONT, scale, thick)
    return scale, thick, th + base + 4


def draw_text(
    canvas: np.ndarray, s: str, x: int, y: int, scale: float = 0.45, thick: int = 1, color=_FG, anchor="left"
) -> None:
    """Draw ``s`` with its baseline at ``y``; ``anchor``: ``left``, ``center`` or ``right`` of ``x``;
    kept inside the canvas (shrunk when wider than it)."""
    (tw, _), _ = cv2.getTextSize(s, _FONT, scale, thick)
    while tw > canvas.shape[1] - 2 and scale > 0.25:  # too long for the canvas: smaller type
        scale *= 0.9
        (tw, _), _ = cv2.getTextSize(s, _FONT, scale, thick)
    if anchor == "center":
        x -= tw // 2
    elif anchor == "right":
        x -= tw
    x = int(np.clip(x, 1, max(1, canvas.shape[1] - tw - 1)))
    cv2.putText(canvas, s, (x, int(y)), _FONT, scale, color, thick, cv2.LINE_AA)


def _pad_to(img: np.ndarray, width: int) -> np.ndarray:
    """Centre ``img`` on a background canvas at least ``width`` px wide."""
    h, w = img.shape[:2]
    if w >= width:
        return img
    canvas = np.full((h, width, 3), _BG, np.uint8)
    x0 = (width - w) // 2
    canvas[:, x0 : x0 + w] = img
    return canvas


def _colorbar(
    width: int,
    lo: float,
    hi: float,
    cmap: str,
    title: str,
    ticks: Sequence[float] | None = None,
    ends: tuple[str, str] = ("", ""),
    mark_zero: bool = False,
    note: str = "",
) -> np.ndarray:
    """A legend strip ``width`` px wide: title, the colour bar over ``[lo, hi]``, ticks, labels.

    ``ends``: words under the two bar ends (e.g. ``("far", "near")``); ``mark_zero``: a marker
    line at 0 (the zero-parallax level) when it is inside ``[lo, hi]``; ``note``: centred text.
    """
    scale, thick, lh = _font(width)
    margin = max(12, width // 40)
    bar_h = max(10, lh)
    height = lh + 4 + bar_h + 6 + lh + (lh if any(ends) or note else 0) + 6
    canvas = np.full((height, width, 3), _BG, np.uint8)
    draw_text(canvas, title, margin, lh - 4, scale, thick)
    y = lh + 4
    x0, x1 = margin, width - margin
    values = lo + (hi - lo) * (np.arange(x1 - x0, dtype=np.float32) + 0.5) / (x1 - x0)  # (Wb,)
    canvas[y : y + bar_h, x0:x1] = colorize(values[None, :], lo, hi, cmap)  # (1, Wb, 3) broadcast
    cv2.rectangle(canvas, (x0 - 1, y - 1), (x1, y + bar_h), _FG, 1)

    def xpos(v: float) -> int:
        return int(round(x0 + (v - lo) / (hi - lo) * (x1 - x0 - 1)))

    for t in nice_ticks(lo, hi) if ticks is None else ticks:
        x = xpos(t)
        cv2.line(canvas, (x, y + bar_h), (x, y + bar_h + 5), _FG, 1)
        draw_text(canvas, _fmt(t), x, y + bar_h + 5 + lh - 4, scale, thick, anchor="center")
    if mark_zero and lo <= 0 <= hi:
        x = xpos(0.0)
        cv2.line(canvas, (x, y - 3), (x, y + bar_h + 2), (0, 0, 0), 3)
        cv2.line(canvas, (x, y - 3), (x, y + bar_h + 2), (255, 255, 255), 1)
    yb = y + bar_h + 6 + 2 * lh - 6
    if ends[0]:
        draw_text(canvas, ends[0], x0, yb, scale, thick, color=_DIM)
    if ends[1]:
        draw_text(canvas, ends[1], x1, yb, scale, thick, color=_DIM, anchor="right")
    if note:
        draw_text(canvas, note, width // 2, yb, scale, thick, color=_DIM, anchor="center")
    return canvas


def _swatch_legend(
    width: int, items: Sequence[tuple[tuple[int, int, int], str]], title: str = ""
) -> np.ndarray:
    """A legend strip: optional title, then colour swatches with their labels in one row."""
    scale, thick, lh = _font(width)
    margin = max(12, width // 40)
    canvas = np.full(((2 if title else 1) * lh + 10, width, 3), _BG, np.uint8)
    y = lh
    if title:
        draw_text(canvas, title, margin, y - 4, scale, thick)
        y += lh
    x, s = margin, lh - 6
    for rgb, label in items:
        cv2.rectangle(canvas, (x, y - s - 2), (x + s, y - 2), tuple(int(c) for c in rgb), -1)
        cv2.rectangle(canvas, (x, y - s - 2), (x + s, y - 2), _FG, 1)
        draw_text(canvas, label, x + s + 6, y - 4, scale, thick)
        (tw, _), _ = cv2.getTextSize(label, _FONT, scale, thick)
        x += s + 6 + tw + 3 * margin // 2
    return canvas


def _with_legend(img: np.ndarray, legend_fn) -> np.ndarray:
    body = _pad_to(img, _MIN_CANVAS)
    return np.concatenate([body, legend_fn(body.shape[1])], axis=0)


# ---------------------------------------------------------------------------------------------
# Previews


def disparity_preview(
    disparity: Disparity | np.ndarray,
    limits: str | tuple[float, float] = "range",
    drange: DisparityRange | None = None,
    cmap: str = "auto",
    title: str | None = None,
    max_width: int | None = None,
    legend: bool = True,
) -> np.ndarray:
    """Colour picture of a disparity map with a colour bar labelled in px.

    ``disparity``: a :class:`~stereo2view.types.Disparity` (its dense ``left`` map, its ``range``
    and ``valid`` mask are used) or an ``(H, W)`` float map in px (``d = x_L - x_R``; non-finite =
    unknown, drawn grey). ``limits``/``drange``/``cmap``: see the module docstring (``drange``
    defaults to the Disparity's range). ``max_width``: downscale the map first (nearest, so no
    mixed colours at depth edges). Returns ``(H', W', 3)`` uint8 RGB, the legend below the map.
    """
    if isinstance(disparity, Disparity):
        d, valid = disparity.left, disparity.valid
        drange = drange or disparity.range
        src = disparity.backend
    else:
        d, valid, src = np.asarray(disparity, np.float32), None, ""
        if d.ndim != 2:
            raise ValueError(f"disparity must be an (H, W) map, got shape {d.shape}")
    lo, hi = disparity_limits(d, limits, drange, valid)
    name = pick_cmap(lo, hi, cmap)
    if max_width is not None and d.shape[1] > max_width:
        size = (max_width, max(1, round(d.shape[0] * max_width / d.shape[1])))  # (W, H)
        d = cv2.resize(d, size, interpolation=cv2.INTER_NEAREST)
    img = colorize(d, lo, hi, name)
    if not legend:
        return img
    how = {"range": "range", "percentile": "p1-p99"}.get(limits, "scale") if isinstance(limits, str) else ""
    head = title or f"disparity{f' ({src})' if src else ''}"
    text = f"{head} [px], {how} {_fmt(lo)}..{_fmt(hi)}".replace(",  ", ", ")
    note = "0 = zero parallax" if lo <= 0 <= hi else ""
    if not np.isfinite(d).all():
        note += "  grey = unknown"
    ends = ("far", "near")
    return _with_legend(
        img, lambda w: _colorbar(w, lo, hi, name, text, ends=ends, mark_zero=True, note=note.strip())
    )


def confidence_preview(
    confidence: Disparity | np.ndarray,
    cmap: str = "grey",
    title: str | None = None,
    max_width: int | None = None,
) -> np.ndarray:
    """Picture of a ``[0, 1]`` confidence map (``Disparity.confidence`` or an ``(H, W)`` array)
    through ``cmap`` (default grey: black = unreliable, white = reliable), with a 0..1 colour bar."""
    c = confidence.confidence if isinstance(confidence, Disparity) else np.asarray(confidence, np.float32)
    if c.ndim != 2:
        raise ValueError(f"confidence must be an (H, W) map, got shape {c.shape}")
    name = pick_cmap(0.0, 1.0, cmap)
    img = fit_width(colorize(c, 0.0, 1.0, name), max_width)
    text = title or f"confidence (mean {float(np.nanmean(c)):.2f})"
    ticks = [0, 0.25, 0.5, 0.75, 1.0]
    return _with_legend(
        img, lambda w: _colorbar(w, 0.0, 1.0, name, text, ticks=ticks, ends=("unreliable", "reliable"))
    )


def _tint(image: np.ndarray, mask: np.ndarray, grey_rest: bool, strength: float = 0.7) -> np.ndarray:
    """``image`` (anything :func:`to_rgb8` takes) with the ``mask`` pixels blended into
    :data:`FILLED_RGB` (shaded by the image, so texture stays visible); with ``grey_rest`` the
    other pixels are shown in grey."""
    rgb = to_rgb8(image).astype(np.float32)
    if mask.shape != rgb.shape[:2]:
        raise ValueError(f"mask shape {mask.shape} does not match the image {rgb.shape[:2]}")
    if grey_rest:
        grey = rgb @ np.float32([0.299, 0.587, 0.114])  # type: ignore[arg-type]  # (H, W)
        rgb = np.repeat(grey[:, :, None], 3, 2)
    if mask.any():
        base = rgb[mask]  # (N, 3)
        shade = base.mean(axis=1, keepdims=True) / 255.0  # (N, 1)
        rgb[mask] = (1 - strength) * base + strength * np.float32(FILLED_RGB) * (0.45 + 0.55 * shade)  # type: ignore[arg-type]
    return (rgb + 0.5).astype(np.uint8)


def mask_overlay(
    image: np.ndarray,
    valid: np.ndarray,
    title: str = "semi-dense mask",
    max_width: int | None = None,
) -> np.ndarray:
    """The semi-dense mask over ``image`` (normally the left view): pixels where ``valid`` is True
    (the estimate passed the backend's checks) in grey, the others (filled afterwards) tinted
    :data:`FILLED_RGB`; the legend gives both fractions."""
    valid = np.asarray(valid, bool)
    img = fit_width(_tint(image, ~valid, grey_rest=True), max_width)
    frac = float(valid.mean()) if valid.size else 0.0
    items = [((150, 150, 150), f"valid {100 * frac:.0f}%"), (FILLED_RGB, f"filled {100 * (1 - frac):.0f}%")]
    return _with_legend(img, lambda w: _swatch_legend(w, items, title))


def holes_overlay(
    view: View | np.ndarray,
    holes: np.ndarray | None = None,
    title: str | None = None,
    max_width: int | None = None,
) -> np.ndarray:
    """A synthesized view with its hole pixels (seen by neither source view, then filled) tinted
    :data:`FILLED_RGB`; ``view`` is a :class:`~stereo2view.types.View`, or an image with
    ``holes`` given."""
    if isinstance(view, View):
        image, holes, pos = view.image, view.holes, view.position
    else:
        image, pos = view, None
        if holes is None:
            raise ValueError("holes_overlay needs the hole mask for a plain image")
    holes = np.asarray(holes, bool)
    img = fit_width(_tint(image, holes, grey_rest=False, strength=0.6), max_width)
    head = title or (f"view at position {pos:g}" if pos is not None else "view")
    items = [(FILLED_RGB, f"holes (filled) {100 * float(holes.mean()):.1f}%")]
    return _with_legend(img, lambda w: _swatch_legend(w, items, head))


def label_image(img: np.ndarray, label: str) -> np.ndarray:
    """``img`` (uint8 RGB) with a one-line ``label`` strip above it."""
    img = to_rgb8(img)
    if not label:
        return img
    scale, thick, lh = _font(max(img.shape[1], 360))
    strip = np.full((lh + 6, img.shape[1], 3), _BG, np.uint8)
    draw_text(strip, label, 6, lh, scale, thick)
    return np.concatenate([strip, img], axis=0)


def contact_sheet(
    images: Sequence[np.ndarray],
    labels: Sequence[str] | None = None,
    cols: int | None = None,
    tile_width: int | None = None,
    pad: int = 6,
) -> np.ndarray:
    """Images side by side in a grid (row-major, ``cols`` per row, default near-square).

    Every tile is scaled to ``tile_width`` px wide (default: the narrowest image), keeping its
    aspect; ``labels`` go in a strip above each tile. Rows are as tall as their tallest tile, the
    rest is background. Returns uint8 RGB.
    """
    if not len(images):
        raise ValueError("contact_sheet needs at least one image")
    if labels is not None and len(labels) != len(images):
        raise ValueError(f"{len(labels)} labels for {len(images)} images")
    tiles = [to_rgb8(im) for im in images]
    tw = tile_width or min(t.shape[1] for t in tiles)
    resized = []
    for t in tiles:
        if t.shape[1] != tw:
            interp = cv2.INTER_AREA if t.shape[1] > tw else cv2.INTER_LINEAR
            t = cv2.resize(t, (tw, max(1, round(t.shape[0] * tw / t.shape[1]))), interpolation=interp)
        resized.append(t)
    if labels is not None:
        resized = [label_image(t, s) for t, s in zip(resized, labels, strict=True)]
    cols = cols or math.ceil(math.sqrt(len(resized)))
    rows = math.ceil(len(resized) / cols)
    heights = [max(t.shape[0] for t in resized[r * cols : (r + 1) * cols]) for r in range(rows)]
    sheet = np.full((sum(heights) + pad * (rows + 1), cols * tw + pad * (cols + 1), 3), _BG, np.uint8)
    y = pad
    for r in range(rows):
        for c, t in enumerate(resized[r * cols : (r + 1) * cols]):
            x = pad + c * (tw + pad)
            sheet[y : y + t.shape[0], x : x + tw] = t
        y += heights[r] + pad
    return sheet


def frame_previews(
    pair: StereoPair,
    disp: Disparity,
    views: Sequence[View] = (),
    limits: str | tuple[float, float] = "range",
    max_width: int = 960,
) -> Mapping[str, np.ndarray]:
    """Every preview of one frame, by kind: ``disparity``, ``confidence``, ``mask``, ``views``
    (the synthesized views with their holes tinted, when there are any) and ``sheet`` (all of
    them on one page). ``max_width``: width limit of each picture in px (sheet tiles: half)."""
    out: dict[str, np.ndarray] = {
        "disparity": disparity_preview(disp, limits=limits, max_width=max_width),
        "confidence": confidence_preview(disp, max_width=max_width),
        "mask": mask_overlay(pair.left, disp.valid, f"semi-dense mask ({disp.backend})", max_width),
    }
    tile = min(pair.width, max_width // 2)
    pages = [fit_width(to_rgb8(pair.left), tile), out["disparity"], out["confidence"], out["mask"]]
    names = ["left view", "", "", ""]  # the other pages carry their own legend titles
    if views:
        overlays = [holes_overlay(v) for v in views]
        per_row = min(len(views), 4)
        out["views"] = contact_sheet(overlays, cols=per_row, tile_width=min(pair.width, max_width // per_row))
        pages += overlays
        names += [""] * len(views)
    out["sheet"] = contact_sheet(pages, names, cols=2 if len(pages) <= 4 else 3, tile_width=tile)
    return out

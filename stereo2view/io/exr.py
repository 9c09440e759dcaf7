"""Disparity (and depth) maps as OpenEXR files with Nuke/Ocula channel names.

Convention: our disparity is ``d = x_L - x_R`` in px at input resolution (left-referenced map
``d_left(x_L)``, right-referenced map ``d_right(x_R) = x_L - x_R``, same sign for a point).
Nuke/Ocula store *where a pixel lands in the other view*:

* ``disparityL.x = x_R - x_L = -d_left``, ``disparityL.y = 0``
* ``disparityR.x = x_L - x_R = +d_right``, ``disparityR.y = 0``

Optional channels: ``confidence.L`` (0..1), ``mask.L`` (1.0 where the estimate was valid before
hole filling, else 0.0), ``depth.Z`` (scene depth, units of the baseline; inf where unknown or at
infinity). All channels are float32, ZIP compressed, in one part. EXR stores channels sorted by
name, so always find them by name (:func:`read_exr` does).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Collection, Mapping
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

from stereo2view.errors import InputError, OutputError
from stereo2view.io.frames import write_spec_atomic
from stereo2view.types import Disparity

log = logging.getLogger(__name__)

__all__ = ["write_disparity_exr", "read_exr", "depth_from_disparity", "CONVENTION", "EXR_CHANNEL_SETS"]

CONVENTION = "disparityL.x = x_R - x_L; d = x_L - x_R"
EXR_CHANNEL_SETS = frozenset({"disparity", "confidence", "depth"})


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("stereo2view")
    except PackageNotFoundError:  # running from a checkout
        import stereo2view

        return str(getattr(stereo2view, "__version__", "unknown"))


def write_disparity_exr(
    path: str | os.PathLike[str],
    disparity: Disparity,
    channels: Collection[str] = ("disparity",),
    depth: np.ndarray | None = None,
    metadata: Mapping[str, str] | None = None,
) -> None:
    """Write ``disparity`` to an EXR file (float32, ZIP), Nuke/Ocula channel names.

    ``channels``: subset of ``{"disparity", "confidence", "depth"}`` (see the module docstring
    for the channel names and signs). ``depth``: ``(H, W)`` array, required with ``"depth"``.
    Header attributes: ``stereo2view/range`` (``"dmin..dmax"`` px), ``stereo2view/backend``,
    ``stereo2view/version`` (the stereo2view package version), ``stereo2view/backend_version``
    (the producing backend's version, e.g. OpenCV's or the weights', when it has one),
    ``stereo2view/convention`` and every ``metadata`` item (as strings). Written to a temporary
    file and renamed. Raises ``OutputError`` for bad arguments or an unwritable path.
    """
    wanted = set(channels)
    if not wanted or not wanted <= EXR_CHANNEL_SETS:
        raise OutputError(
            f"EXR channels must be a non-empty subset of {sorted(EXR_CHANNEL_SETS)}, got {sorted(wanted)}"
        )
    h, w = disparity.shape
    planes: list[tuple[str, np.ndarray]] = []
    if "disparity" in wanted:
        zero = np.zeros((h, w), np.float32)
        planes += [
            ("disparityL.x", -disparity.left),
            ("disparityL.y", zero),
            ("disparityR.x", disparity.right),
            ("disparityR.y", zero),
        ]
    if "confidence" in wanted:
        planes += [("confidence.L", disparity.confidence), ("mask.L", disparity.valid.astype(np.float32))]
    if "depth" in wanted:
        if depth is None or np.shape(depth) != (h, w):
            got = None if depth is None else np.shape(depth)
            raise OutputError(f"the depth channel needs an ({h}, {w}) depth map, got {got}")
        planes.append(("depth.Z", np.asarray(depth)))

    names = tuple(n for n, _ in planes)
    data = np.ascontiguousarray(
        np.stack([np.asarray(p, np.float32) for _, p in planes], axis=-1)
    )  # (H, W, C)
    spec = oiio.ImageSpec(w, h, len(planes), oiio.FLOAT)
    spec.channelnames = names
    spec.attribute("compression", "zip")
    header = {
        "stereo2view/range": str(disparity.range),
        "stereo2view/backend": disparity.backend,
        "stereo2view/version": _version(),
        "stereo2view/convention": CONVENTION,
    }
    if disparity.version:
        header["stereo2view/backend_version"] = disparity.version
    header.update({str(k): str(v) for k, v in (metadata or {}).items()})
    for k, v in header.items():
        spec.attribute(k, v)

    p = Path(path)
    write_spec_atomic(p, spec, data, "openexr")
    log.debug("wrote %s: channels %s", p, ", ".join(names))


def read_exr(path: str | os.PathLike[str]) -> tuple[dict[str, np.ndarray], dict[str, object]]:
    """Read every channel of an EXR file's first part.

    Returns ``(channels, header)``: ``channels`` maps a full channel name (``"disparityL.x"``,
    ``"R"``...) to an ``(H, W)`` float32 array (half channels are converted); ``header`` maps
    attribute names to values (``stereo2view/*``, ``compression``...). Raises ``InputError``.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(f"EXR file not found: {p}")
    inp = oiio.ImageInput.open(str(p))
    if inp is None:
        raise InputError(f"cannot read EXR {p}: {' '.join(oiio.geterror().split())}")
    try:
        spec = inp.spec()
        pixels = inp.read_image(0, 0, 0, spec.nchannels, "float")
        if not isinstance(pixels, np.ndarray):
            raise InputError(f"cannot read EXR {p}: {' '.join(inp.geterror().split())}")
        header = {a.name: a.value for a in spec.extra_attribs}
    finally:
        inp.close()
    if pixels.ndim == 2:
        pixels = pixels[:, :, None]  # (H, W, 1)
    channels = {
        name: np.ascontiguousarray(pixels[:, :, i], np.float32) for i, name in enumerate(spec.channelnames)
    }
    return channels, header


def depth_from_disparity(d: np.ndarray, focal_px: float, baseline: float, d_inf: float = 0.0) -> np.ndarray:
    """Depth ``Z = focal_px * baseline / (d - d_inf)``, float32, same shape as ``d``.

    ``d``: disparity ``x_L - x_R`` in px at the resolution ``focal_px`` refers to. ``d_inf``: the
    disparity of points at infinity (0 for parallel cameras; for converged 3D movies the
    disparity of the far background, usually negative). ``Z`` is in the units of ``baseline``.
    Where ``d - d_inf <= 0`` (at or beyond infinity) ``Z = +inf``; NaN ``d`` gives NaN.
    """
    if not (np.isfinite(focal_px) and focal_px > 0 and np.isfinite(baseline) and baseline > 0):
        raise InputError(f"focal length and baseline must be positive, got {focal_px} and {baseline}")
    dd = np.asarray(d, np.float32) - np.float32(d_inf)
    z = np.full(dd.shape, np.inf, np.float32)
    pos = dd > 0  # False for NaN
    z[pos] = np.float32(focal_px * baseline) / dd[pos]
    z[np.isnan(dd)] = np.nan
    return z

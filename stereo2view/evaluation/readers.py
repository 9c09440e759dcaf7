"""File readers for evaluation ground truth: PFM, integer-PNG and npz disparity maps.

Convention: the readers return the raw stored values as ``(H, W)`` float32, rows top-to-bottom;
the dataset description (:mod:`stereo2view.evaluation.datasets`) applies the scale and the
unknown-value rule. Images are read with :func:`stereo2view.io.frames.read_image`.
"""

from __future__ import annotations

import logging
import re
from pathlib import Path

import cv2
import numpy as np

from ..errors import InputError

log = logging.getLogger(__name__)


def read_png_map(path: str | Path) -> np.ndarray:
    """Read a single-channel 8/16-bit PNG as its stored integer values, ``(H, W)`` float32."""
    m = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if m is None:
        raise InputError(f"cannot read {path}")
    if m.ndim == 3:  # some tools save grey maps as RGB; the channels are equal
        m = m[:, :, 0]
    return m.astype(np.float32)


def read_pfm(path: str | Path) -> np.ndarray:
    """Read a single-channel PFM (``Pf``) file, ``(H, W)`` float32, rows top-to-bottom.

    PFM stores rows bottom-to-top; this reader flips them so row 0 is the top of the image.
    The header scale's sign gives the byte order (negative = little-endian); its magnitude is
    not a disparity scale and is ignored. Infinite values (Middlebury's unknown) are kept.
    """
    data = Path(path).read_bytes()
    # Header: three whitespace-separated tokens ("Pf", "W H", scale), each line may end in spaces.
    m = re.match(rb"(P[Ff])\s+(\d+)\s+(\d+)\s+([-+0-9.eE]+)\s", data)
    if m is None:
        raise InputError(f"{path} is not a PFM file")
    kind, w, h, scale = m.group(1), int(m.group(2)), int(m.group(3)), float(m.group(4))
    if kind != b"Pf":
        raise InputError(f"{path} is a 3-channel PFM; expected a single-channel disparity map")
    endian = "<" if scale < 0 else ">"
    count = w * h
    body = data[m.end() : m.end() + 4 * count]
    if len(body) != 4 * count:
        raise InputError(f"{path} is truncated: expected {w}x{h} float32 values")
    arr = np.frombuffer(body, dtype=endian + "f4").reshape(h, w)  # (H, W), bottom row first
    return np.ascontiguousarray(arr[::-1]).astype(np.float32)


def read_npz_map(path: str | Path, key: str = "arr_0") -> np.ndarray:
    """Read array ``key`` of an ``.npz`` file as ``(H, W)`` float32."""
    with np.load(str(path)) as z:
        if key not in z.files:
            raise InputError(f"{path} has no array {key!r} (has {', '.join(z.files)})")
        return np.asarray(z[key], dtype=np.float32)


def read_gt_map(path: str | Path) -> np.ndarray:
    """Read a stored disparity map by extension (``.pfm``, ``.png``, ``.npz``), raw values."""
    suffix = Path(path).suffix.lower()
    if suffix == ".pfm":
        return read_pfm(path)
    if suffix == ".npz":
        return read_npz_map(path)
    if suffix == ".png":
        return read_png_map(path)
    raise InputError(f"unsupported disparity file type {suffix!r}: {path}")

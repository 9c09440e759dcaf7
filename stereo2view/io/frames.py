"""Still images and frame folders through OpenImageIO.

Convention (see :mod:`stereo2view.types`): images in memory are ``(H, W, 3)`` float32 RGB.
Integer files are scaled to ``[0, 1]`` (8-bit / 255, 16-bit / 65535, other integer types by
their full range, as OIIO converts them); float files (EXR, float TIFF) keep their values.
Grey is expanded to 3 channels, alpha and extra channels are dropped. The sample type of the
file (``uint8``, ``uint16``, ``float16`` or ``float32``) is returned so the output can be
written back at the input bit depth.

JPS files (``.jps``) are JPEG files holding a side-by-side pair with the **right** eye on the
**left** half (cross-eyed order). :func:`read_image` returns them packed, as stored; split them
with ``split_packed(img, Layout.SBS, swap_eyes=True)`` (``detect_layout`` returns exactly that).
"""

from __future__ import annotations

import logging
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

from stereo2view.errors import InputError, OutputError
from stereo2view.io._atomic import atomic_target

from .._text import plural

log = logging.getLogger(__name__)

__all__ = [
    "EYE_TAG",
    "strip_eye_tag",
    "read_image",
    "write_image",
    "find_frames",
    "FrameSet",
    "image_extensions",
    "is_image_path",
    "JPS_SUFFIX",
]

JPS_SUFFIX = ".jps"

# OIIO base type -> the dtype we report and write back.
_READ_DTYPES: dict[str, np.dtype] = {
    "uint8": np.dtype(np.uint8),
    "uint16": np.dtype(np.uint16),
    "half": np.dtype(np.float16),
    "float": np.dtype(np.float32),
}
# Formats that store integers only: float data goes to the widest integer type they hold.
_INT16_ONLY = {".png", ".ppm", ".pgm", ".pnm", ".sgi", ".rgb", ".psd", ".jp2", ".j2k"}
_INT8_ONLY = {".jpg", ".jpeg", ".jpe", ".jfif", ".jps", ".bmp", ".gif", ".webp", ".tga", ".ico"}
_WRITE_TYPES = {
    np.dtype(np.uint8): oiio.UINT8,
    np.dtype(np.uint16): oiio.UINT16,
    np.dtype(np.float16): oiio.HALF,
    np.dtype(np.float32): oiio.FLOAT,
}


@lru_cache(maxsize=1)
def image_extensions() -> frozenset[str]:
    """Lower-case suffixes (``".png"``...) OIIO can read here, plus ``.jps``."""
    exts = {JPS_SUFFIX}
    for entry in str(oiio.get_string_attribute("extension_list")).split(";"):
        _, _, names = entry.partition(":")
        exts.update("." + n.strip().lower() for n in names.split(",") if n.strip())
    exts -= {".null", ".nul", ".term", ".zfile"}  # OIIO pseudo formats
    return frozenset(exts)


def is_image_path(path: str | os.PathLike[str]) -> bool:
    """True if ``path`` has an image suffix OIIO reads (case-insensitive)."""
    return Path(path).suffix.lower() in image_extensions()


def _oiio_error(obj: object | None = None) -> str:
    msg = ""
    if obj is not None and hasattr(obj, "geterror"):
        msg = obj.geterror()
    msg = msg or oiio.geterror()
    return " ".join(str(msg).split()) or "unknown error"


def _to_rgb(pixels: np.ndarray, channel_names: tuple[str, ...]) -> np.ndarray:
    """``(H, W, C)`` any channels -> ``(H, W, 3)``: grey expanded, alpha/extra channels dropped."""
    names = [n.split(".")[-1].upper() for n in channel_names]
    c = pixels.shape[2]
    if all(k in names for k in "RGB"):
        idx = [names.index(k) for k in "RGB"]
        return pixels[:, :, idx]
    if c in (1, 2) or (c >= 1 and names and names[0] == "Y"):
        return np.repeat(pixels[:, :, :1], 3, axis=2)  # grey (+alpha)
    if c >= 3:
        return pixels[:, :, :3]
    raise InputError(f"unsupported channel layout {channel_names}")


def is_grey(path: str | os.PathLike[str]) -> bool:
    """Whether an image file stores grey (one channel, grey + alpha, or a ``Y`` channel first
    without RGB); reads the header only. Unreadable files: ``False``."""
    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        oiio.geterror()
        return False
    try:
        names = [n.split(".")[-1].upper() for n in inp.spec().channelnames]
    finally:
        inp.close()
    return not all(k in names for k in "RGB") and (len(names) in (1, 2) or names[:1] == ["Y"])


_warned_nonfinite = False  # one warning a process; the other files at debug level


def _finite(img: np.ndarray, path: Path) -> np.ndarray:
    """``img`` with NaN samples as 0 and infinite ones as the image's largest / smallest finite
    value (float files can hold them; every stage downstream needs numbers); the first such file
    of the process is a warning (file and count), the others are logged at debug level."""
    bad = ~np.isfinite(img)
    n = int(bad.sum())
    if not n:
        return img
    ok = img[~bad]
    hi, lo = (float(ok.max()), float(ok.min())) if ok.size else (0.0, 0.0)
    global _warned_nonfinite
    log.log(
        logging.DEBUG if _warned_nonfinite else logging.WARNING,
        "%s: %d NaN or infinite sample(s) read as finite values%s",
        path.name,
        n,
        "" if _warned_nonfinite else " (other such files: --debug)",
    )
    _warned_nonfinite = True
    return np.nan_to_num(img, nan=0.0, posinf=hi, neginf=min(lo, 0.0))


def read_image(path: str | os.PathLike[str]) -> tuple[np.ndarray, np.dtype]:
    """Read an image file as ``(H, W, 3)`` float32 RGB; returns ``(image, source_dtype)``.

    ``source_dtype`` is ``uint8``, ``uint16``, ``float16`` or ``float32`` (other integer files,
    e.g. 32-bit, report ``float32`` and are scaled to ``[0, 1]`` by OIIO). Only the first
    subimage / mip level is read. ``.jps`` files come back packed (see the module docstring).
    Non-finite samples of float files are read as finite values (:func:`_finite`). Raises
    ``InputError`` (one line) when the file is missing or unreadable.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(f"image not found: {p}")
    config = oiio.ImageSpec()
    config.attribute("oiio:UnassociatedAlpha", 1)  # keep colour as stored; OIIO would premultiply
    inp = oiio.ImageInput.open(str(p), config)
    if inp is None:
        raise InputError(f"cannot read image {p}: {_oiio_error()}")
    try:
        spec = inp.spec()
        pixels = inp.read_image(0, 0, 0, spec.nchannels, "float")
        if pixels is None or not isinstance(pixels, np.ndarray):
            raise InputError(f"cannot read image {p}: {_oiio_error(inp)}")
        base = str(spec.format).lower()
    finally:
        inp.close()
    if pixels.ndim == 2:
        pixels = pixels[:, :, None]  # (H, W, 1)
    img = np.ascontiguousarray(_to_rgb(pixels, tuple(spec.channelnames)), dtype=np.float32)
    dtype = _READ_DTYPES.get(base, np.dtype(np.float32))
    if dtype.kind == "f":
        img = _finite(img, p)
    log.debug("read %s: %dx%d, %d channel(s), %s", p.name, spec.width, spec.height, spec.nchannels, base)
    return img, dtype


def _quantise(img: np.ndarray, dtype: np.dtype) -> np.ndarray:
    """float [0, 1] -> ``dtype`` samples (integers clipped and rounded; floats cast)."""
    if dtype.kind == "u":
        top = np.iinfo(dtype).max
        return (np.clip(np.nan_to_num(img, nan=0.0), 0.0, 1.0) * top + 0.5).astype(dtype)
    return img.astype(dtype)


def write_image(
    path: str | os.PathLike[str],
    img: np.ndarray,
    dtype: np.dtype | type = np.uint8,
    attrs: Mapping[str, str | int | float] | None = None,
) -> None:
    """Write ``img`` to ``path`` in the format its extension names (PNG, JPEG, TIFF, EXR, DPX...).

    ``img``: ``(H, W, 3)`` (or ``(H, W)`` / ``(H, W, C)`` with ``C`` in 1..4) float values, in
    ``[0, 1]`` for integer outputs (clipped, rounded; NaN -> 0). ``dtype``: sample type to store,
    ``uint8``, ``uint16``, ``float16`` or ``float32``; a format that cannot hold it (e.g. 16-bit
    JPEG, float PNG) gets the widest integer type it holds (``uint8`` for JPEG/BMP/WebP...,
    ``uint16`` for PNG/PNM...). ``attrs``: extra header attributes.
    Written to a hidden temporary file in the same folder and renamed, so an existing file is
    replaced only by a complete one. ``.jps`` is written as JPEG. Raises ``OutputError``.
    """
    p = Path(path)
    dt = np.dtype(dtype)
    if dt not in _WRITE_TYPES:
        raise OutputError(f"cannot write {dt} samples (use uint8, uint16, float16 or float32)")
    arr = np.asarray(img)
    if arr.ndim == 2:
        arr = arr[:, :, None]
    if arr.ndim != 3 or not 1 <= arr.shape[2] <= 4 or arr.shape[0] < 1 or arr.shape[1] < 1:
        raise OutputError(f"cannot write an image of shape {arr.shape} to {p}")
    ext = p.suffix.lower()
    if ext in _INT8_ONLY and dt != np.uint8 or ext in _INT16_ONLY and dt.kind == "f":
        stored = np.dtype(np.uint8) if ext in _INT8_ONLY else np.dtype(np.uint16)
        log.debug("%s cannot hold %s samples: writing %s", ext, dt, stored)
        dt = stored
    data = np.ascontiguousarray(_quantise(arr.astype(np.float32, copy=False), dt))
    h, w, c = data.shape
    spec = oiio.ImageSpec(w, h, c, _WRITE_TYPES[dt])
    if c in (2, 4):
        spec.attribute("oiio:UnassociatedAlpha", 1)  # our colour is not premultiplied
    if ext == ".png":  # zlib level 6 (the default) is ~3x slower for a few % smaller files
        spec.attribute("png:compressionLevel", 3)
    for key, value in (attrs or {}).items():
        spec.attribute(str(key), value)
    write_spec_atomic(p, spec, data, str(p) if p.suffix.lower() != JPS_SUFFIX else "jpeg")
    log.debug("wrote %s (%dx%d, %d ch, %s)", p, w, h, c, dt)


def write_spec_atomic(path: Path, spec: oiio.ImageSpec, data: np.ndarray, fmt: str) -> None:
    """Write ``data`` with OpenImageIO (format ``fmt``: a file name or format name) to a hidden
    temporary file beside ``path``, then rename it; raises ``OutputError``."""
    with atomic_target(path) as tmp:
        out = oiio.ImageOutput.create(fmt)
        if out is None:
            raise OutputError(f"cannot write {path}: {_oiio_error()}")
        try:
            if not out.open(str(tmp), spec) or not out.write_image(data):
                raise OutputError(f"cannot write {path}: {_oiio_error(out)}")
        finally:
            out.close()


# ---------------------------------------------------------------------------------------------
# Frame folders

_NUM_RE = re.compile(r"(\d+)")
#: An eye tag ending a file stem (``shot_L``, ``shot.right``, ``clip-l``): ``key`` and ``eye``.
EYE_TAG = re.compile(r"^(?P<key>.+?)[_.\- ](?P<eye>l|r|left|right)$", re.IGNORECASE)


def strip_eye_tag(stem: str) -> str:
    """``stem`` without a trailing eye tag (``movie_L`` -> ``movie``; ``L`` stays ``L``)."""
    m = EYE_TAG.match(stem)
    return m["key"] if m else stem


def natural_key(name: str) -> tuple:
    """Sort key that orders embedded numbers numerically (``f2`` before ``f10``)."""
    parts = _NUM_RE.split(name.lower())
    return tuple(int(s) if i % 2 else s for i, s in enumerate(parts))


@dataclass(frozen=True)
class FrameSet:
    """The frames of a folder, naturally sorted by frame number.

    ``kind``: ``"pairs"`` (one file per eye) or ``"packed"`` (both eyes in one file).
    ``items``: for pairs a list of ``(left_path, right_path)``; for packed a list of paths.
    ``names``: output stem per frame (the eye tag removed, e.g. ``shot_0001`` for
    ``shot_0001_L.png``). ``folder``: the folder searched.
    """

    kind: str
    items: list
    names: list[str]
    folder: Path

    def __len__(self) -> int:
        return len(self.items)


def _images_in(folder: Path) -> list[Path]:
    try:
        entries = list(folder.iterdir())
    except OSError as e:
        raise InputError(f"cannot list {folder}: {e.strerror or e}") from e
    files = [f for f in entries if f.is_file() and not f.name.startswith(".") and is_image_path(f)]
    return sorted(files, key=lambda f: natural_key(f.name))


def _pair_up(lefts: dict[str, Path], rights: dict[str, Path], where: Path) -> FrameSet:
    """Pair files with the same key; ``InputError`` naming the first unpaired file."""
    unpaired = sorted(
        [lefts[k] for k in lefts.keys() - rights.keys()] + [rights[k] for k in rights.keys() - lefts.keys()],
        key=lambda f: natural_key(f.name),
    )
    if unpaired:
        eye = "left" if unpaired[0] in lefts.values() else "right"
        raise InputError(
            f"{where}: {plural(len(unpaired), 'frame')} without a matching eye, first: {unpaired[0].name} "
            f"({eye} view has no {'right' if eye == 'left' else 'left'} counterpart)"
        )
    keys = sorted(lefts, key=natural_key)
    return FrameSet("pairs", [(lefts[k], rights[k]) for k in keys], list(keys), where)


def _folder_key(p: Path, use_numbers: bool) -> str:
    if use_numbers:
        return str(int(_NUM_RE.findall(p.stem)[-1]))
    return p.stem


def _subfolder(folder: Path, names: tuple[str, ...]) -> Path | None:
    for d in sorted(folder.iterdir()) if folder.is_dir() else ():
        if d.is_dir() and d.name.lower() in names:
            return d
    return None


def find_frames(folder: str | os.PathLike[str]) -> FrameSet:
    """Find the stereo frames in ``folder``; the first rule that applies wins.

    1. ``left/`` and ``right/`` subfolders (case-insensitive; also ``L/``, ``R/``): files are
       paired by their last number (``left/f_0001.png`` with ``right/f_0001.png`` or
       ``right/r0001.png``), or by identical stems when not every file has a number.
       ``names`` are the left stems.
    2. ``*_L.*``/``*_R.*`` (also ``-L``, ``.L``; case-insensitive), paired by the rest of the stem.
    3. ``*.left.*``/``*.right.*`` (also ``_left``, ``-left``).
    4. otherwise every image is a packed frame (``.jps`` included).

    Hidden files (starting with ``.``) and non-image files are ignored; in a paired folder,
    images without an eye tag are ignored with a warning. Raises ``InputError`` for a missing or
    empty folder and for unpaired frames (naming the first one).
    """
    root = Path(folder)
    if not root.is_dir():
        raise InputError(f"not a folder: {root}")

    ldir, rdir = _subfolder(root, ("left", "l")), _subfolder(root, ("right", "r"))
    if ldir is not None and rdir is not None:
        lf, rf = _images_in(ldir), _images_in(rdir)
        if not lf and not rf:
            raise InputError(f"no images in {ldir} or {rdir}")
        use_numbers = all(_NUM_RE.search(f.stem) for f in lf + rf)
        lefts = {_folder_key(f, use_numbers): f for f in lf}
        rights = {_folder_key(f, use_numbers): f for f in rf}
        if len(lefts) != len(lf) or len(rights) != len(rf):
            use_numbers = False
            lefts, rights = {f.stem: f for f in lf}, {f.stem: f for f in rf}
        fs = _pair_up(lefts, rights, root)
        # Name frames after the left files rather than the pairing key.
        return FrameSet("pairs", fs.items, [left.stem for left, _ in fs.items], root)

    files = _images_in(root)
    if not files:
        raise InputError(f"no images found in {root}")
    for short in (True, False):  # _L/_R tags first, then _left/_right
        lefts, rights = {}, {}
        others: list[Path] = []
        for f in files:
            m = EYE_TAG.match(f.stem)
            if m is None or (len(m["eye"]) == 1) != short:
                others.append(f)
                continue
            (lefts if m["eye"][0].lower() == "l" else rights)[m["key"]] = f
        if lefts or rights:
            if others:
                log.warning(
                    "%s: ignoring %s without an eye tag, e.g. %s",
                    root,
                    plural(len(others), "image"),
                    others[0].name,
                )
            return _pair_up(lefts, rights, root)
    return FrameSet("packed", list(files), [f.stem for f in files], root)

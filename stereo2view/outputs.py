"""Output planning (pure: paths, names and what goes where; nothing is written) and the sink protocol.

:func:`plan_outputs` decides every output of a run before the first frame, and fails there for an
impossible request: the streams (packed stereo ``sbs``/``hsbs``/``tab``/``htab``, a Looking
Glass ``quilt``, ``separate`` streams per view, ``frames`` folders per view), the EXR folder and
the preview folder. Names: ``<stem>_s2v<suffix><ext>`` for streams (``<stem>``: the input stem
without an eye tag, :func:`output_stem`), :func:`frame_name` ``<name>.<frame:06d>`` for frames of
sequences, EXRs and previews, :func:`~stereo2view.io.layouts.quilt_suffix` for quilts.
:class:`Sink` is the protocol every writer of :mod:`stereo2view.sinks` follows.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from types import TracebackType
from typing import Protocol

import cv2
import numpy as np

from .config import STEREO_PACKS, PipelineConfig
from .displays import QuiltSpec, compose_quilt, quilt_codec, quilt_spec
from .errors import OutputError, S2VError
from .io.frames import find_frames, image_extensions, strip_eye_tag
from .io.layouts import Layout, anaglyph, default_quilt_grid, pack_pair, quilt, quilt_suffix
from .io.source import SourceInfo
from .io.video import VIDEO_EXTENSIONS
from .types import Disparity, StereoPair, View

__all__ = [
    "Stream",
    "is_file_name",
    "OutputPlan",
    "plan_outputs",
    "output_stem",
    "frame_name",
    "FrameNames",
    "name_pattern",
    "check_writable",
    "input_image_ext",
    "Frame",
    "Sink",
]

_KEEP_VIDEO_EXT = (".mp4", ".mkv", ".mov", ".m4v")
_IMAGE_EXT_FOR = {".jps": ".png"}  # formats with a packing convention of their own -> neutral

Compose = Callable[[Sequence[View]], np.ndarray]


def frame_name(name: str, frame: int) -> str:
    """Name of one frame's file without extension: ``<name>.<frame:06d>`` (source frame number)."""
    return f"{name}.{frame:06d}"


#: A frame name that ends in a frame number: ``sh010.1001`` -> ("sh010", ".", "1001").
_NUMBERED = re.compile(r"^(?P<prefix>.*?)(?P<sep>[._-]?)(?P<digits>\d+)$")
_HASHES = re.compile(r"#+")
_PRINTF = re.compile(r"%0?(\d*)d")


def name_pattern(text: str) -> str:
    """``--name PATTERN`` as a printf pattern with exactly one frame number: ``shot.####`` ->
    ``shot.%04d``; ``shot.%04d`` stays. ``S2VError`` for none or several placeholders."""
    pattern = _HASHES.sub(lambda m: f"%0{len(m.group())}d", text.replace("%%", "\0"))
    if len(_PRINTF.findall(pattern)) != 1 or pattern.count("%") != 1 or "/" in pattern:
        raise S2VError(
            f"--name {text!r}: give one frame-number placeholder such as %04d or #### "
            "(and no folder), e.g. --name sh010_disparity.%04d"
        )
    return pattern.replace("\0", "%%")


@dataclass(frozen=True)
class FrameNames:
    """How the per-frame files of a run are named (views as image sequences, EXRs, previews).

    The rule: a frame-folder input keeps its plates' names and frame numbers (``sh010.1001.png``
    gives views ``sh010.1001.png`` and EXRs ``sh010_disparity.1001.exr``); any other input
    numbers frames by their 0-based source frame number plus ``offset`` (``--frame-offset``),
    ``<stem>.<number:06d>``. ``pattern`` (``--name``, printf form) replaces the name, its
    placeholder getting the frame's number (the plate's, else the offset source number).
    Selection position ``p``: the ``p``-th converted frame.
    """

    stem: str
    start: int = 0
    step: int = 1
    offset: int = 0
    plates: tuple[str, ...] | None = None  # frame-folder inputs: the input frame names
    pattern: str | None = None
    exr_tag: str = "_disparity"

    def _plate(self, p: int) -> re.Match[str] | None:
        return _NUMBERED.match(self.plates[p]) if self.plates is not None else None

    def number(self, p: int) -> int:
        """The frame number of position ``p``: the plate's, else ``offset + source frame``."""
        m = self._plate(p)
        return int(m["digits"]) if m else self.offset + self.start + p * self.step

    def _name(self, p: int, tag: str) -> str:
        if self.pattern is not None:
            return self.pattern % self.number(p)
        if self.plates is not None:
            m = self._plate(p)
            return f"{m['prefix']}{tag}{m['sep']}{m['digits']}" if m else f"{self.plates[p]}{tag}"
        return frame_name(self.stem, self.number(p))

    def view(self, p: int) -> str:
        """A view frame's name (inside its own sequence folder): the plate's own name."""
        return self._name(p, "")

    def exr(self, p: int) -> str:
        """An EXR's name: ``<plate prefix>_disparity<sep><number>`` for plates."""
        return self._name(p, self.exr_tag)

    def preview(self, p: int) -> str:
        """A preview's name (``.<kind>.png`` follows): the view frame's name."""
        return self._name(p, "")

    def example(self, tag: str = "") -> str:
        """The first name, for logs."""
        return self._name(0, tag)


def check_writable(path: Path) -> None:
    """``OutputError`` in plain words unless ``path`` (a folder to write into, existing or to
    be created) can be written: the nearest existing folder above it must be a writable folder."""
    path = Path(path).absolute()
    anc = path
    while not anc.exists() and anc != anc.parent:
        anc = anc.parent
    if not anc.is_dir():
        raise OutputError(f"cannot write into {path}: {anc} is a file, not a folder")
    if not os.access(anc, os.W_OK | os.X_OK):
        raise OutputError(f"cannot write into {path}: {anc} is read-only")


def output_stem(info: SourceInfo) -> str:
    """Stem naming the outputs: the input stem, without an eye tag for left/right inputs."""
    if info.kind in ("pair", "two_videos"):
        return strip_eye_tag(info.input_stem)
    return info.input_stem


@dataclass(frozen=True)
class Stream:
    """One output stream: ``compose(views) -> image`` written as a video file, a single image or
    an image sequence folder at ``path``."""

    path: Path
    kind: str  # "video" | "image" | "sequence"
    compose: Compose
    label: str
    codec: str | None = None  # video encoder; None = the container's default
    stereo: str | None = None  # packed stereo layout (sbs/hsbs/tab/htab): tagged in the file

    def frame_size(self, info: SourceInfo, n_views: int) -> tuple[int, int]:
        """Output frame ``(width, height)``, from a blank composition."""
        h, w = info.eye_height, info.eye_width
        blank = View(np.zeros((h, w, 3), np.float32), np.zeros((h, w), bool), 0.0)
        img = self.compose([blank] * max(n_views, 1))
        return img.shape[1], img.shape[0]


@dataclass(frozen=True)
class OutputPlan:
    """Resolved outputs of a run: the streams, the EXR folder and name, the effective pack."""

    pack: str
    streams: tuple[Stream, ...]
    exr_dir: Path | None
    exr_name: str
    image_ext: str
    image_dtype: np.dtype
    frame_names: tuple[str, ...] | None = None  # names of image-sequence frames (frame inputs)
    names: FrameNames | None = None  # per-frame file names (views, EXRs, previews)
    grey: bool = False  # image outputs of a grey input: written with one channel
    preview_dir: Path | None = None  # --preview PNGs
    render_size: tuple[int, int] | None = None  # (w, h) views are synthesized at (display quilts)

    @property
    def paths(self) -> tuple[Path, ...]:
        out = tuple(s.path for s in self.streams)
        out += (self.exr_dir,) if self.exr_dir is not None else ()
        return out + ((self.preview_dir,) if self.preview_dir is not None else ())


def _resolve_pack(pack: str, n_views: int, info: SourceInfo) -> str:
    """``auto`` -> the input's packing for two views, a quilt for 3+, one stream for one view."""
    if pack != "auto":
        return pack
    if n_views == 0:
        return "none"
    if n_views == 2:
        return info.layout.value if info.layout is not None else "separate"
    return "separate" if n_views == 1 else "quilt"


def is_file_name(path: Path, folder: bool = False) -> bool:
    """``-o`` names a file (known media extension, not an existing folder, no trailing slash:
    ``folder``), else a folder."""
    if folder:
        return False
    return not path.is_dir() and path.suffix.lower() in VIDEO_EXTENSIONS | image_extensions()


def input_image_ext(cfg: PipelineConfig, info: SourceInfo) -> str:
    """Extension of the input images (to write frames back in the same format)."""
    first = Path(cfg.input.paths[0])
    if info.kind == "frames":
        items = find_frames(first).items
        if items:
            first = Path(items[0][0] if isinstance(items[0], tuple) else items[0])
    ext = first.suffix.lower() or ".png"
    return _IMAGE_EXT_FOR.get(ext, ext)


def _unsqueeze(img: np.ndarray, layout: Layout | None) -> np.ndarray:
    """A view of a half-packed input at its displayed size (twice as wide for HSBS, tall for HTAB)."""
    if layout is None:
        return img
    h, w = img.shape[:2]
    size = (2 * w, h) if layout.horizontal else (w, 2 * h)  # cv2 size is (W, H)
    out = cv2.resize(img, size, interpolation=cv2.INTER_LINEAR)
    return out[:, :, None] if out.ndim == 2 else out


def _video_ext(path: Path) -> str:
    ext = Path(path).suffix.lower()
    return ext if ext in _KEEP_VIDEO_EXT else ".mkv"


def _display_quilt(cfg: PipelineConfig, info: SourceInfo, n: int) -> QuiltSpec | None:
    """The display quilt of ``--quilt`` / ``--quilt-size`` (``None``: the full-size legacy quilt)."""
    o = cfg.output
    if o.quilt is None and o.quilt_size is None:
        return None
    half = info.layout if info.layout is not None and info.layout.half else None
    sw = info.eye_width * (2 if half is not None and half.horizontal else 1)  # displayed size
    sh = info.eye_height * (2 if half is not None and not half.horizontal else 1)
    return quilt_spec(n, (sw, sh), o.quilt, o.quilt_grid, o.quilt_size, o.quilt_fit)


def _codec_for(kind: str, render_size: tuple[int, int] | None, compose: Compose) -> str | None:
    """Display quilt videos get the encoder that can carry their size (:func:`quilt_codec`)."""
    if kind != "video" or render_size is None:
        return None
    w, h = render_size
    q = compose([View(np.zeros((h, w, 3), np.float32), np.zeros((h, w), bool), 0.0)])
    return quilt_codec(q.shape[1], q.shape[0])


def _stream_specs(cfg: PipelineConfig, info: SourceInfo, pack: str) -> list[tuple[str, Compose, str]]:
    """``(name suffix, compose, label)`` of each stream ``pack`` asks for (display quilts:
    :func:`_display_quilt`)."""
    positions = cfg.views.positions
    n = len(positions)
    # Half-packed inputs (HSBS/HTAB) give squeezed views: packed back into the same half layout
    # they are only concatenated; every other output gets them at their displayed size.
    squeezed = info.layout if info.layout is not None and info.layout.half else None
    show = partial(_unsqueeze, layout=squeezed)
    if pack in STEREO_PACKS:
        if n != 2:
            raise S2VError(f"--pack {pack} needs exactly two view positions, got {n}")
        if squeezed is not None and pack == squeezed.value:
            axis = 1 if squeezed.horizontal else 0
            compose: Compose = lambda vs: np.concatenate([vs[0].image, vs[1].image], axis=axis)  # noqa: E731
        else:
            compose = lambda vs: pack_pair(show(vs[0].image), show(vs[1].image), pack)  # noqa: E731
        return [(f"_{pack}", compose, pack)]
    if pack == "anaglyph":
        if n != 2:
            raise S2VError(f"--pack anaglyph needs exactly two view positions, got {n}")
        return [
            (
                "_anaglyph",
                lambda vs: anaglyph(show(vs[0].image), show(vs[1].image)),
                "red-cyan anaglyph (Dubois)",
            )
        ]
    if pack == "quilt" and (qspec := _display_quilt(cfg, info, n)) is not None:
        rw, rh = qspec.render_size
        label = (
            f"quilt {qspec.cols}x{qspec.rows} at {qspec.width}x{qspec.height}, views {rw}x{rh} ({qspec.fit})"
        )
        return [(qspec.suffix, lambda vs: compose_quilt([v.image for v in vs], qspec), label)]
    if pack == "quilt":
        cols, rows = cfg.output.quilt_grid or default_quilt_grid(n)
        if cols * rows < n:
            raise S2VError(f"{n} views do not fit a {cols}x{rows} quilt (--quilt-grid)")
        h, w = show(np.zeros((info.eye_height, info.eye_width, 1), np.float32)).shape[:2]
        return [
            (
                quilt_suffix(cols, rows, w, h),
                lambda vs: quilt([show(v.image) for v in vs], cols, rows)[0],
                f"quilt {cols}x{rows}",
            )
        ]
    if pack in ("separate", "frames"):
        digits = len(str(n - 1))

        def view(k: int) -> Compose:
            return lambda vs: show(vs[k].image)

        def suffix(i: int, p: float) -> str:
            # Separate left/right inputs give views named like their eyes: L and R for the
            # positions 0 and 1, the position for the others (a packed input: view numbers).
            if info.layout is not None:
                return f"_view{i:0{digits}d}"
            return {0.0: "_L", 1.0: "_R"}.get(p, f"_p{p:g}")

        return [(suffix(i, p), view(i), f"view {i} (position {p:g})") for i, p in enumerate(positions)]
    return []


def _file_kind(cfg: PipelineConfig, info: SourceInfo, pack: str, image_ext: str) -> tuple[str, str, np.dtype]:
    """``(kind, extension, sample type)`` of the stream files: videos for video sources (but
    ``frames``), one image for single-frame sources, else image sequences in the input format."""
    is_video = info.kind in ("video", "two_videos")
    if is_video and pack != "frames":
        return "video", _video_ext(cfg.input.paths[0]), np.dtype(np.uint8)
    if info.kind in ("pair", "packed_image"):
        return "image", image_ext, np.dtype(info.dtype)
    if is_video:
        return "sequence", ".png", np.dtype(np.uint8)
    return "sequence", image_ext, np.dtype(info.dtype)


def _wrong_file_name(out: Path, n_specs: int, kind: str) -> S2VError:
    if n_specs > 1:
        what = f"{n_specs} files"
    elif n_specs == 0:
        what = "EXRs only"
    elif kind == "sequence":
        what = "an image sequence"
    else:
        what = "a video" if kind == "video" else "an image"
    wanted = "a folder" if n_specs != 1 or kind == "sequence" else "a matching file name"
    return OutputError(f"-o {out}: this run writes {what}: give {wanted}")


def plan_outputs(cfg: PipelineConfig, info: SourceInfo, image_ext: str = ".png") -> OutputPlan:
    """Decide every output path for ``cfg`` and a source described by ``info``; writes nothing.

    Raises ``S2VError`` for impossible requests (``-o file.mkv`` for several outputs, a file
    name of the wrong kind).
    """
    pack = _resolve_pack(cfg.output.pack, len(cfg.views.positions), info)
    stem = output_stem(info)
    base = f"{stem}_s2v"
    is_video = info.kind in ("video", "two_videos")
    specs = _stream_specs(cfg, info, pack)
    qspec = _display_quilt(cfg, info, len(cfg.views.positions)) if pack == "quilt" else None
    render_size = qspec.render_size if qspec is not None else None
    kind, ext, dtype = _file_kind(cfg, info, pack, image_ext)
    stereo = pack if pack in STEREO_PACKS else None
    exports = cfg.output.export
    out = cfg.output.path
    beside_input = Path(cfg.input.paths[0]).absolute().parent
    if out is not None and is_file_name(out, cfg.output.path_is_folder):
        wanted = VIDEO_EXTENSIONS if kind == "video" else image_extensions()
        if len(specs) != 1 or kind == "sequence" or out.suffix.lower() not in wanted:
            raise _wrong_file_name(out, len(specs), kind)
        streams = [
            Stream(out, kind, specs[0][1], specs[0][2], _codec_for(kind, render_size, specs[0][1]), stereo)
        ]
        folder, exr_name = out.parent, out.stem
        preview_dir = out.parent / f"{out.stem}_preview"  # a folder of its own beside the file
    else:
        folder = (
            out
            if out is not None
            else (beside_input if len(specs) == 1 and not exports else beside_input / base)
        )
        exr_name = stem
        streams = [
            Stream(
                folder / (f"{base}{suffix}" if kind == "sequence" else f"{base}{suffix}{ext}"),
                kind,
                c,
                label,
                _codec_for(kind, render_size, c),
                stereo,
            )
            for suffix, c, label in specs
        ]
        # "preview/" inside an output folder; next to the input a folder of its own.
        preview_dir = (
            folder / f"{base}_preview" if out is None and folder == beside_input else folder / "preview"
        )
    for folder_to_write in {
        *(s.path if s.kind == "sequence" else s.path.parent for s in streams),
        *([folder] if exports else []),
        *([preview_dir] if cfg.output.preview else []),
    }:
        check_writable(folder_to_write)
    names = FrameNames(
        exr_name,
        info.start,
        info.step,
        cfg.output.frame_offset,
        tuple(info.frame_names) if info.kind == "frames" and info.frame_names else None,
        cfg.output.name,
        "_disparity" if not exports or "disparity" in exports else f"_{exports[0]}",
    )
    return OutputPlan(
        pack=pack,
        streams=tuple(streams),
        names=names,
        grey=info.grey and kind in ("image", "sequence") and pack != "anaglyph",
        exr_dir=folder if exports else None,
        exr_name=exr_name,
        image_ext=ext,
        image_dtype=dtype,
        frame_names=tuple(info.frame_names) if info.frame_names and not is_video else None,
        preview_dir=preview_dir if cfg.output.preview else None,
        render_size=render_size,
    )


# ---------------------------------------------------------------------------------------------
# The sink protocol


@dataclass(frozen=True)
class Frame:
    """What one converted frame gives the sinks: the pair, its disparity and the views."""

    pair: StereoPair
    disparity: Disparity
    views: Sequence[View]


class Sink(Protocol):
    """An open output of a run (:mod:`stereo2view.sinks`).

    ``stage``: the timing bucket of :attr:`~stereo2view.pipeline.RunResult.seconds` it counts
    in (``encode`` or ``export``). ``done(p)``: whether selection position ``p`` is already
    complete (kept from an interrupted run; sinks with nothing to resume say ``True``).
    ``write(p, frame)``: write position ``p``. As a context manager a clean exit finishes the
    output and an exception discards what is unfinished.
    """

    stage: str

    def __enter__(self) -> object: ...

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None: ...

    def done(self, p: int) -> bool: ...

    def write(self, p: int, frame: Frame) -> None: ...

"""One entry point for every stereo input: videos, frame folders, image pairs, packed images.

:func:`open_stereo_source` inspects the inputs (reading only headers and the first frame) and
returns a :class:`StereoSource`: an iterable of :class:`stereo2view.types.StereoPair` that decodes
one frame at a time, plus a :class:`SourceInfo` that describes it.

Convention: ``StereoPair.left``/``right`` are ``(eye_height, eye_width, 3)`` float32 RGB at the
*stored* resolution. For half layouts (``HSBS``/``HTAB``) the eyes are the squeezed halves (not
unsqueezed), so disparities computed on them are in stored pixels. ``StereoPair.index`` is the
source frame number (0-based, before selection) and ``time`` the presentation time (s) for video;
``repeated`` marks a video frame that could not be decoded, given as the previous good pair
(``on_bad_frame="repeat"``; :class:`stereo2view.io.video.VideoReader`).
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from types import TracebackType

import numpy as np

from stereo2view.errors import InputError
from stereo2view.io.frames import JPS_SUFFIX, FrameSet, find_frames, is_grey, is_image_path, read_image
from stereo2view.io.layouts import Layout, detect_layout_source, layout_from_tags, split_packed
from stereo2view.io.video import VideoFrame, VideoReader, is_video_path, to_float_rgb
from stereo2view.types import StereoPair

log = logging.getLogger(__name__)

__all__ = ["open_stereo_source", "StereoSource", "SourceInfo", "PairMaker", "SOURCE_KINDS"]

SOURCE_KINDS = ("video", "two_videos", "frames", "pair", "packed_image")


@dataclass(frozen=True)
class SourceInfo:
    """What a :class:`StereoSource` yields.

    * ``kind``: one of ``video``, ``two_videos``, ``frames``, ``pair``, ``packed_image``.
    * ``eye_width``/``eye_height``: size of each yielded view, px (stored size, see module doc).
    * ``fps``: the source frame rate (``Fraction``) for videos, else ``None``. With ``step > 1``
      the selected frames play at :attr:`output_fps`.
    * ``frame_count``: frames after selection; for video it rests on the container's count or
      duration and may be off by one or two (``None`` when unknown).
    * ``layout``: the packed layout used (``None`` for separate left/right inputs);
      ``swap_eyes``: whether the first half / first input was taken as the right eye.
    * ``dtype``: source sample type (``uint8``, ``uint16``, ``float16``, ``float32``).
    * ``audio_source``: the file whose first audio stream belongs with the output, or ``None``.
    * ``frame_names``: output stem per selected frame (frame folders and images), else ``None``.
    * ``input_stem``: a stem naming the input (file stem, or folder name).
    * ``metadata``: string tags of the source (video container/stream tags; ``{}`` for images).
    * ``start``/``step``: the selection, in source frames.
    * ``paths``: the input paths as given; ``frame_paths``: for frame folders and images, the
      left (or packed) file of each selected frame, else ``None``.
    * ``layout_source``: where the layout came from (``"filename tag"``, ``"stream metadata"``,
      ``"aspect ratio"`` (a guess), ``"--layout"``, ...; ``""`` for separate eyes).
    * ``color_tags``: the video's colour description (:func:`stereo2view.io.video.color_tags`),
      ``sample_aspect``: its sample aspect ratio when not square; kept by video outputs.
    * ``grey``: the (first) image files store grey; image outputs then keep one channel.
    * ``width``/``height``: aliases of ``eye_width``/``eye_height``.
    """

    kind: str
    eye_width: int
    eye_height: int
    fps: Fraction | None
    frame_count: int | None
    layout: Layout | None
    swap_eyes: bool
    dtype: np.dtype
    audio_source: Path | None
    frame_names: list[str] | None
    input_stem: str
    metadata: dict[str, str] = field(default_factory=dict)
    start: int = 0
    step: int = 1
    paths: list[Path] = field(default_factory=list)
    frame_paths: list[Path] | None = None
    layout_source: str = ""
    color_tags: dict[str, int] = field(default_factory=dict)
    sample_aspect: Fraction | None = None
    grey: bool = False

    @property
    def width(self) -> int:
        """Width of each view, px (``eye_width``)."""
        return self.eye_width

    @property
    def height(self) -> int:
        """Height of each view, px (``eye_height``)."""
        return self.eye_height

    @property
    def output_fps(self) -> Fraction | None:
        """Frame rate of the selected frames, ``fps / step``."""
        return None if self.fps is None else self.fps / self.step

    @property
    def audio_start(self) -> float:
        """Where the selection starts in the source, s (for ``VideoWriter(audio_start=...)``)."""
        return 0.0 if not self.fps else float(self.start / self.fps)


PairMaker = Callable[[], StereoPair]  # a decoded frame: makes its float32 pair when called


def _ready(pair: StereoPair) -> PairMaker:
    return lambda: pair


class StereoSource:
    """Iterable of :class:`StereoPair` over the selected frames; a context manager.

    Frames are decoded one at a time as the iteration advances (memory is flat in the frame
    count). Iterating again restarts from the first selected frame. ``close()`` releases files.
    ``iterate``: a fresh iterator over the selected frames, each a pair or (a source that decodes
    to integers first) a :data:`PairMaker` that converts its decoded frame (:meth:`decoded`).
    """

    def __init__(
        self,
        info: SourceInfo,
        iterate: Callable[[], Iterator[StereoPair | PairMaker]],
        closers: Sequence[Callable[[], None]] = (),
    ) -> None:
        self.info = info
        self._iterate = iterate
        self._closers = list(closers)

    def __iter__(self) -> Iterator[StereoPair]:
        for make in self.decoded():
            yield make()

    def decoded(self) -> Iterator[PairMaker]:
        """The selected frames decoded but not converted yet: each item makes its pair when
        called. A reader running ahead of its consumer holds them in this form (an 8-bit 1080p
        SBS frame is 12 MB, its float32 pair 50 MB); a source that decodes to float32 gives its
        pairs ready-made."""
        for item in self._iterate():
            yield _ready(item) if isinstance(item, StereoPair) else item

    def __len__(self) -> int:
        """``info.frame_count``; raises ``TypeError`` when it is unknown."""
        if self.info.frame_count is None:
            raise TypeError("the frame count of this source is unknown")
        return self.info.frame_count

    def close(self) -> None:
        for close in self._closers:
            close()
        self._closers.clear()

    def __enter__(self) -> StereoSource:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


# ---------------------------------------------------------------------------------------------


def _selection(n: int, start: int, frames: int | None, step: int) -> range:
    r = range(start, n, step)
    return r if frames is None else r[:frames]


def _resolve_layout(
    path: Path, width: int, height: int, layout: str | Layout, swap_eyes: bool, metadata: dict | None
) -> tuple[Layout, bool, str]:
    """Layout, eye order and where the layout came from, for a packed input.

    ``layout="auto"``: :func:`~stereo2view.io.layouts.detect_layout_source`. An explicit layout
    keeps the file's own eye order (right first for ``.jps`` or an ``RL`` tag). ``swap_eyes``
    then flips the result.
    """
    source = "--layout"
    if _is_auto(layout):
        lay, swap, source = detect_layout_source(path, width, height, metadata)
    else:
        try:
            lay = Layout(str(getattr(layout, "value", layout)).lower())
        except ValueError:
            names = ", ".join(["auto", *(m.value for m in Layout)])
            raise InputError(f"unknown layout {layout!r} (expected one of: {names})") from None
        tagged = layout_from_tags(path)
        swap = path.suffix.lower() == JPS_SUFFIX or (tagged is not None and tagged[1])
    return lay, swap != bool(swap_eyes), source


def _split(img: np.ndarray, layout: Layout, swap: bool, where: Path) -> tuple[np.ndarray, np.ndarray]:
    """Contiguous float32 eyes of a packed frame; an integer frame (as decoded) is split first
    and each eye converted (:func:`to_float_rgb`), so no float copy of the whole frame is made."""
    try:
        left, right = split_packed(img, layout, swap)
    except InputError as e:
        raise InputError(f"{where.name}: {e}") from None
    if img.dtype.kind == "u":
        return to_float_rgb(left), to_float_rgb(right)
    return np.ascontiguousarray(left), np.ascontiguousarray(right)


def _check_selection(start: int, frames: int | None, step: int) -> None:
    if start < 0:
        raise InputError(f"start frame must be >= 0, got {start}")
    if step < 1:
        raise InputError(f"frame step must be >= 1, got {step}")
    if frames is not None and frames < 1:
        raise InputError(f"frame count must be >= 1, got {frames}")


def _classify(inputs: Sequence[Path]) -> str:
    for p in inputs:
        if not p.exists():
            raise InputError(f"input not found: {p}")
    if len(inputs) == 1:
        p = inputs[0]
        if p.is_dir():
            return "frames"
        if is_video_path(p):
            return "video"
        if is_image_path(p):
            return "packed_image"
        raise InputError(f"unrecognised input type: {p.name} (expected a video, an image or a folder)")
    if len(inputs) == 2:
        if all(is_video_path(p) for p in inputs):
            return "two_videos"
        if all(is_image_path(p) for p in inputs):
            return "pair"
        raise InputError(
            f"two inputs must be two videos or two images, got {inputs[0].name} and {inputs[1].name}"
        )
    raise InputError(f"expected one or two inputs, got {len(inputs)}")


def open_stereo_source(
    inputs: Sequence[str | os.PathLike[str]],
    layout: str | Layout = "auto",
    swap_eyes: bool = False,
    start: int = 0,
    frames: int | None = None,
    step: int = 1,
    on_bad_frame: str = "stop",
) -> StereoSource:
    """Open stereo ``inputs`` as a stream of :class:`StereoPair`.

    ``inputs``: one packed video; two videos (left, right: same size, same frame count); a folder
    of frames (see :func:`stereo2view.io.frames.find_frames`); two images (left, right); or one
    packed image (``.jps`` is SBS right-eye-first). ``layout``: ``"auto"`` (tag, metadata, then
    aspect ratio: :func:`stereo2view.io.layouts.detect_layout`) or a :class:`Layout` value, used
    for packed inputs. ``swap_eyes``: exchange left and right (after the layout's own eye order).
    ``start``/``frames``/``step``: select source frames ``start, start + step, ...`` (at most
    ``frames``). ``on_bad_frame``: ``stop`` or ``repeat``, for video frames that cannot be
    decoded and truncated video streams (:class:`~stereo2view.io.video.VideoReader`; with two
    videos a bad frame of either eye repeats the previous pair of both). Raises ``InputError`` for
    missing/unreadable inputs, mismatched eyes, a bad video frame under ``stop``, or an empty
    selection.
    """
    paths = [Path(p) for p in inputs]
    _check_selection(start, frames, step)
    kind = _classify(paths)
    if kind == "video":
        return _open_video(paths[0], layout, swap_eyes, start, frames, step, on_bad_frame)
    if kind == "two_videos":
        return _open_two_videos(paths[0], paths[1], swap_eyes, start, frames, step, on_bad_frame)
    if kind == "frames":
        return _open_folder(paths[0], layout, swap_eyes, start, frames, step)
    if kind == "pair":
        return _open_single(kind, (paths[0], paths[1]), layout, swap_eyes, start, frames)
    return _open_single(kind, paths[0], layout, swap_eyes, start, frames)


def _video_count(reader: VideoReader, start: int, frames: int | None, step: int) -> int | None:
    if reader.frame_count is None:
        return frames
    n = len(_selection(reader.frame_count, start, frames, step))
    if n == 0:
        raise InputError(
            f"{reader.path.name}: start frame {start} is past the end (~{reader.frame_count} frames)"
        )
    return n


def _open_video(
    path: Path,
    layout: str | Layout,
    swap_eyes: bool,
    start: int,
    frames: int | None,
    step: int,
    on_bad_frame: str = "stop",
) -> StereoSource:
    reader = VideoReader(path, on_bad_frame)
    lay, swap, lay_source = _resolve_layout(
        path, reader.width, reader.height, layout, swap_eyes, reader.metadata
    )
    if (reader.width if lay.horizontal else reader.height) % 2:
        raise InputError(
            f"{path.name}: {lay.value} frame {reader.width}x{reader.height} has an odd split size"
        )
    ew, eh = (reader.width // 2, reader.height) if lay.horizontal else (reader.width, reader.height // 2)
    info = SourceInfo(
        kind="video",
        eye_width=ew,
        eye_height=eh,
        fps=reader.fps,
        frame_count=_video_count(reader, start, frames, step),
        layout=lay,
        swap_eyes=swap,
        dtype=reader.dtype,
        audio_source=path if reader.has_audio else None,
        frame_names=None,
        input_stem=path.stem,
        metadata=dict(reader.metadata),
        start=start,
        step=step,
        paths=[path],
        layout_source=lay_source,
        color_tags=reader.color_tags,
        sample_aspect=reader.sample_aspect,
    )
    log.debug(
        "%s: %s video %dx%d, eyes %dx%d, %s fps",
        path.name,
        lay.value,
        reader.width,
        reader.height,
        ew,
        eh,
        reader.fps,
    )

    def pair_of(fr: VideoFrame) -> StereoPair:
        left, right = _split(fr.image, lay, swap, path)
        return StereoPair(left, right, index=fr.index, dtype=reader.dtype, time=fr.time, repeated=fr.repeated)

    def iterate() -> Iterator[PairMaker]:  # converted when called: see StereoSource.decoded
        for fr in reader.frames(start, frames, step, as_float=False):
            yield functools.partial(pair_of, fr)

    return StereoSource(info, iterate, [reader.close])


def _open_two_videos(
    lpath: Path,
    rpath: Path,
    swap_eyes: bool,
    start: int,
    frames: int | None,
    step: int,
    on_bad_frame: str = "stop",
) -> StereoSource:
    if swap_eyes:
        lpath, rpath = rpath, lpath
    lr, rr = VideoReader(lpath, on_bad_frame), VideoReader(rpath, on_bad_frame)
    if (lr.width, lr.height) != (rr.width, rr.height):
        raise InputError(
            f"left and right videos differ in size: {lpath.name} {lr.width}x{lr.height}, "
            f"{rpath.name} {rr.width}x{rr.height}"
        )
    # Counts estimated from a duration may be off by one; the iteration catches real mismatches.
    slack = 0 if lr.frame_count_exact and rr.frame_count_exact else 1
    if (
        lr.frame_count is not None
        and rr.frame_count is not None
        and abs(lr.frame_count - rr.frame_count) > slack
    ):
        raise InputError(
            f"left and right videos differ in length: {lpath.name} {lr.frame_count} frames, "
            f"{rpath.name} {rr.frame_count} frames"
        )
    if lr.fps != rr.fps:
        log.warning(
            "left and right videos have different frame rates (%s, %s); using %s", lr.fps, rr.fps, lr.fps
        )
    audio = lpath if lr.has_audio else rpath if rr.has_audio else None
    info = SourceInfo(
        kind="two_videos",
        eye_width=lr.width,
        eye_height=lr.height,
        fps=lr.fps,
        frame_count=_video_count(lr, start, frames, step),
        layout=None,
        swap_eyes=bool(swap_eyes),
        dtype=max(lr.dtype, rr.dtype, key=lambda d: d.itemsize),
        audio_source=audio,
        frame_names=None,
        input_stem=lpath.stem,
        metadata=dict(lr.metadata),
        start=start,
        step=step,
        paths=[lpath, rpath],
        color_tags=lr.color_tags,
        sample_aspect=lr.sample_aspect,
    )

    def iterate() -> Iterator[StereoPair]:
        lit, rit = lr.frames(start, frames, step), rr.frames(start, frames, step)
        last: StereoPair | None = None
        try:
            while True:
                a, b = next(lit, None), next(rit, None)
                if a is None and b is None:
                    return
                if a is None or b is None:
                    longer, shorter = (rpath, lpath) if a is None else (lpath, rpath)
                    at = (b or a).index  # type: ignore[union-attr]
                    raise InputError(f"{shorter.name} ended before {longer.name} (at source frame {at})")
                if (a.repeated or b.repeated) and last is not None:  # both eyes of one moment
                    yield dataclasses.replace(last, index=a.index, time=a.time, repeated=True)
                    continue
                last = StereoPair(
                    a.image,
                    b.image,
                    index=a.index,
                    dtype=info.dtype,
                    time=a.time,
                    repeated=a.repeated or b.repeated,
                )
                yield last
        finally:
            lit.close()  # type: ignore[attr-defined]
            rit.close()  # type: ignore[attr-defined]

    return StereoSource(info, iterate, [lr.close, rr.close])


def _open_folder(
    folder: Path, layout: str | Layout, swap_eyes: bool, start: int, frames: int | None, step: int
) -> StereoSource:
    fs: FrameSet = find_frames(folder)
    sel = _selection(len(fs), start, frames, step)
    if len(sel) == 0:
        raise InputError(f"{folder}: start frame {start} is past the end ({len(fs)} frames)")
    return _open_stills(
        "frames",
        [fs.items[i] for i in sel],
        list(sel),
        [fs.names[i] for i in sel],
        fs.kind == "packed",
        layout,
        swap_eyes,
        folder,
        folder.name,
        start,
        step,
    )


def _open_single(
    kind: str,
    item: Path | tuple[Path, Path],
    layout: str | Layout,
    swap_eyes: bool,
    start: int,
    frames: int | None,
) -> StereoSource:
    if start > 0:
        raise InputError(f"start frame {start} is past the end of a single-image input")
    first = item[0] if isinstance(item, tuple) else item
    return _open_stills(
        kind, [item], [0], [first.stem], kind == "packed_image", layout, swap_eyes, None, first.stem, 0, 1
    )


def _open_stills(
    kind: str,
    items: list,
    indices: list[int],
    names: list[str],
    packed: bool,
    layout: str | Layout,
    swap_eyes: bool,
    folder: Path | None,
    input_stem: str,
    start: int,
    step: int,
) -> StereoSource:
    """Still images: ``items`` are packed paths (``packed``) or ``(left, right)`` path pairs.

    A packed sequence uses one layout, found on its first frame: the frame's filename tag, else the
    folder's tag, else ``.jps``/aspect ratio (:func:`_resolve_layout`).
    """
    lay: Layout | None = None
    lay_source = ""
    swap = bool(swap_eyes)
    first_packed: tuple[np.ndarray, np.dtype] | None = None
    if packed:
        first = Path(items[0])
        first_packed = read_image(first)
        h, w = first_packed[0].shape[:2]
        tagged = layout_from_tags(first) or (layout_from_tags(folder) if folder is not None else None)
        if _is_auto(layout) and tagged is not None:
            lay, swap, lay_source = tagged[0], tagged[1] != bool(swap_eyes), "filename tag"
        else:
            lay, swap, lay_source = _resolve_layout(first, w, h, layout, swap_eyes, None)

    def load(
        item: Path | tuple[Path, Path], decoded: tuple[np.ndarray, np.dtype] | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.dtype]:
        if packed:
            img, dt = decoded if decoded is not None else read_image(item)  # type: ignore[arg-type]
            left, right = _split(img, lay, swap, Path(item))  # type: ignore[arg-type]
            return left, right, dt
        lp, rp = item if not swap_eyes else (item[1], item[0])  # type: ignore[index, misc]
        left, ldt = read_image(lp)
        right, rdt = read_image(rp)
        if left.shape != right.shape:
            raise InputError(
                f"left and right views differ in size: {lp.name} {left.shape[1]}x{left.shape[0]}, "
                f"{rp.name} {right.shape[1]}x{right.shape[0]}"
            )
        return left, right, max(ldt, rdt, key=lambda d: d.itemsize)

    # The first frame is decoded now (size, dtype, a clear error early) and handed to the first
    # iteration, so a single still is read once.
    cache: list[tuple[np.ndarray, np.ndarray, np.dtype]] = [load(items[0], first_packed)]
    first_left, _, first_dtype = cache[0]
    eh, ew = first_left.shape[:2]
    if folder is not None:
        inputs = [folder]
    else:
        inputs = [Path(items[0])] if packed else [Path(items[0][0]), Path(items[0][1])]
    info = SourceInfo(
        kind=kind,
        eye_width=ew,
        eye_height=eh,
        fps=None,
        frame_count=len(items),
        layout=lay,
        swap_eyes=swap,
        dtype=first_dtype,
        audio_source=None,
        frame_names=list(names),
        input_stem=input_stem,
        metadata={},
        start=start,
        step=step,
        paths=inputs,
        frame_paths=[Path(it) if packed else Path(it[0]) for it in items],
        layout_source=lay_source,
        grey=all(is_grey(p) for p in ([items[0]] if packed else list(items[0]))),
    )
    log.debug(
        "%s: %s (%s), eyes %dx%d%s",
        input_stem,
        f"{len(items)} frame{'' if len(items) == 1 else 's'}",
        kind,
        ew,
        eh,
        f", {lay.value}" if lay else "",
    )

    def iterate() -> Iterator[StereoPair]:
        for k, (idx, item, name) in enumerate(zip(indices, items, names, strict=True)):
            left, right, dt = cache.pop() if k == 0 and cache else load(item)
            if left.shape[:2] != (eh, ew):
                raise InputError(
                    f"frame {name}: size {left.shape[1]}x{left.shape[0]} differs from the first "
                    f"frame's {ew}x{eh}"
                )
            yield StereoPair(left, right, index=idx, dtype=dt)

    return StereoSource(info, iterate)


def _is_auto(layout: str | Layout) -> bool:
    return str(getattr(layout, "value", layout)).lower() == "auto"

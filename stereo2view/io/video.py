"""Video decoding through PyAV (FFmpeg): :class:`VideoReader` (encoding: :mod:`.video_writer`).

Convention: frames in memory are ``(H, W, 3)`` float32 RGB in ``[0, 1]`` (8-bit sources / 255,
>8-bit sources decoded as 16-bit RGB / 65535). ``width``/``height`` are the coded frame size;
the sample aspect ratio is ignored (anamorphic files are not unsqueezed). Frames are numbered
0, 1, 2... in presentation order by their place in the stream: a frame the decoder could not give
keeps its number (see *Bad frames*); ``time`` is the presentation time in seconds.

Reading never seeks: a frame span (``start``, ``count``, ``step``) is selected by decoding and
skipping, which is exact for any file (including VFR and broken indexes) at the cost of decoding
the skipped frames. Memory stays flat in the frame count.

Bad frames: the stream is decoded packet by packet, so a corrupt packet does not end it. A frame
is *bad* when its packet fails to decode, when the decoder flags it corrupt, or when it never
comes out: the decoder outputs a later timestamp than that of a packet read before (decoder
output is in presentation order and each frame carries its packet's timestamp, so B-frame
reordering and variable frame rates are no gap; packets the container marks as discarded, outside
an edit list, are not expected). The stream is *truncated* when it has fewer packets than the
container's exact frame count (``frame_count_exact``). The reader's ``on_bad_frame`` policy
(:data:`stereo2view.io.BAD_FRAME_POLICIES`) decides: ``stop`` raises ``InputError`` naming the
frame and its time; ``repeat`` yields the previous good frame in its place (the first good one
for bad frames at the very start) with the bad frame's index and time and ``repeated=True``, and
logs a warning per frame; a truncated tail is filled the same way up to the announced count, with
one warning for the whole tail. Bad frames outside the selected span are not errors (only logged
at debug level). Errors the decoder conceals without flagging them (H.264 does for light damage)
cannot be seen here.
"""

from __future__ import annotations

import heapq
import itertools
import logging
import os
import struct
from collections.abc import Iterator
from fractions import Fraction
from pathlib import Path
from typing import NamedTuple

import av
import numpy as np

from stereo2view._text import plural
from stereo2view.errors import InputError
from stereo2view.io import BAD_FRAME_POLICIES
from stereo2view.io.mux import ffmpeg_message

log = logging.getLogger(__name__)

__all__ = ["VIDEO_EXTENSIONS", "VideoFrame", "VideoReader", "color_tags", "is_video_path", "to_float_rgb"]

VIDEO_EXTENSIONS = frozenset(
    {
        ".mp4",
        ".m4v",
        ".mkv",
        ".mk3d",
        ".mov",
        ".avi",
        ".webm",
        ".ts",
        ".m2ts",
        ".mts",
        ".mpg",
        ".mpeg",
        ".wmv",
        ".flv",
        ".3gp",
        ".ogv",
        ".vob",
    }
)

# AVStereo3D.type values (libavutil/stereo3d.h) found in frame side data, and the invert flag.
_STEREO3D_NAMES = {
    0: "2d",
    1: "side_by_side",
    2: "top_bottom",
    3: "frame_sequence",
    4: "checkerboard",
    5: "side_by_side_quincunx",
    6: "lines",
    7: "columns",
    8: "unspecified",
}
_STEREO3D_FLAG_INVERT = 1


def is_video_path(path: str | os.PathLike[str]) -> bool:
    """True if ``path`` has a video container suffix (case-insensitive)."""
    return Path(path).suffix.lower() in VIDEO_EXTENSIONS


class VideoFrame(NamedTuple):
    """One decoded frame: ``image`` ``(H, W, 3)`` float32 RGB in [0, 1] (the decoder's uint8 or
    uint16 RGB with ``frames(as_float=False)``: :func:`to_float_rgb`), source ``index``, ``time`` in s;
    ``repeated``: frame ``index`` was bad and ``image`` is the previous good frame's
    (``on_bad_frame="repeat"``)."""

    image: np.ndarray
    index: int  # type: ignore[assignment]
    time: float | None
    repeated: bool = False


# Looking for the first frame gives up after this many packets once one has failed to decode (a
# file whose stream does not decode at all), instead of reading all of it.
_FIRST_FRAME_TRIES = 250


def to_float_rgb(arr: np.ndarray) -> np.ndarray:
    """``(H, W, 3)`` uint8 or uint16 RGB (a strided view too) -> a contiguous float32 copy in
    [0, 1], converted in one pass."""
    if arr.dtype not in (np.uint8, np.uint16):
        raise TypeError(f"expected uint8 or uint16 RGB, got {arr.dtype}")
    scale = np.float32(1.0 / (65535.0 if arr.dtype == np.uint16 else 255.0))
    out = np.empty(arr.shape, np.float32)
    np.multiply(arr, scale, out=out)
    return out


def _open_input(path: Path) -> av.container.InputContainer:
    if not path.is_file():
        raise InputError(f"video not found: {path}")
    try:
        container = av.open(str(path), mode="r")
    except (av.error.FFmpegError, OSError, UnicodeDecodeError) as e:
        raise InputError(f"cannot open video {path}: {ffmpeg_message(e)}") from e
    if not container.streams.video:
        container.close()
        raise InputError(f"{path} has no video stream")
    return container


def _stereo3d_from_side_data(frame: av.VideoFrame) -> dict[str, str]:
    """``stereo3d_type``/``stereo3d_inverted`` from an AVStereo3D frame side data entry, if any.

    PyAV exposes the entry only as raw bytes: ``struct AVStereo3D`` starts with ``int type; int flags``.
    """
    try:
        sd = frame.side_data
        entry = next((v for k, v in sd.items() if "STEREO3D" in str(k).upper()), None)
        if entry is None:
            return {}
        raw = bytes(entry)
        if len(raw) < 8:
            return {}
        kind, flags = struct.unpack("=ii", raw[:8])
    except (AttributeError, TypeError, ValueError, struct.error):
        return {}
    return {
        "stereo3d_type": _STEREO3D_NAMES.get(kind, str(kind)),
        "stereo3d_inverted": "1" if flags & _STEREO3D_FLAG_INVERT else "0",
    }


class VideoReader:
    """Stream the frames of a video file.

    Attributes: ``path``; ``width``, ``height`` (px, coded size); ``fps`` (``Fraction``: the
    stream's average rate, else its guessed rate); ``time_base`` (``Fraction``);
    ``frame_count`` (``int | None``: the container's frame count when it has one, else
    ``round(duration * fps)``, which can be off by a frame or two; ``None`` when unknown);
    ``frame_count_exact`` (whether it came from the container's count); ``duration`` (s or
    ``None``); ``has_audio``; ``dtype`` (``uint8`` for 8-bit sources,
    ``uint16`` for deeper ones); ``pix_fmt``; ``metadata`` (``dict[str, str]``: container tags,
    then video stream tags, lower-cased keys, e.g. ``stereo_mode`` from Matroska; plus
    ``stereo3d_type``/``stereo3d_inverted`` from the first frame's side data when present).

    Iterating yields :class:`VideoFrame` for every frame; :meth:`frames` selects a span. Each
    iteration opens the file afresh, so a reader can be iterated more than once. Raises
    ``InputError`` for a missing, unreadable or corrupt file. ``on_bad_frame``: ``stop`` or
    ``repeat``, what the iteration does with a bad frame or a truncated stream (module doc, *Bad
    frames*).
    """

    def __init__(self, path: str | os.PathLike[str], on_bad_frame: str = "stop") -> None:
        if on_bad_frame not in BAD_FRAME_POLICIES:
            raise ValueError(f"on_bad_frame must be one of {BAD_FRAME_POLICIES}, got {on_bad_frame!r}")
        self.on_bad_frame = on_bad_frame
        self.path = Path(path)
        container = _open_input(self.path)
        try:
            stream = container.streams.video[0]
            cc = stream.codec_context
            self.width = int(cc.width)
            self.height = int(cc.height)
            if self.width <= 0 or self.height <= 0:
                raise InputError(f"{self.path}: video stream has no frame size")
            self.pix_fmt = str(cc.pix_fmt or "")
            rate = stream.average_rate or stream.guessed_rate or stream.base_rate
            if not rate:
                log.warning("%s: no frame rate in the stream; assuming 25 fps", self.path.name)
                rate = 25  # type: ignore[assignment]
            self.fps = Fraction(rate)  # type: ignore[arg-type]
            self.time_base = Fraction(stream.time_base) if stream.time_base else Fraction(1, 90000)
            self.duration = self._duration(container, stream)
            self.frame_count = self._frame_count(stream)
            self.has_audio = bool(container.streams.audio)
            self.metadata: dict[str, str] = {str(k).lower(): str(v) for k, v in container.metadata.items()}
            self.metadata.update({str(k).lower(): str(v) for k, v in stream.metadata.items()})
            first = self._first_frame(container, stream)
            self.metadata.update(_stereo3d_from_side_data(first))
            self.color_tags = color_tags(cc, first)
            sar = cc.sample_aspect_ratio
            self.sample_aspect = Fraction(sar) if sar and Fraction(sar) != 1 else None
            bits = max((c.bits for c in first.format.components), default=8)
            self.pix_fmt = first.format.name
        finally:
            container.close()
        self.dtype = np.dtype(np.uint16) if bits > 8 else np.dtype(np.uint8)
        self._rgb_format = "rgb48le" if bits > 8 else "rgb24"
        log.debug(
            "%s: %dx%d %s, %s fps, ~%s frames, audio=%s",
            self.path.name,
            self.width,
            self.height,
            self.pix_fmt,
            self.fps,
            self.frame_count,
            self.has_audio,
        )

    @staticmethod
    def _duration(container: av.container.InputContainer, stream: av.VideoStream) -> float | None:
        if stream.duration and stream.time_base:
            return float(stream.duration * stream.time_base)
        if container.duration:
            return container.duration / av.time_base
        return None

    def _frame_count(self, stream: av.VideoStream) -> int | None:
        self.frame_count_exact = bool(stream.frames and stream.frames > 0)
        if self.frame_count_exact:
            return int(stream.frames)
        if self.duration:
            return max(1, round(self.duration * self.fps))
        return None

    def _first_frame(self, container: av.container.InputContainer, stream: av.VideoStream) -> av.VideoFrame:
        """The first frame that decodes (packets that fail are passed over, as :meth:`frames`
        does: a damaged first packet is the iteration's to report)."""
        error = ""
        try:
            for k, packet in enumerate(container.demux(stream)):
                try:
                    for frame in packet.decode():
                        return frame
                except av.error.InvalidDataError as e:
                    error = ffmpeg_message(e)
                    if k >= _FIRST_FRAME_TRIES:
                        break
        except (av.error.FFmpegError, OSError) as e:
            raise InputError(f"cannot decode video {self.path}: {ffmpeg_message(e)}") from e
        if error:
            raise InputError(f"cannot decode video {self.path}: {error}")
        raise InputError(f"{self.path}: no decodable video frames")

    def _to_rgb(self, frame: av.VideoFrame, as_float: bool) -> np.ndarray:
        # (H, W, 3) uint8 or uint16; the frame's matrix and range (full-range sources too)
        arr = frame.reformat(format=self._rgb_format, src_color_range=frame.color_range or None).to_ndarray()
        return to_float_rgb(arr) if as_float else arr

    def frames(
        self, start: int = 0, count: int | None = None, step: int = 1, as_float: bool = True
    ) -> Iterator[VideoFrame]:
        """Yield frames ``start, start + step, ...`` (at most ``count``), decoding every frame.
        ``as_float=False``: the images as decoded, uint8 or uint16 RGB (a packed stereo frame is
        split first and each eye converted with :func:`to_float_rgb`: no float copy of the whole
        frame).

        A span past the end yields fewer frames (or none): check against ``frame_count``, which is
        approximate unless ``frame_count_exact``. No frame is dropped silently: a bad frame in the
        span, or a stream that ends before its exact count, raises ``InputError`` naming the frame
        and its time (``on_bad_frame="stop"``) or is replaced by the previous good frame with a
        warning (``"repeat"``; module doc, *Bad frames*). Raises ``InputError`` if decoding fails
        otherwise.
        """
        if start < 0 or step < 1 or (count is not None and count < 0):
            raise InputError(f"invalid frame selection start={start} count={count} step={step}")
        if count == 0:
            return
        container = _open_input(self.path)
        decoding: _Pass | None = None
        try:
            stream = container.streams.video[0]
            stream.thread_type = "AUTO"
            decoding = _Pass(
                container, stream, self.fps, self.frame_count if self.frame_count_exact else None
            )
            yield from itertools.islice(self._selected(decoding, start, step, as_float), count)
        except (av.error.FFmpegError, OSError) as e:
            after = decoding.index if decoding is not None else -1
            raise InputError(f"{self.path}: decoding failed after frame {after}: {ffmpeg_message(e)}") from e
        finally:
            container.close()

    def _selected(self, decoding: _Pass, start: int, step: int, as_float: bool) -> Iterator[VideoFrame]:
        """The frames of the span ``start, start + step, ...`` of one decoding pass, with the
        ``on_bad_frame`` policy applied to its bad frames and a truncated tail."""

        def wanted(i: int) -> bool:
            return i >= start and (i - start) % step == 0

        good: tuple[av.VideoFrame, int] | None = None  # the last good frame and its index
        waiting: list[_Slot] = []  # selected bad frames before the first good one (repeat)
        for slot in decoding.slots():
            if slot.frame is not None:
                good = (slot.frame, slot.index)
                for w in waiting:
                    log.warning("%s; using frame %d, the first good one", self._bad(w), slot.index)
                    yield VideoFrame(self._to_rgb(slot.frame, as_float), w.index, w.time, True)
                waiting.clear()
            if not wanted(slot.index):
                if slot.problem:
                    log.debug("%s (not selected)", self._bad(slot))
                continue
            if slot.frame is not None:
                yield VideoFrame(self._to_rgb(slot.frame, as_float), slot.index, slot.time)
            elif self.on_bad_frame == "stop":
                raise InputError(f"{self._bad(slot)}; --on-bad-frame repeat to repeat the previous frame")
            elif good is None:
                waiting.append(slot)
            else:
                log.warning("%s; repeating frame %d", self._bad(slot), good[1])
                yield VideoFrame(self._to_rgb(good[0], as_float), slot.index, slot.time, True)
        if good is None:
            raise InputError(f"{self.path}: no decodable video frames")
        if decoding.read_error and decoding.announced is None:
            raise InputError(
                f"{self.path}: decoding failed after frame {decoding.index}: {decoding.read_error}"
            )
        yield from self._tail(decoding, good, start, step, as_float)

    def _tail(
        self, decoding: _Pass, good: tuple[av.VideoFrame, int], start: int, step: int, as_float: bool
    ) -> Iterator[VideoFrame]:
        """The frames of the span that the container announces and the stream never reached
        (truncation): an error, or ``good`` repeated in their place."""
        first, n = decoding.index + 1, decoding.tail
        if n == 0:
            return
        why = f"reading stopped: {decoding.read_error}" if decoding.read_error else "a truncated file?"
        text = (
            f"{self.path.name}: the video stream ends after frame {first - 1}{_at(decoding.last_time)}, "
            f"{plural(n, 'frame')} short of the {decoding.announced} its container announces ({why})"
        )
        selected = range(max(start, start + -(-(first - start) // step) * step), first + n, step)
        if not selected:
            log.debug("%s (not selected)", text)
            return
        if self.on_bad_frame == "stop":
            raise InputError(f"{text}; --on-bad-frame repeat to repeat frame {good[1]} in their place")
        log.warning("%s; repeating frame %d in their place", text, good[1])
        for i in selected:
            yield VideoFrame(self._to_rgb(good[0], as_float), i, decoding.tail_time(i - first), True)

    def _bad(self, slot: _Slot) -> str:
        """``clip.mp4: frame 15 (t=0.625 s) is corrupt (...)``."""
        return f"{self.path.name}: frame {slot.index}{_at(slot.time)} {slot.problem}"

    def __iter__(self) -> Iterator[VideoFrame]:
        return self.frames()

    def close(self) -> None:
        """Nothing stays open between iterations; kept for symmetry with the writer."""

    def __enter__(self) -> VideoReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _at(t: float | None) -> str:
    return "" if t is None else f" (t={t:.3f} s)"


class _Slot(NamedTuple):
    """One place of the stream: its ``index``, the decoded ``frame`` (``None`` for a bad one),
    its ``time`` (s) and, for a bad frame, the ``problem`` (``is corrupt (...)``)."""

    index: int  # type: ignore[assignment]
    frame: av.VideoFrame | None
    time: float | None
    problem: str = ""


_NO_PICTURE = "is missing (the decoder gave no picture for it)"
# A decode error names the frames found missing within this many frames after it (the error of
# a threaded decoder comes a few packets late, and reordering delays the frames after it).
_ERROR_FRAMES = 32


class _Pass:
    """One decoding pass over ``stream``, packet by packet (module doc, *Bad frames*).

    :meth:`slots` yields every place of the stream in presentation order, bad frames included.
    A frame is missing when the decoder outputs a later timestamp than a packet read before
    whose picture never came out (decoder output is in presentation order; each packet's
    timestamp comes back on its frame, so VFR and B-frames need no guess from the frame rate).
    Once it is exhausted: :attr:`index` is the last place yielded, :attr:`last_time` its time,
    :attr:`tail` the number of frames of the exact count ``announced`` the stream never reached
    (fewer packets than announced: truncated; the frames missing at the end are then counted
    there), :attr:`read_error` why the demuxer stopped early ("" when it did not).
    """

    def __init__(
        self,
        container: av.container.InputContainer,
        stream: av.VideoStream,
        fps: Fraction,
        announced: int | None,
    ) -> None:
        self.container, self.stream = container, stream
        self.time_base = Fraction(stream.time_base) if stream.time_base else Fraction(1, 90000)
        self.fps = fps  # for the times of frames past the end
        self.announced = announced
        self.index = -1
        self.last_time: float | None = None
        self.tail = 0
        self.read_error = ""
        self._pending: list[int] = []  # heap: timestamps of packets read whose frame is not out yet
        self._error = ""  # the last decode error not yet tied to a missing frame
        self._error_age = 0  # frames out since it
        self._packets = 0  # packets with data (of the announced frames)
        self._discarded = 0  # packets the container marks as outside its edit list

    def tail_time(self, k: int) -> float | None:
        """Estimated time (s) of the ``k``-th frame (0-based) after the last place, at ``fps``."""
        if self.last_time is None:
            return None
        return self.last_time + float((k + 1) / self.fps)

    def slots(self) -> Iterator[_Slot]:
        packets = self.container.demux(self.stream)
        while True:
            try:
                packet = next(packets)
            except StopIteration:
                break
            except (av.error.FFmpegError, OSError) as e:  # the demuxer cannot go on
                self.read_error = ffmpeg_message(e)
                log.debug("reading stopped after frame %d: %s", self.index, self.read_error)
                break
            yield from self._packet(packet)
        yield from self._end()

    def _packet(self, packet: av.Packet) -> Iterator[_Slot]:
        if packet.size:
            if getattr(packet, "is_discard", False):  # decoded for reference, never shown
                self._discarded += 1
            else:
                self._packets += 1
                if packet.pts is not None:
                    heapq.heappush(self._pending, packet.pts)
        try:
            frames = packet.decode()
        except av.error.InvalidDataError as e:  # this packet (or, threaded, one just before)
            self._error, self._error_age = ffmpeg_message(e), 0
            log.debug("packet at pts %s: %s", packet.pts, self._error)
            return
        for frame in frames:
            yield from self._missing_before(frame.pts)
            self.index += 1
            self.last_time = float(frame.time) if frame.time is not None else None
            if getattr(frame, "is_corrupt", False):
                yield _Slot(self.index, None, self.last_time, "is corrupt (the decoder flagged damaged data)")
            else:
                yield _Slot(self.index, frame, self.last_time)

    def _missing_before(self, pts: int | None) -> Iterator[_Slot]:
        """The frames read before the one at ``pts`` that never came out; takes ``pts`` off."""
        lost = []
        if pts is None:  # no timestamp: it is taken for the earliest one pending
            if self._pending:
                heapq.heappop(self._pending)
        else:
            while self._pending and self._pending[0] < pts:
                lost.append(heapq.heappop(self._pending))
            if self._pending and self._pending[0] == pts:
                heapq.heappop(self._pending)
        if not lost:
            self._error_age += 1
            if self._error_age > _ERROR_FRAMES:  # nothing went missing: the decoder concealed it
                self._error = ""
            return
        yield from self._lost(lost)

    def _lost(self, lost: list[int]) -> Iterator[_Slot]:
        problem = f"is corrupt ({self._error})" if self._error else _NO_PICTURE
        self._error = ""
        for pts in lost:
            self.index += 1
            self.last_time = float(pts * self.time_base)
            yield _Slot(self.index, None, self.last_time, problem)

    def _end(self) -> Iterator[_Slot]:
        """At the end of the stream: frames read that never came out are bad ones, unless the
        stream has fewer packets than its exact count (then the :attr:`tail` counts them)."""
        if self.announced is not None and self._packets < self.announced - self._discarded:
            self.tail = max(0, self.announced - self._discarded - (self.index + 1))
            return
        yield from self._lost(sorted(self._pending))


# ---------------------------------------------------------------------------------------------
# Writing


_UNSPECIFIED = {"color_primaries": 2, "color_trc": 2, "colorspace": 2, "color_range": 0}


def color_tags(cc: av.codec.context.CodecContext, frame: av.VideoFrame | None = None) -> dict[str, int]:
    """The colour description of a video stream (FFmpeg's AVCOL_* values), unspecified ones
    left out: ``color_primaries``, ``color_trc`` (transfer), ``colorspace`` (matrix),
    ``color_range`` (1 = limited, 2 = full). The first ``frame`` fills what the stream lacks."""
    out = {}
    for key, unspecified in _UNSPECIFIED.items():
        value = int(getattr(cc, key, unspecified) or unspecified)
        if value == unspecified and frame is not None:
            value = int(getattr(frame, key, unspecified) or unspecified)
        if value != unspecified:
            out[key] = value
    return out

"""Video encoding through PyAV (FFmpeg): :class:`VideoWriter`.

Convention: frames in memory are ``(H, W, 3)`` float32 RGB in ``[0, 1]``, quantised once
(:func:`stereo2view.io.quantize.quantize`) to 8- or 16-bit RGB for the encoder. A file appears
under its name only when it is complete (written to a hidden temporary name, then renamed).
"""

from __future__ import annotations

import logging
import os
from fractions import Fraction
from pathlib import Path
from types import TracebackType

import av
import numpy as np

from stereo2view.errors import OutputError
from stereo2view.io._atomic import commit, discard, prepare_parent, temp_path
from stereo2view.io.mux import STEREO_MODES, AudioCopier, ffmpeg_message, muxer_for
from stereo2view.io.quantize import quantize

log = logging.getLogger(__name__)

__all__ = ["X264_LOOKAHEAD", "VideoWriter"]


def _encoder_available(name: str) -> bool:
    try:
        av.codec.Codec(name, "w")
    except (av.error.FFmpegError, ValueError, av.codec.codec.UnknownCodecError):
        return False
    return True


# Frames libx264 looks ahead for its rate control (its "medium" preset: 40; "veryfast": 10). The
# frames it holds dominate the encoder's memory: writing 3840x1080 (a 1080p SBS) the process grew
# from 193 MiB to 789 MiB with 40, 655 with 20, 411 with 10; the 1080p learned pipeline's peak
# fell by 85 MiB from 10 to 5. On the MaryOculus clip at crf 18 (2048x1024, 60 frames), each step
# gave a smaller file at a slightly lower PSNR, about the same rate-distortion: 40 -> 10, 16 %
# smaller at 43.0 -> 42.5 dB; 10 -> 5, 546 -> 467 KB (14 %) at 42.49 -> 42.17 dB, 17 % faster.
X264_LOOKAHEAD = 5


class VideoWriter:
    """Encode ``(H, W, 3)`` float32 RGB frames in ``[0, 1]`` to a video file; a context manager.

    ``path``: ``.mp4``/``.m4v``/``.mkv``/``.mov`` (H.264 via libx264, ``mpeg4`` if libx264 is
    missing) or ``.avi`` (``mpeg4``); ``codec`` overrides. ``fps``: output frame rate (frame ``k``
    is shown at ``k / fps`` s). ``width``/``height``: frame size ``write`` expects. ``crf``:
    libx264 quality (lower is better; ``mpeg4`` uses ``qscale`` 3 instead), with ``preset``'s
    settings but a lookahead of :data:`X264_LOOKAHEAD` frames (memory). ``pix_fmt``: e.g.
    ``yuv420p`` (8-bit) or ``yuv420p10le`` (frames then go through 16-bit RGB).

    Odd sizes with a chroma-subsampled ``pix_fmt`` (``yuv420p``...) are padded by repeating the
    last column / row, so the file is ``out_width x out_height`` (up to 1 px larger).

    ``audio_source``: copy the first audio stream of that file. Its packets are copied when the
    container holds the codec (AAC into mp4/mkv/mov...), else the audio is re-encoded to AAC.
    Audio starts at ``audio_start`` s of the source (``start_frame / source_fps`` when the video
    is a span) and is cut at the written video's duration, to packet (copy) or frame (re-encode)
    precision, about 20 ms for AAC.

    The file is written to a hidden temporary name in the same folder (the extension kept last so
    the muxer is chosen right) and renamed onto ``path`` by a successful :meth:`close`. On an
    exception (``KeyboardInterrupt`` included) inside ``with``, or :meth:`abort`, the temporary
    file is removed and an existing ``path`` is never touched. Raises ``OutputError``.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        fps: Fraction | float | int,
        width: int,
        height: int,
        audio_source: str | os.PathLike[str] | None = None,
        codec: str | None = None,
        crf: int = 18,
        pix_fmt: str = "yuv420p",
        audio_start: float = 0.0,
        preset: str = "medium",
        metadata: dict[str, str] | None = None,
        stereo: str | None = None,
        color: dict[str, int] | None = None,
        sample_aspect: Fraction | None = None,
    ) -> None:
        self.path = Path(path)
        self._format = muxer_for(self.path)
        self.stereo, self.color, self.sample_aspect = stereo, dict(color or {}), sample_aspect
        self._pix_fmt = pix_fmt
        if width < 1 or height < 1:
            raise OutputError(f"invalid video size {width}x{height}")
        try:
            self.fps = Fraction(fps).limit_denominator(1001000)
        except (TypeError, ValueError) as e:
            raise OutputError(f"invalid frame rate {fps!r}") from e
        if self.fps <= 0:
            raise OutputError(f"invalid frame rate {fps!r}")
        self.width, self.height = int(width), int(height)
        try:
            fmt = av.VideoFormat(pix_fmt)
        except (ValueError, av.error.FFmpegError) as e:
            raise OutputError(f"unknown pixel format {pix_fmt!r}") from e
        # Chroma subsampling: yuv420* halves both axes, yuv422* halves the width.
        name = fmt.name
        sub_w = 1 if name.startswith(("yuv420", "yuvj420", "nv12", "nv21", "yuv422", "yuvj422")) else 0
        sub_h = 1 if name.startswith(("yuv420", "yuvj420", "nv12", "nv21")) else 0
        self.out_width = self.width + (self.width % 2 if sub_w else 0)
        self.out_height = self.height + (self.height % 2 if sub_h else 0)
        if (self.out_width, self.out_height) != (self.width, self.height):
            log.info(
                "%s: padding %dx%d to %dx%d for %s",
                self.path.name,
                self.width,
                self.height,
                self.out_width,
                self.out_height,
                pix_fmt,
            )
        self._deep = max(c.bits for c in fmt.components) > 8
        self.frames_written = 0
        self.audio_source = Path(audio_source) if audio_source is not None else None
        self.audio_start = max(0.0, float(audio_start))
        self._closed = False

        prepare_parent(self.path)
        self._tmp = temp_path(self.path)
        try:
            self._out = av.open(str(self._tmp), mode="w", format=self._format)
        except (av.error.FFmpegError, OSError) as e:
            raise OutputError(f"cannot write video {self.path}: {ffmpeg_message(e)}") from e
        try:
            for k, v in (metadata or {}).items():
                self._out.metadata[str(k)] = str(v)
            self._vstream = self._add_video_stream(codec, crf, pix_fmt, preset)
            self._audio: AudioCopier | None = None
            if self.audio_source is not None:
                self._audio = AudioCopier(self.audio_source, self._out, self._format, self.audio_start)
        except BaseException:
            self._discard()
            raise

    def _add_video_stream(self, codec: str | None, crf: int, pix_fmt: str, preset: str) -> av.VideoStream:
        name = codec or ("mpeg4" if self._format == "avi" else "libx264")
        if not _encoder_available(name):
            if codec is not None:
                raise OutputError(f"video encoder {codec!r} is not available in this FFmpeg build")
            log.warning("libx264 is not available; encoding %s with mpeg4", self.path.name)
            name = "mpeg4"
        try:
            stream = self._out.add_stream(name, rate=self.fps)
        except (av.error.FFmpegError, ValueError) as e:
            raise OutputError(f"cannot encode {self.path.name} with {name}: {ffmpeg_message(e)}") from e
        stream.width, stream.height = self.out_width, self.out_height  # type: ignore[union-attr]
        stream.pix_fmt = pix_fmt  # type: ignore[union-attr]
        if name in ("libx264", "libx265"):
            stream.options = {"crf": str(crf), "preset": preset}
        if name == "libx264":
            stream.options = {**stream.options, "rc-lookahead": str(X264_LOOKAHEAD)}
        if name == "libx264" and self.stereo in STEREO_MODES:
            # H.264 frame-packing SEI (3 = side by side, 4 = top-bottom): travels in the
            # bitstream, so the mp4 (which has no frame-packing tag of its own) carries it too.
            stream.options = {
                **stream.options,
                "x264-params": f"frame-packing={STEREO_MODES[self.stereo][1]}",
            }
        if self.stereo in STEREO_MODES and self._format == "matroska":
            stream.metadata["stereo_mode"] = STEREO_MODES[self.stereo][0]  # the StereoMode element
        cc = stream.codec_context
        for key, value in self.color.items():  # the input's colour description, as tags
            setattr(cc, key, value)
        if self.sample_aspect is not None:
            cc.sample_aspect_ratio = self.sample_aspect  # type: ignore[union-attr]
        elif name == "mpeg4":
            stream.codec_context.qscale = 3  # type: ignore[assignment]
            stream.options = {"qscale": "3"}
        self._codec = name
        return stream  # type: ignore[return-value]

    # -- frames ----------------------------------------------------------------------------
    def write(self, img: np.ndarray) -> None:
        """Encode one ``(height, width, 3)`` float32 frame, values in ``[0, 1]`` (clipped)."""
        if self._closed:
            raise OutputError(f"{self.path}: write after close")
        if not isinstance(img, np.ndarray) or img.shape != (self.height, self.width, 3):
            raise OutputError(
                f"{self.path.name}: frame must be ({self.height}, {self.width}, 3), "
                f"got {getattr(img, 'shape', None)}"
            )
        src = img
        if (self.out_width, self.out_height) != (self.width, self.height):
            src = np.pad(
                img,
                ((0, self.out_height - self.height), (0, self.out_width - self.width), (0, 0)),
                mode="edge",
            )
        if self._deep:
            frame = av.VideoFrame.from_ndarray(quantize(src, np.uint16), format="rgb48le")
        else:
            frame = av.VideoFrame.from_ndarray(quantize(src, np.uint8), format="rgb24")
        if self.color:  # convert with the matrix and range the stream is tagged with
            frame = frame.reformat(
                format=self._pix_fmt,
                dst_colorspace=self.color.get("colorspace"),
                dst_color_range=self.color.get("color_range"),
            )
        frame.pts = self.frames_written
        frame.time_base = Fraction(1) / self.fps
        try:
            for packet in self._vstream.encode(frame):
                self._out.mux(packet)
            self.frames_written += 1
            if self._audio is not None:
                self._audio.mux_until(float(self.frames_written / self.fps))
        except (av.error.FFmpegError, OSError) as e:
            raise OutputError(f"cannot write video {self.path}: {ffmpeg_message(e)}") from e

    # -- finishing -------------------------------------------------------------------------
    def close(self) -> None:
        """Flush the encoders, finish the file and rename it onto ``path``."""
        if self._closed:
            return
        try:
            if self.frames_written == 0:
                raise OutputError(f"{self.path}: no frames were written")
            for packet in self._vstream.encode():
                self._out.mux(packet)
            if self._audio is not None:
                self._audio.finish(float(self.frames_written / self.fps))
            self._out.close()
        except (av.error.FFmpegError, OSError) as e:
            self._discard()
            raise OutputError(f"cannot write video {self.path}: {ffmpeg_message(e)}") from e
        except BaseException:
            self._discard()
            raise
        self._closed = True
        commit(self._tmp, self.path)
        log.info("wrote %s: %d frames at %s fps (%s)", self.path, self.frames_written, self.fps, self._codec)

    def abort(self) -> None:
        """Stop without producing ``path``: the temporary file is removed."""
        if not self._closed:
            self._discard()

    def _discard(self) -> None:
        self._closed = True
        audio = getattr(self, "_audio", None)
        if audio is not None:
            audio.close()
        try:
            self._out.close()
        except Exception as e:  # the file is being thrown away; report nothing but the cause
            log.debug("closing the discarded output %s: %s", self._tmp, e)
        discard(self._tmp)

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

"""Muxing: output containers, audio copied in step with the video, segments joined by packet copy.

The public muxing API of :mod:`stereo2view.io`: :func:`muxer_for` (extension -> FFmpeg muxer),
:class:`AudioCopier` (the first audio stream of a source copied, or re-encoded to AAC when the
container cannot take its codec, shifted to a start time and cut at the video's end),
:func:`join_segments` (segments remuxed into one file with the audio) and
:func:`ffmpeg_message` (an FFmpeg error as one line). :class:`~stereo2view.io.video_writer.VideoWriter`
and :mod:`stereo2view.io.segments` build on it.
"""

from __future__ import annotations

import contextlib
import logging
from fractions import Fraction
from pathlib import Path

import av

from stereo2view.errors import OutputError
from stereo2view.io._atomic import commit, discard, prepare_parent, temp_path

log = logging.getLogger(__name__)

__all__ = ["MUXERS", "STEREO_MODES", "muxer_for", "AudioCopier", "join_segments", "ffmpeg_message"]

#: Packed stereo outputs: ``(Matroska stereo_mode tag, H.264 frame_packing_arrangement_type)``.
STEREO_MODES = {
    "sbs": ("left_right", 3),
    "hsbs": ("left_right", 3),
    "tab": ("top_bottom", 4),
    "htab": ("top_bottom", 4),
}


def ffmpeg_message(e: BaseException) -> str:
    """An FFmpeg/OS error as one line."""
    return " ".join(str(getattr(e, "strerror", None) or e).split())


#: Output extension -> FFmpeg muxer.
MUXERS = {
    ".mp4": "mp4",
    ".m4v": "mp4",
    ".mov": "mov",
    ".mkv": "matroska",
    ".mk3d": "matroska",
    ".avi": "avi",
}
# Audio codecs each muxer takes by packet copy; anything else is re-encoded to AAC.
_COPYABLE_AUDIO = {
    "mp4": {"aac", "mp3", "alac", "ac3", "eac3", "opus", "flac"},
    "mov": {
        "aac",
        "mp3",
        "alac",
        "ac3",
        "eac3",
        "pcm_s16le",
        "pcm_s16be",
        "pcm_s24le",
        "pcm_s24be",
        "pcm_f32le",
    },
    "matroska": {
        "aac",
        "mp3",
        "mp2",
        "ac3",
        "eac3",
        "dts",
        "truehd",
        "flac",
        "opus",
        "vorbis",
        "alac",
        "pcm_s16le",
        "pcm_s24le",
        "pcm_s32le",
        "pcm_f32le",
    },
    "avi": {"mp3", "ac3", "mp2", "pcm_s16le"},
}


def muxer_for(path: Path) -> str:
    """The FFmpeg muxer for the extension of ``path``; :class:`OutputError` if none."""
    fmt = MUXERS.get(Path(path).suffix.lower())
    if fmt is None:
        raise OutputError(f"cannot write video {path}: use one of {', '.join(sorted(MUXERS))}")
    return fmt


def join_segments(
    segments: list[Path],
    path: Path,
    fps: Fraction,
    audio_source: Path | None = None,
    audio_start: float = 0.0,
    stereo: str | None = None,
) -> int:
    """Remux ``segments`` (same codec and size, each starting at time 0) one after the other into
    ``path`` by packet copy, timestamps shifted by the frames before; copy the audio of
    ``audio_source`` from ``audio_start`` s, cut at the joined video's end. ``stereo``: a packed
    stereo layout (``sbs``...) tagged as the Matroska ``stereo_mode`` of an mkv (stream copy keeps
    the codec's colour tags, sample aspect ratio and H.264 frame-packing SEI). Returns the frame count.
    Atomic: a temporary file renamed onto ``path``. Raises ``OutputError``."""
    path = Path(path)
    fmt = muxer_for(path)
    prepare_parent(path)
    tmp = temp_path(path)
    frame_tb = Fraction(1) / Fraction(fps)
    out = av.open(str(tmp), mode="w", format=fmt)
    audio = None
    try:
        with av.open(str(segments[0])) as first:
            ost = out.add_stream_from_template(first.streams.video[0])
        if stereo in STEREO_MODES and fmt == "matroska":
            ost.metadata["stereo_mode"] = STEREO_MODES[stereo][0]
        if audio_source is not None:
            audio = AudioCopier(Path(audio_source), out, fmt, audio_start)
        offset = 0  # frames before the current segment
        for seg in segments:
            with av.open(str(seg)) as c:
                ist = c.streams.video[0]
                tb = Fraction(ist.time_base)
                count = 0
                for pkt in c.demux(ist):
                    if pkt.size == 0:
                        continue  # the demuxer's flush packet
                    dts = None if pkt.dts is None else round(pkt.dts * tb / frame_tb) + offset
                    pkt.pts = None if pkt.pts is None else round(pkt.pts * tb / frame_tb) + offset
                    pkt.dts = dts
                    pkt.duration = 1
                    pkt.time_base = frame_tb
                    pkt.stream = ost
                    out.mux(pkt)  # rescales pkt's timestamps to the stream's time base
                    count += 1
                    if audio is not None and dts is not None:  # in frames (pkt.dts is rescaled now)
                        audio.mux_until(float((dts + 1) * frame_tb))
            offset += count
        if audio is not None:
            audio.finish(float(offset * frame_tb))
            audio = None
        out.close()
    except (av.error.FFmpegError, OSError) as e:
        _drop(out, audio, tmp)
        raise OutputError(f"cannot join the segments into {path}: {ffmpeg_message(e)}") from e
    except BaseException:
        _drop(out, audio, tmp)
        raise
    commit(tmp, path)
    return offset


def _drop(out, audio, tmp: Path) -> None:
    if audio is not None:
        audio.close()
    with contextlib.suppress(Exception):
        out.close()
    discard(tmp)


class AudioCopier:
    """Copy (or re-encode to AAC) the first audio stream of ``source`` into ``out``, in step with the video.

    Audio times are shifted by ``-start`` s; a packet is kept when most of it lies inside the
    span ``[start, start + video duration)``, so the audio starts and ends within half a packet
    of the video (10.7 ms for AAC at 48 kHz).
    """

    def __init__(self, source: Path, out: av.container.OutputContainer, fmt: str, start: float) -> None:
        self.source = source
        self.start = start
        self._in = _open_audio(source)
        self._ist = self._in.streams.audio[0]
        self._copy = self._ist.codec_context.name in _COPYABLE_AUDIO.get(fmt, set())
        self._done = False
        try:
            if self._copy:
                self._ost = out.add_stream_from_template(self._ist)
            else:
                rate = self._ist.codec_context.sample_rate or 48000
                rate = (
                    rate if rate in (8000, 16000, 22050, 24000, 32000, 44100, 48000, 88200, 96000) else 48000
                )
                self._ost = out.add_stream("aac", rate=rate)
                layout = self._ist.codec_context.layout
                channels = layout.nb_channels if layout is not None else 2
                self._ost.layout = "mono" if channels == 1 else "stereo"
                self._resampler = av.AudioResampler(format="fltp", layout=self._ost.layout, rate=rate)
                self._samples = 0
                log.info("re-encoding %s audio from %s to AAC", self._ist.codec_context.name, source.name)
        except (av.error.FFmpegError, ValueError) as e:
            self.close()
            raise OutputError(f"cannot add the audio of {source.name}: {ffmpeg_message(e)}") from e
        self._tb = Fraction(self._ist.time_base)  # type: ignore[arg-type]
        self._offset = round(Fraction(start) / self._tb) + (self._ist.start_time or 0)  # in source time_base
        self._pending: av.Packet | None = None
        self._packets = self._in.demux(self._ist)

    def _next_packet(self) -> av.Packet | None:
        if self._pending is not None:
            p, self._pending = self._pending, None
            return p
        for p in self._packets:
            if p.dts is None and p.pts is None:
                continue  # the demuxer's empty flush packet
            return p
        return None

    def mux_until(self, t_end: float, final: bool = False) -> None:
        """Mux audio with output time ``< t_end`` s; with ``final`` drop the rest."""
        if self._done:
            return
        out = self._ost.container
        while True:
            p = self._next_packet()
            if p is None:
                break
            ts = p.pts if p.pts is not None else p.dts
            rel = ts - self._offset  # type: ignore[operator]  # output time, source time_base units
            dur = p.duration or 0
            # A packet belongs to the span if most of it does: the copied audio then starts and
            # ends within half a packet of the video (AAC: 1024 samples, 10.7 ms at 48 kHz).
            if rel < 0 and rel + dur / 2 <= 0:
                continue  # mostly before the span starts
            if float((rel + dur / 2) * self._tb) >= t_end:
                if not final:
                    self._pending = p
                break
            if self._copy:
                p.pts = rel if p.pts is not None else None
                p.dts = (p.dts - self._offset) if p.dts is not None else None
                p.stream = self._ost
                out.mux(p)  # type: ignore[attr-defined]
            else:
                self._encode(p)
        if final:
            if not self._copy:
                for packet in self._ost.encode(None):
                    out.mux(packet)  # type: ignore[attr-defined]
            self._done = True

    def _encode(self, packet: av.Packet) -> None:
        out = self._ost.container
        for frame in self._ist.codec_context.decode(packet):
            for rf in self._resampler.resample(frame):
                rf.pts = self._samples
                rf.time_base = Fraction(1, rf.sample_rate)
                self._samples += rf.samples
                for q in self._ost.encode(rf):
                    out.mux(q)  # type: ignore[attr-defined]

    def finish(self, video_duration: float) -> None:
        """Mux the remaining audio up to the video's end and flush."""
        try:
            self.mux_until(video_duration, final=True)
        finally:
            self.close()

    def close(self) -> None:
        try:
            self._in.close()
        except (av.error.FFmpegError, AttributeError):
            pass


def _open_audio(path: Path) -> av.container.InputContainer:
    if not path.is_file():
        raise OutputError(f"audio source not found: {path}")
    try:
        container = av.open(str(path), mode="r")
    except (av.error.FFmpegError, OSError) as e:
        raise OutputError(f"cannot read the audio of {path}: {ffmpeg_message(e)}") from e
    if not container.streams.audio:
        container.close()
        raise OutputError(f"{path} has no audio stream")
    return container

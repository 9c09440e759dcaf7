"""Resumable outputs: segmented videos joined by stream copy, skippable frame files, manifests.

Video outputs are written as segments of ``segment_frames`` frames (selection positions
``k*N .. k*N + N - 1``) to ``<output>.parts/seg_<k:05d><ext>``, each finalised atomically
(temporary name, fsync, rename), and a ``manifest.json`` beside them records the settings hash
and the completed segments with their frame ranges. When every frame is written the segments are
remuxed, without re-encoding, into ``<output>`` together with the source audio (cut to the video
length, in sync, exactly as :class:`~stereo2view.io.video.VideoWriter` copies it) and the parts
folder is removed. Image sequence / EXR folders get a hidden ``.s2v_resume.json`` holding the
settings hash; with ``--resume`` a frame file is skipped when it exists and its header has the
expected size (files are only ever renamed into place complete, so a header check suffices).

A run started without ``resume`` wipes stale parts and rewrites every frame; with ``resume`` and a
manifest whose settings hash differs it refuses with a one-line :class:`~stereo2view.errors.S2VError`.
The settings hash itself is the caller's (:func:`stereo2view.sinks.settings_hash`).
"""

from __future__ import annotations

import json
import logging
import shutil
from fractions import Fraction
from pathlib import Path
from typing import Any

import av
import OpenImageIO as oiio

from stereo2view.errors import OutputError, S2VError
from stereo2view.io._atomic import commit, discard, prepare_parent, temp_path
from stereo2view.io.mux import join_segments
from stereo2view.io.source import SourceInfo
from stereo2view.io.video import VideoWriter

from .._text import plural

log = logging.getLogger(__name__)

__all__ = ["SegmentedVideo", "FrameFolderState", "parts_dir"]

MANIFEST = "manifest.json"
FOLDER_MANIFEST = ".s2v_resume.json"


def parts_dir(path: Path) -> Path:
    """``<output>.parts`` beside the video ``path``."""
    return path.with_name(path.name + ".parts")


def _write_json(path: Path, data: dict) -> None:
    tmp = temp_path(path)
    tmp.write_text(json.dumps(data, indent=1), encoding="utf-8")
    commit(tmp, path)


def _read_json(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def _refuse(where: Path) -> S2VError:
    return S2VError(
        f"cannot resume {where}: it was started with different settings; "
        "rerun without --resume to start over (or with the original settings)"
    )


def _packet_count(path: Path) -> int:
    """Video packets in ``path`` (= frames for our segments), without decoding; -1 if unreadable."""
    try:
        with av.open(str(path)) as c:
            return sum(1 for p in c.demux(video=0) if p.size)
    except (av.error.FFmpegError, OSError, IndexError):
        return -1


class SegmentedVideo:
    """One video output written in segments (module docstring). Positions ``p`` are 0-based
    indices into the frame selection. Use :meth:`done` to ask whether position ``p`` is already
    written, :meth:`write` for each frame in order, :meth:`finish` after the last one."""

    def __init__(
        self,
        path: Path,
        info: SourceInfo,
        frame_size: tuple[int, int],
        segment_frames: int,
        fingerprint: str,
        resume: bool,
        codec: str | None = None,
        stereo: str | None = None,
    ) -> None:
        self.path, self.info, self.size, self.n = Path(path), info, frame_size, segment_frames
        self.codec = codec  # None: the container's default (see VideoWriter)
        self.stereo = stereo  # packed stereo output (sbs/hsbs/tab/htab): tagged as such
        self.fps = info.output_fps or Fraction(24)
        self.dir = parts_dir(self.path)
        self.fingerprint = fingerprint
        self.segments: dict[int, dict[str, Any]] = {}  # k -> {"file", "first", "frames"}
        self._writer: VideoWriter | None = None
        self._k = -1
        self._first = 0
        prepare_parent(self.path)
        manifest = _read_json(self.dir / MANIFEST) if resume else None
        if manifest is not None:
            if manifest.get("settings") != fingerprint or manifest.get("segment_frames") != self.n:
                raise _refuse(self.path)
            for seg in manifest.get("segments", []):
                f = self.dir / seg["file"]
                if f.is_file() and _packet_count(f) == seg["frames"]:
                    self.segments[int(seg["index"])] = seg
                else:
                    log.warning(
                        "%s: segment %s is missing or damaged; it is written again", self.path.name, f.name
                    )
            for stale in self.dir.glob(".*.part*"):  # left by a killed writer
                discard(stale)
            log.info("%s: resuming, %s kept", self.path.name, plural(len(self.segments), "complete segment"))
        else:
            if self.dir.exists():
                shutil.rmtree(self.dir, ignore_errors=True)
            try:
                self.dir.mkdir(parents=True, exist_ok=True)
            except OSError as e:
                raise OutputError(f"cannot create {self.dir}: {e.strerror or e}") from None
        self._save()

    def _save(self) -> None:
        segs = [self.segments[k] for k in sorted(self.segments)]
        _write_json(
            self.dir / MANIFEST,
            {
                "version": 1,
                "output": self.path.name,
                "settings": self.fingerprint,
                "segment_frames": self.n,
                "fps": str(self.fps),
                "frame_size": list(self.size),
                "segments": segs,
            },
        )

    def done(self, p: int) -> bool:
        return (p // self.n) in self.segments

    def write(self, p: int, img) -> None:
        k = p // self.n
        if k in self.segments:
            return  # complete from an earlier run: not encoded again
        if k != self._k:
            self._close_segment()
            self._k, self._first = k, p
            self._writer = VideoWriter(
                self.dir / f"seg_{k:05d}{self.path.suffix}",
                self.fps,
                *self.size,
                codec=self.codec,
                stereo=self.stereo,
                color=self.info.color_tags,
                sample_aspect=self.info.sample_aspect,
            )
        assert self._writer is not None
        self._writer.write(img)

    def _close_segment(self) -> None:
        if self._writer is None:
            return
        w, self._writer = self._writer, None
        w.close()
        self.segments[self._k] = {
            "index": self._k,
            "file": w.path.name,
            "first": self._first,
            "frames": w.frames_written,
            "source_first": self.info.start + self._first * self.info.step,
        }
        self._save()
        log.debug("%s: segment %d complete (%d frames)", self.path.name, self._k, w.frames_written)

    def abort(self) -> None:
        """Drop the unfinished segment; complete ones stay for ``--resume`` (with none, the parts
        folder goes too)."""
        if self._writer is not None:
            self._writer.abort()
            self._writer = None
        if not self.segments:
            shutil.rmtree(self.dir, ignore_errors=True)

    def finish(self) -> None:
        """Close the last segment, join every segment with the audio into ``path``, drop the parts."""
        self._close_segment()
        ks = sorted(self.segments)
        if not ks:
            raise OutputError(f"{self.path}: no frames were written")
        if ks != list(range(len(ks))):
            raise OutputError(f"{self.path}: segments {ks} are not contiguous; rerun with --resume")
        files = [self.dir / self.segments[k]["file"] for k in ks]
        n = join_segments(
            files, self.path, self.fps, self.info.audio_source, self.info.audio_start, stereo=self.stereo
        )
        shutil.rmtree(self.dir, ignore_errors=True)
        log.info(
            "wrote %s: %s at %s fps from %s",
            self.path,
            plural(n, "frame"),
            self.fps,
            plural(len(files), "segment"),
        )


class FrameFolderState:
    """Resume bookkeeping of an image-sequence or EXR folder: the hidden settings manifest and
    the validity check of existing frame files."""

    def __init__(self, folder: Path, fingerprint: str, resume: bool) -> None:
        self.folder, self.resume = Path(folder), resume
        self.manifest = self.folder / FOLDER_MANIFEST
        old = _read_json(self.manifest) if resume else None
        if old is not None and old.get("settings") != fingerprint:
            raise _refuse(self.folder)
        self.trusted = old is not None  # existing files belong to this run's settings
        if self.trusted:
            for stale in self.folder.glob(".*.part*"):  # left by a killed writer
                discard(stale)
        if resume and old is None:
            log.info("%s: nothing to resume (no manifest); every frame is written", self.folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        _write_json(self.manifest, {"version": 1, "settings": fingerprint})

    def complete(self, path: Path, width: int, height: int) -> bool:
        """Whether ``path`` is a finished frame of this run (exists, header readable, size right)."""
        if not (self.trusted and path.is_file()):
            return False
        inp = oiio.ImageInput.open(str(path))
        if inp is None:
            oiio.geterror()
            return False
        try:
            spec = inp.spec()
            return spec.width == width and spec.height == height and spec.nchannels > 0
        finally:
            inp.close()

    def finish(self) -> None:
        discard(self.manifest)

"""Resumable outputs: segmented videos joined by stream copy, skippable frame files, manifests.

Video outputs are written as segments of ``segment_frames`` frames (selection positions
``k*N .. k*N + N - 1``) to ``<output>.parts/seg_<k:05d><ext>``, each finalised atomically
(temporary name, fsync, rename), and a ``manifest.json`` beside them records the settings hash
and the completed segments with their frame ranges. When every frame is written the segments are
remuxed, without re-encoding, into ``<output>`` together with the source audio (cut to the video
length, in sync, exactly as :class:`~stereo2view.io.video_writer.VideoWriter` copies it) and the parts
folder is removed. Image sequence / EXR folders get a hidden ``.s2v_resume.json`` holding the
settings hash; with ``--resume`` a frame file is skipped when it exists and its header has the
expected size (files are only ever renamed into place complete, so a header check suffices).

A run started without ``resume`` wipes stale parts and rewrites every frame; with ``resume`` and a
manifest whose settings hash differs it refuses with a one-line :class:`~stereo2view.errors.S2VError`.
The settings hash itself is the caller's (:func:`stereo2view.sinks.settings_hash`).

Segments are also the unit of distributed work (``--segment K/N``, ``--executor ray``): several
processes, on several machines sharing the output folder, write segments of the same output
(``shared=True``). Each completed segment is recorded by its own sidecar ``seg_<k>.json``
(written atomically after the segment file), so concurrent writers never lose each other's
records; ``manifest.json`` holds what every writer agrees on (settings hash, segment length,
frame count, audio source) and :func:`join_parts` assembles the output once every segment is there.
A segment is closed (and recorded) as soon as its last frame is written, so a run stopped right
after it keeps it.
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
from stereo2view.io.video_writer import VideoWriter

from .._text import plural

log = logging.getLogger(__name__)

__all__ = ["SegmentedVideo", "FrameFolderState", "parts_dir", "join_parts", "join_output", "segment_count"]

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


def segment_count(frames: int, segment_frames: int) -> int:
    """Segments of ``segment_frames`` frames covering ``frames`` frames (the last may be short)."""
    return -(-frames // segment_frames)


def _sidecar(dir: Path, k: int) -> Path:
    return dir / f"seg_{k:05d}.json"


def _recorded(dir: Path, manifest: dict | None) -> dict[int, dict[str, Any]]:
    """Segment records: the sidecars (authoritative) and the manifest's list (older runs)."""
    segs: dict[int, dict[str, Any]] = {}
    for seg in (manifest or {}).get("segments", []):
        segs[int(seg["index"])] = seg
    for f in sorted(dir.glob("seg_*.json")):
        seg = _read_json(f)
        if seg is not None and "index" in seg:
            segs[int(seg["index"])] = seg
    return segs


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
        shared: bool = False,
        crf: int = 18,
        preset: str = "medium",
    ) -> None:
        """``shared``: other processes write other segments of this output (``--segment``,
        ``--executor ray``): the parts of a run with the same settings are kept, whatever
        ``resume`` says, and :meth:`finish` does not join (see :func:`join_parts`). ``crf`` and
        ``preset``: the encoder's (:class:`~stereo2view.io.video_writer.VideoWriter`)."""
        self.crf, self.preset = crf, preset
        self.path, self.info, self.size, self.n = Path(path), info, frame_size, segment_frames
        self.shared = shared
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
        manifest = _read_json(self.dir / MANIFEST) if resume or shared else None
        if manifest is not None:
            if manifest.get("settings") != fingerprint or manifest.get("segment_frames") != self.n:
                raise _refuse(self.path)
            for k, seg in _recorded(self.dir, manifest).items():
                f = self.dir / seg["file"]
                if f.is_file() and _packet_count(f) == seg["frames"]:
                    self.segments[k] = seg
                else:
                    log.warning(
                        "%s: segment %s is missing or damaged; it is written again", self.path.name, f.name
                    )
            if not shared:  # a shared folder's temporary files may be another writer's
                for stale in self.dir.glob(".*.part*"):  # left by a killed writer
                    discard(stale)
            log.info("%s: resuming, %s kept", self.path.name, plural(len(self.segments), "complete segment"))
        else:
            # Shared: another writer may be creating this folder right now (whoever starts the
            # writers cleared it, see stereo2view.executor._fresh_outputs); removing it here
            # would delete that writer's manifest under it.
            if self.dir.exists() and not shared:
                shutil.rmtree(self.dir, ignore_errors=True)
            try:
                self.dir.mkdir(parents=True, exist_ok=True)
            except OSError as e:
                raise OutputError(f"cannot create {self.dir}: {e.strerror or e}") from None
        self._save()

    def _save(self) -> None:
        segs = {**_recorded(self.dir, None), **self.segments} if self.shared else self.segments
        audio = self.info.audio_source
        _write_json(
            self.dir / MANIFEST,
            {
                "version": 2,
                "output": self.path.name,
                "settings": self.fingerprint,
                "segment_frames": self.n,
                "frames": self.info.frame_count,  # the whole selection (None: unknown)
                "fps": str(self.fps),
                "frame_size": list(self.size),
                "stereo": self.stereo,
                "audio_source": None if audio is None else str(Path(audio).resolve()),
                "audio_start": self.info.audio_start,
                "segments": [segs[k] for k in sorted(segs)],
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
                crf=self.crf,
                preset=self.preset,
                stereo=self.stereo,
                color=self.info.color_tags,
                sample_aspect=self.info.sample_aspect,
            )
        assert self._writer is not None
        try:
            self._writer.write(img)
        except OSError as e:  # a full disk, a lost mount: the complete segments stay
            raise OutputError(
                f"cannot write {self._writer.path}: {getattr(e, 'strerror', None) or e}; complete "
                "segments kept: free space (or fix the output) and rerun with --resume"
            ) from e
        if (p + 1) % self.n == 0:  # its last frame: recorded now, so a stop right after keeps it
            self._close_segment()

    def _close_segment(self) -> None:
        if self._writer is None:
            return
        w, self._writer = self._writer, None
        w.close()
        seg = {
            "index": self._k,
            "file": w.path.name,
            "first": self._first,
            "frames": w.frames_written,
            "source_first": self.info.start + self._first * self.info.step,
        }
        self.record(seg)
        log.debug("%s: segment %d complete (%d frames)", self.path.name, self._k, w.frames_written)

    def record(self, seg: dict[str, Any]) -> None:
        """Record segment ``seg`` (``index``, ``file``, ``first``, ``frames``, ``source_first``)
        whose file is in place under its final name: its sidecar, then the manifest. The writer
        does it as it closes a segment; the driver of ``--ray-transfer object-store`` for a
        segment a worker computed elsewhere."""
        self.segments[int(seg["index"])] = seg
        _write_json(_sidecar(self.dir, int(seg["index"])), seg)  # after the segment file
        self._save()

    def abort(self) -> None:
        """Drop the unfinished segment; complete ones stay for ``--resume`` (with none, the parts
        folder goes too, unless other writers share it)."""
        if self._writer is not None:
            self._writer.abort()
            self._writer = None
        if not self.segments and not self.shared:
            shutil.rmtree(self.dir, ignore_errors=True)

    def finish(self) -> None:
        """Close the last segment; then (not ``shared``) join every segment with the audio into
        ``path`` and drop the parts (:func:`join_parts`)."""
        self._close_segment()
        if not self.shared:
            join_parts(self.path)


def join_parts(path: Path) -> int:
    """Join the segments under ``<path>.parts/`` with the source audio into ``path`` by stream
    copy (:func:`stereo2view.io.mux.join_segments`), then remove the parts folder; returns the frame
    count. Refuses with :class:`OutputError` (nothing written) when a segment is missing or
    damaged, naming the segments and frames that are missing."""
    path = Path(path)
    folder = parts_dir(path)
    manifest = _read_json(folder / MANIFEST)
    if manifest is None:
        raise OutputError(f"{path}: nothing to join ({folder / MANIFEST} is missing)")
    n = int(manifest["segment_frames"])
    segs = _recorded(folder, manifest)
    total = manifest.get("frames")
    want = segment_count(total, n) if total is not None else (max(segs) + 1 if segs else 0)
    bad = [k for k in range(want) if k not in segs or not (folder / segs[k]["file"]).is_file()]
    if not want or bad:
        what = ", ".join(f"{k} (frames {k * n}-{k * n + n - 1})" for k in bad[:5]) or "all"
        more = f" and {len(bad) - 5} more" if len(bad) > 5 else ""
        raise OutputError(
            f"cannot join {path}: segments missing: {what}{more}; run them (--segment, or --resume)"
        )
    files = [folder / segs[k]["file"] for k in range(want)]
    damaged = [k for k, f in enumerate(files) if _packet_count(f) != segs[k]["frames"]]
    if damaged:
        raise OutputError(f"cannot join {path}: segments {damaged} are damaged; run them again")
    audio = manifest.get("audio_source")
    fps = Fraction(manifest["fps"])
    joined = join_segments(
        files,
        path,
        fps,
        None if audio is None else Path(audio),
        float(manifest.get("audio_start") or 0.0),
        stereo=manifest.get("stereo"),
    )
    shutil.rmtree(folder, ignore_errors=True)
    log.info(
        "wrote %s: %s at %s fps from %s", path, plural(joined, "frame"), fps, plural(len(files), "segment")
    )
    return joined


def join_output(path: Path) -> list[Path]:
    """``stereo2view join OUTPUT``: finish what ``--segment`` jobs (or Ray workers) left.
    ``path``: a video output (its ``<path>.parts/`` is joined, :func:`join_parts`) or an output
    folder (every ``*.parts`` in it is joined; frame and EXR folders, whose files are final as
    written, lose their resume manifest and the temporary files of killed writers). Returns the
    outputs finished; :class:`OutputError` when there is nothing to join."""
    path = Path(path)
    if parts_dir(path).is_dir():
        join_parts(path)
        return [path]
    if not path.is_dir():
        raise OutputError(f"nothing to join at {path}: no {parts_dir(path).name}/ and not a folder")
    done: list[Path] = []
    folders = [path, *(d for d in sorted(path.iterdir()) if d.is_dir() and d.suffix != ".parts")]
    for parts in sorted(path.glob("*.parts")):
        video = parts.with_name(parts.name[: -len(".parts")])
        join_parts(video)
        done.append(video)
    for folder in folders:
        if (folder / FOLDER_MANIFEST).is_file():
            for stale in folder.glob(".*.part*"):  # left by a killed writer
                discard(stale)
            discard(folder / FOLDER_MANIFEST)
            done.append(folder)
    if not done:
        raise OutputError(f"nothing to join in {path}: no *.parts folders and no frame folders of a run")
    return done


class FrameFolderState:
    """Resume bookkeeping of an image-sequence or EXR folder: the hidden settings manifest and
    the validity check of existing frame files."""

    def __init__(self, folder: Path, fingerprint: str, resume: bool, shared: bool = False) -> None:
        """``shared``: other processes write other frames of this folder (``--segment``): files
        of a run with the same settings are trusted whatever ``resume`` says, stale temporary files
        are left alone and :meth:`finish` keeps the manifest (``join`` removes it)."""
        self.folder, self.resume, self.shared = Path(folder), resume, shared
        self.manifest = self.folder / FOLDER_MANIFEST
        old = _read_json(self.manifest) if resume or shared else None
        if old is not None and old.get("settings") != fingerprint:
            raise _refuse(self.folder)
        self.trusted = old is not None  # existing files belong to this run's settings
        if self.trusted and not shared:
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
        if not self.shared:
            discard(self.manifest)

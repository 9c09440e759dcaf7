"""The writers of a run, one per planned output, all following :class:`~stereo2view.outputs.Sink`.

:func:`open_sinks` opens one sink per output of an :class:`~stereo2view.outputs.OutputPlan`:
videos written in segments under ``<path>.parts/`` and joined with the audio at the end
(:mod:`stereo2view.io.segments`), single images or image-sequence folders, EXR exports and
preview PNGs. Every file is written under a temporary name and renamed when complete; a failed
or stopped run removes its unfinished files (complete segments and frame files stay for
``--resume``, guarded by :func:`settings_hash`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
from pathlib import Path
from types import TracebackType

import numpy as np

from . import __version__
from .config import PipelineConfig
from .errors import OutputError
from .io.exr import depth_from_disparity, write_disparity_exr
from .io.frames import write_image
from .io.segments import FrameFolderState, SegmentedVideo
from .io.source import SourceInfo
from .outputs import Frame, OutputPlan, Sink, Stream
from .preview import frame_previews

__all__ = ["settings_hash", "open_sinks", "VideoSink", "ImageSink", "ExrSink", "PreviewSink"]


def settings_hash(cfg: PipelineConfig, info: SourceInfo, extra: str = "") -> str:
    """sha256 (16 hex) of everything that shapes the output frames: the whole config but the
    ``resume`` flag, the input files' sizes, the source description, the package version and
    ``extra`` (not ``--segment``, ``--on-bad-frame``, the runtime settings or previews). Give ``cfg`` with its
    resolved range (the one ``--range auto`` chose): the settings are compared, not the flags that
    led to them."""
    d = dataclasses.asdict(cfg)
    d["resume"].pop("resume", None)
    d["resume"].pop("segment", None)  # which block a job computes does not change the frames
    # the good frames are the same under either policy: a run stopped at a bad frame can be
    # resumed with --on-bad-frame repeat
    d["input"].pop("on_bad_frame", None)
    d.pop("runtime", None)  # threads do not change the outputs
    rng = cfg.disparity.range
    d["disparity"]["range"] = None if rng is None else [float(rng.dmin), float(rng.dmax)]
    for k in ("preview", "preview_every"):  # previews do not change the outputs
        d["output"].pop(k, None)
    sizes = [p.stat().st_size if p.is_file() else None for p in map(Path, cfg.input.paths)]
    src = (info.kind, info.eye_width, info.eye_height, str(info.fps), info.frame_count, str(info.layout))
    blob = json.dumps([d, sizes, src, __version__, extra], sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def _mkdir(path: Path) -> None:
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError(f"cannot create the output folder {path}: {e.strerror or e}") from None


class _Base:
    stage = "encode"

    def __enter__(self) -> _Base:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        return None


class VideoSink(_Base):
    """A video at the selection's frame rate (``fps / step``, so the duration and the copied audio
    stay in sync), written in segments under ``<path>.parts/`` and joined with the audio (from
    ``--start``, cut at the video's end) when the run succeeds. A failed or stopped run keeps the
    complete segments for ``--resume``."""

    def __init__(
        self,
        stream: Stream,
        info: SourceInfo,
        size: tuple[int, int],
        cfg: PipelineConfig,
        fingerprint: str,
        shared: bool = False,
    ):
        self.stream = stream
        self.video = SegmentedVideo(
            stream.path,
            info,
            size,
            cfg.resume.segment_frames,
            fingerprint,
            cfg.resume.resume,
            codec=stream.codec,
            stereo=stream.stereo,
            shared=shared,
            crf=cfg.output.crf,
            preset=cfg.output.encoder_preset,
        )

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.video.finish()
        else:
            self.video.abort()

    def done(self, p: int) -> bool:
        return self.video.done(p)

    def write(self, p: int, frame: Frame) -> None:
        if not self.video.done(p):
            self.video.write(p, self.stream.compose(frame.views))


class ImageSink(_Base):
    """One image file (single-frame sources) or an image sequence folder (each file atomic;
    with ``--resume`` the complete ones are kept)."""

    def __init__(
        self,
        stream: Stream,
        plan: OutputPlan,
        info: SourceInfo,
        size: tuple[int, int],
        cfg: PipelineConfig,
        fingerprint: str,
        shared: bool = False,
    ):
        self.stream, self.plan, self.info, self.size = stream, plan, info, size
        self.state = None
        if stream.kind == "sequence":
            _mkdir(stream.path)
            self.state = FrameFolderState(stream.path, fingerprint, cfg.resume.resume, shared)

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None and self.state is not None:
            self.state.finish()

    def _path(self, p: int) -> Path:
        path = self.stream.path
        if self.stream.kind == "sequence":
            assert self.plan.names is not None
            path = path / f"{self.plan.names.view(p)}{self.plan.image_ext}"
        return path

    def done(self, p: int) -> bool:
        return self.state is not None and self.state.complete(self._path(p), *self.size)

    def write(self, p: int, frame: Frame) -> None:
        if not self.done(p):
            img = self.stream.compose(frame.views)
            if self.plan.grey:  # a grey input stays grey: one channel
                img = img.mean(axis=2, keepdims=True)
            write_image(self._path(p), img, self.plan.image_dtype)


class ExrSink(_Base):
    """``<name>.<frame:06d>.exr`` per frame with the requested channel sets (complete ones kept
    with ``--resume``)."""

    stage = "export"

    def __init__(
        self, plan: OutputPlan, cfg: PipelineConfig, info: SourceInfo, fingerprint: str, shared: bool = False
    ):
        assert plan.exr_dir is not None
        self.dir, self.plan, self.cfg, self.info = plan.exr_dir, plan, cfg, info
        _mkdir(self.dir)
        self.state = FrameFolderState(self.dir, fingerprint, cfg.resume.resume, shared)

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.state.finish()

    def _path(self, p: int) -> Path:
        assert self.plan.names is not None
        return self.dir / f"{self.plan.names.exr(p)}.exr"

    def done(self, p: int) -> bool:
        return self.state.complete(self._path(p), self.info.eye_width, self.info.eye_height)

    def write(self, p: int, frame: Frame) -> None:
        if self.done(p):
            return
        cam, channels = self.cfg.camera, self.cfg.output.export
        meta = {"stereo2view/frame": str(frame.pair.index)}
        depth = None
        if "depth" in channels:
            assert cam.focal_px is not None and cam.baseline is not None  # checked by PipelineConfig
            depth = depth_from_disparity(
                frame.disparity.left, cam.focal_px, cam.baseline, cam.disparity_at_infinity
            )
            meta.update(
                {
                    "stereo2view/focal_px": f"{cam.focal_px:g}",
                    "stereo2view/baseline": f"{cam.baseline:g}",
                    "stereo2view/disparity_at_infinity": f"{cam.disparity_at_infinity:g}",
                }
            )
        write_disparity_exr(self._path(p), frame.disparity, channels, depth=depth, metadata=meta)


class PreviewSink(_Base):
    """``--preview``: PNGs of :func:`stereo2view.preview.frame_previews` for selection positions
    0, ``every``, ``2 * every``..., ``<name>.<frame:06d>.<kind>.png`` (kind: disparity,
    confidence, mask, views, sheet). Default ``every``: about 5 previews over a known frame count
    (each frame when there are at most 5), else every 250th frame. Positions count from the
    selection's start, not from a segment's, so ``--segment``/Ray runs preview the same frames as
    one process. Nothing to resume."""

    stage = "export"

    def __init__(self, plan: OutputPlan, cfg: PipelineConfig, total: int | None):
        assert plan.preview_dir is not None
        self.dir, self.names = plan.preview_dir, plan.names
        self.every = cfg.output.preview_every or (max(1, -(-total // 5)) if total else 250)

    def __enter__(self) -> PreviewSink:
        _mkdir(self.dir)
        return self

    def done(self, p: int) -> bool:
        return True

    def write(self, p: int, frame: Frame) -> None:
        if p % self.every:
            return
        for kind, img in frame_previews(frame.pair, frame.disparity, frame.views).items():
            assert self.names is not None
            path = self.dir / f"{self.names.preview(p)}.{kind}.png"
            write_image(path, img.astype(np.float32) / 255.0, np.uint8)


def open_sinks(
    stack: contextlib.ExitStack,
    plan: OutputPlan,
    cfg: PipelineConfig,
    info: SourceInfo,
    fingerprint: str,
    n_views: int,
    shared: bool = False,
) -> list[Sink]:
    """One entered sink per output of ``plan`` (streams, then EXRs, then previews); ``stack``
    closes them (finishing on success, discarding the unfinished on an exception). ``shared``:
    this process writes some segments of outputs other processes write too (``--segment``, Ray
    workers): nothing is joined or cleaned up at the end (``stereo2view join`` does it)."""
    sinks: list[Sink] = []

    def add(sink: Sink) -> None:
        stack.enter_context(sink)  # type: ignore[arg-type]  # a Sink is a context manager
        sinks.append(sink)

    for s in plan.streams:
        size = s.frame_size(info, n_views)
        if s.kind == "video":
            add(VideoSink(s, info, size, cfg, fingerprint, shared))
        else:
            add(ImageSink(s, plan, info, size, cfg, fingerprint, shared))
    if plan.exr_dir is not None:
        add(ExrSink(plan, cfg, info, fingerprint, shared))
    if plan.preview_dir is not None:
        add(PreviewSink(plan, cfg, info.frame_count))
    return sinks

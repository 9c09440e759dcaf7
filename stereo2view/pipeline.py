"""The end-to-end job: decode -> disparity -> synthesis -> encode / export, frame by frame.

This is the only module that knows every stage. :func:`run` takes a
:class:`~stereo2view.config.PipelineConfig` and streams the source one
:class:`~stereo2view.types.StereoPair` at a time (memory does not grow with the number of
frames): disparity from the registered backend, views at the configured positions, then every
output sink gets the frame. Progress is reported through an injected callback and a
``threading.Event`` stops the run between frames (the CLI maps Ctrl-C onto it).

Outputs (see docs/usage.md): packed stereo (``sbs``/``hsbs``/``tab``/``htab``, two views),
a Looking Glass ``quilt``, ``separate`` streams per view, ``frames`` (one image sequence folder
per view) and EXR exports ``<name>.<frame:06d>.exr``. Video sources give videos (input fps, audio
copied), frame sources give images (input format and bit depth kept). Every file is written under
a temporary name and renamed when complete; a failed or stopped run removes its temporary files.
"""

from __future__ import annotations

import contextlib
import logging
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from threading import Event
from typing import Any

import cv2
import numpy as np

from .config import STEREO_PACKS, PipelineConfig
from .disparity.autorange import estimate_input_range
from .disparity.base import create_backend
from .displays import compose_quilt, quilt_codec, quilt_spec, resize_for_views
from .errors import Cancelled, InputError, OutputError, S2VError
from .io.exr import depth_from_disparity, write_disparity_exr
from .io.frames import find_frames, image_extensions, write_image
from .io.layouts import Layout, anaglyph, default_quilt_grid, pack_pair, quilt
from .io.source import SourceInfo, open_stereo_source
from .io.video import VIDEO_EXTENSIONS
from .preview import frame_previews
from .resume import FrameFolderState, SegmentedVideo, settings_hash
from .synthesis.views import synthesize_views
from .temporal import TemporalFilter
from .types import Disparity, DisparityRange, StereoPair, View

log = logging.getLogger(__name__)

__all__ = ["RunResult", "OutputPlan", "plan_outputs", "run"]

ProgressFn = Callable[[int, "int | None"], None]

_KEEP_VIDEO_EXT = (".mp4", ".mkv", ".mov", ".m4v")
_IMAGE_EXT_FOR = {".jps": ".png"}  # formats with a packing convention of their own -> neutral


@dataclass(frozen=True)
class RunResult:
    """What a run wrote. ``seconds``: wall time per stage (decode, disparity, synthesis,
    encode, export). ``range``: the disparity range searched."""

    outputs: tuple[Path, ...]
    frames: int
    seconds: dict[str, float]
    range: DisparityRange
    backend: str
    positions: tuple[float, ...]
    kept: int = 0  # frames of an interrupted run kept by --resume (not written again)


# ---------------------------------------------------------------------------------------------
# Output planning (pure: paths and what goes where; nothing is written)


@dataclass(frozen=True)
class Stream:
    """One output stream: ``compose(views) -> image`` written as a video file, a single image or
    an image sequence folder at ``path``."""

    path: Path
    kind: str  # "video" | "image" | "sequence"
    compose: Callable[[Sequence[View]], np.ndarray]
    label: str
    codec: str | None = None  # video encoder; None = the container's default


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


_EYE_TAG = re.compile(r"[_.\- ](l|r|left|right)$", re.IGNORECASE)


def output_stem(info: SourceInfo) -> str:
    """Stem naming the outputs: the input stem, without an eye tag for left/right inputs."""
    stem = info.input_stem
    if info.kind in ("pair", "two_videos"):
        stem = _EYE_TAG.sub("", stem) or stem
    return stem


def _is_file_name(path: Path) -> bool:
    """``-o`` names a file (known media extension, not an existing folder), else a folder."""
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


def plan_outputs(cfg: PipelineConfig, info: SourceInfo, image_ext: str = ".png") -> OutputPlan:
    """Decide every output path for ``cfg`` and a source described by ``info``; writes nothing.

    Raises ``S2VError`` for impossible requests (``-o file.mkv`` for several outputs, a file
    name of the wrong kind).
    """
    positions = cfg.views.positions
    n = len(positions)
    pack = _resolve_pack(cfg.output.pack, n, info)
    is_video = info.kind in ("video", "two_videos")
    single_frame = info.kind in ("pair", "packed_image")
    stem = output_stem(info)
    base = f"{stem}_s2v"

    # Half-packed inputs (HSBS/HTAB) give squeezed views: packed back into the same half layout
    # they are only concatenated; every other output gets them at their displayed size.
    squeezed = info.layout if info.layout is not None and info.layout.half else None
    show = partial(_unsqueeze, layout=squeezed)
    specs: list[tuple[str, Callable[[Sequence[View]], np.ndarray], str]] = []  # (suffix, compose, label)
    render_size = None
    if pack in STEREO_PACKS:
        if n != 2:
            raise S2VError(f"--pack {pack} needs exactly two view positions, got {n}")
        if squeezed is not None and pack == squeezed.value:
            axis = 1 if squeezed.horizontal else 0
            compose = lambda vs: np.concatenate([vs[0].image, vs[1].image], axis=axis)  # noqa: E731
        else:
            compose = lambda vs: pack_pair(show(vs[0].image), show(vs[1].image), pack)  # noqa: E731
        specs.append((f"_{pack}", compose, pack))
    elif pack == "anaglyph":
        if n != 2:
            raise S2VError(f"--pack anaglyph needs exactly two view positions, got {n}")
        compose = lambda vs: anaglyph(show(vs[0].image), show(vs[1].image))  # noqa: E731
        specs.append(("_anaglyph", compose, "red-cyan anaglyph (Dubois)"))
    elif pack == "quilt" and (qspec := _display_quilt(cfg, info, n)) is not None:
        render_size = qspec.render_size
        specs.append(
            (
                qspec.suffix,
                lambda vs: compose_quilt([v.image for v in vs], qspec),
                f"quilt {qspec.cols}x{qspec.rows} at {qspec.width}x{qspec.height}, views {render_size[0]}x"
                f"{render_size[1]} ({qspec.fit})",
            )
        )
    elif pack == "quilt":
        cols, rows = cfg.output.quilt_grid or default_quilt_grid(n)
        if cols * rows < n:
            raise S2VError(f"{n} views do not fit a {cols}x{rows} quilt (--quilt-grid)")
        h, w = show(np.zeros((info.eye_height, info.eye_width, 1), np.float32)).shape[:2]
        specs.append(
            (
                f"_qs{cols}x{rows}a{w / h:.4g}",
                lambda vs: quilt([show(v.image) for v in vs], cols, rows)[0],
                f"quilt {cols}x{rows}",
            )
        )
    elif pack in ("separate", "frames"):
        digits = len(str(n - 1))
        for i, p in enumerate(positions):
            specs.append(
                (f"_view{i:0{digits}d}", lambda vs, k=i: show(vs[k].image), f"view {i} (position {p:g})")
            )

    if is_video and pack != "frames":
        kind, ext, dtype = "video", _video_ext(cfg.input.paths[0]), np.dtype(np.uint8)
    elif single_frame:
        kind, ext, dtype = "image", image_ext, np.dtype(info.dtype)
    else:
        kind = "sequence"
        ext, dtype = (".png", np.dtype(np.uint8)) if is_video else (image_ext, np.dtype(info.dtype))
    exports = cfg.output.export

    out = cfg.output.path
    streams: list[Stream] = []
    if out is not None and _is_file_name(out):
        wanted = VIDEO_EXTENSIONS if kind == "video" else image_extensions()
        if len(specs) != 1 or kind == "sequence" or out.suffix.lower() not in wanted:
            what = (
                f"{len(specs)} outputs"
                if len(specs) > 1
                else "EXRs only"
                if not specs
                else "an image sequence"
                if kind == "sequence"
                else f"{'a video' if kind == 'video' else 'an image'}"
            )
            raise S2VError(
                f"-o {out}: this run writes {what}; give "
                f"{'a folder' if len(specs) != 1 or kind == 'sequence' else 'a matching file name'}"
            )
        codec = _codec_for(kind, render_size, specs[0][1])
        streams.append(Stream(out, kind, specs[0][1], specs[0][2], codec))
        folder, exr_name = out.parent, out.stem
    else:
        if out is not None:
            folder = out
        else:
            here = Path(cfg.input.paths[0]).absolute().parent
            folder = here if len(specs) == 1 and not exports else here / base
        exr_name = stem
        for suffix, compose, label in specs:
            path = folder / (f"{base}{suffix}" if kind == "sequence" else f"{base}{suffix}{ext}")
            streams.append(Stream(path, kind, compose, label, _codec_for(kind, render_size, compose)))
    # --preview: "preview/" inside an output folder; beside a single output file (or next to the
    # input) a folder of its own, "<name>_preview/".
    preview_dir = None
    if cfg.output.preview:
        if out is not None and _is_file_name(out):
            preview_dir = out.parent / f"{out.stem}_preview"
        elif out is None and folder == Path(cfg.input.paths[0]).absolute().parent:
            preview_dir = folder / f"{base}_preview"
        else:
            preview_dir = folder / "preview"
    return OutputPlan(
        pack=pack,
        streams=tuple(streams),
        exr_dir=folder if exports else None,
        exr_name=exr_name,
        image_ext=ext,
        image_dtype=dtype,
        frame_names=tuple(info.frame_names) if info.frame_names and not is_video else None,
        preview_dir=preview_dir,
        render_size=render_size,
    )


def _display_quilt(cfg: PipelineConfig, info: SourceInfo, n: int):
    """The display quilt of ``--quilt`` / ``--quilt-size`` (``None``: the full-size legacy quilt)."""
    o = cfg.output
    if o.quilt is None and o.quilt_size is None:
        return None
    half = info.layout if info.layout is not None and info.layout.half else None
    sw = info.eye_width * (2 if half is not None and half.horizontal else 1)  # displayed size
    sh = info.eye_height * (2 if half is not None and not half.horizontal else 1)
    return quilt_spec(n, (sw, sh), o.quilt, o.quilt_grid, o.quilt_size, o.quilt_fit)


def _codec_for(kind: str, render_size, compose) -> str | None:
    """Display quilt videos get the encoder that can carry their size (:func:`quilt_codec`)."""
    if kind != "video" or render_size is None:
        return None
    w, h = render_size
    q = compose([View(np.zeros((h, w, 3), np.float32), np.zeros((h, w), bool), 0.0)])
    return quilt_codec(q.shape[1], q.shape[0])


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


# ---------------------------------------------------------------------------------------------
# Sinks (they own the open files; the ExitStack in run() closes or discards them)


class _VideoSink:
    """A video at the selection's frame rate (``fps / step``, so the duration and the copied audio
    stay in sync), written in segments under ``<path>.parts/`` and joined with the audio (from
    ``--start``, cut at the video's end) when the run succeeds (:mod:`stereo2view.resume`).
    A failed or stopped run keeps the complete segments for ``--resume``."""

    def __init__(
        self,
        stream: Stream,
        info: SourceInfo,
        frame_size: tuple[int, int],
        cfg: PipelineConfig,
        fingerprint: str,
    ):
        self.stream = stream
        self.video = SegmentedVideo(
            stream.path, info, frame_size, cfg.resume.segment_frames, fingerprint, cfg.resume.resume,
            codec=stream.codec,
        )

    def __enter__(self):
        return self

    def __exit__(self, exc_type, *exc):
        if exc_type is None:
            self.video.finish()
        else:
            self.video.abort()
        return False

    def done(self, p: int) -> bool:
        return self.video.done(p)

    def write(self, p: int, pair: StereoPair, views: Sequence[View]) -> None:
        if not self.video.done(p):
            self.video.write(p, self.stream.compose(views))


class _ImageSink:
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
    ):
        self.stream, self.plan, self.info, self.size = stream, plan, info, size
        self.state = None
        if stream.kind == "sequence":
            _mkdir(stream.path)
            self.state = FrameFolderState(stream.path, fingerprint, cfg.resume.resume)

    def __enter__(self):
        return self

    def __exit__(self, exc_type, *exc):
        if exc_type is None and self.state is not None:
            self.state.finish()
        return False

    def _path(self, p: int) -> Path:
        path = self.stream.path
        if self.stream.kind == "sequence":
            names = self.plan.frame_names
            name = names[p] if names else f"{self.plan.exr_name}.{self.info.start + p * self.info.step:06d}"
            path = path / f"{name}{self.plan.image_ext}"
        return path

    def done(self, p: int) -> bool:
        return self.state is not None and self.state.complete(self._path(p), *self.size)

    def write(self, p: int, pair: StereoPair, views: Sequence[View]) -> None:
        if not self.done(p):
            write_image(self._path(p), self.stream.compose(views), self.plan.image_dtype)


class _ExrSink:
    """``<name>.<frame:06d>.exr`` per frame with the requested channel sets (complete ones kept
    with ``--resume``)."""

    def __init__(self, plan: OutputPlan, cfg: PipelineConfig, info: SourceInfo, fingerprint: str):
        self.plan, self.cfg, self.info = plan, cfg, info
        _mkdir(plan.exr_dir)
        self.state = FrameFolderState(plan.exr_dir, fingerprint, cfg.resume.resume)

    def __enter__(self):
        return self

    def __exit__(self, exc_type, *exc):
        if exc_type is None:
            self.state.finish()
        return False

    def _path(self, p: int) -> Path:
        return self.plan.exr_dir / f"{self.plan.exr_name}.{self.info.start + p * self.info.step:06d}.exr"

    def done(self, p: int) -> bool:
        return self.state.complete(self._path(p), self.info.eye_width, self.info.eye_height)

    def write(self, p: int, pair: StereoPair, disp: Disparity) -> None:
        if self.done(p):
            return
        cam, channels = self.cfg.camera, self.cfg.output.export
        meta = {"stereo2view/frame": str(pair.index)}
        depth = None
        if "depth" in channels:
            depth = depth_from_disparity(disp.left, cam.focal_px, cam.baseline, cam.disparity_at_infinity)
            meta.update(
                {
                    "stereo2view/focal_px": f"{cam.focal_px:g}",
                    "stereo2view/baseline": f"{cam.baseline:g}",
                    "stereo2view/disparity_at_infinity": f"{cam.disparity_at_infinity:g}",
                }
            )
        write_disparity_exr(self._path(p), disp, channels, depth=depth, metadata=meta)


class _PreviewSink:
    """``--preview``: PNGs of :func:`stereo2view.preview.frame_previews` for the first processed
    frame and every ``every``-th after it, ``<name>.<frame:06d>.<kind>.png`` (kind: disparity,
    confidence, mask, views, sheet). Default ``every``: about 5 previews over a known frame count
    (each frame when there are at most 5), else every 250th frame."""

    def __init__(self, plan: OutputPlan, cfg: PipelineConfig, total: int | None):
        self.dir, self.name, self.count = plan.preview_dir, plan.exr_name, 0
        self.every = cfg.output.preview_every or (max(1, -(-total // 5)) if total else 250)

    def __enter__(self):
        _mkdir(self.dir)
        return self

    def __exit__(self, *exc):
        return False

    def write(self, pair: StereoPair, disp: Disparity, views: Sequence[View]) -> None:
        k, self.count = self.count, self.count + 1
        if k % self.every:
            return
        for kind, img in frame_previews(pair, disp, views).items():
            path = self.dir / f"{self.name}.{pair.index:06d}.{kind}.png"
            write_image(path, img.astype(np.float32) / 255.0, np.uint8)


def _first_missing(writers: Sequence[Any], total: int | None) -> int:
    """First selection position some output still lacks (all complete: ``total``)."""
    p = 0
    while (total is None or p < total) and writers and all(w.done(p) for w in writers):
        p += 1
    return p


def _frames_from(source, ic, start: int, total: int | None):
    """The source's pairs from selection position ``start`` on (a fresh source past the skipped
    frames: they are decoded but not converted)."""
    if start == 0:
        return iter(source)
    if total is not None and start >= total:
        return iter(())
    try:
        src = open_stereo_source(
            [str(p) for p in ic.paths],
            layout=ic.layout,
            swap_eyes=ic.swap_eyes,
            start=ic.start + start * ic.step,
            frames=None if ic.frames is None else ic.frames - start,
            step=ic.step,
        )
    except InputError:  # nothing left after the complete part
        return iter(())
    return iter(src)


def _mkdir(path: Path) -> None:
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError(f"cannot create the output folder {path}: {e.strerror or e}") from None


# ---------------------------------------------------------------------------------------------
# Run


def _frame_size(stream: Stream, info: SourceInfo, n_views: int) -> tuple[int, int]:
    """Output frame ``(width, height)`` of a stream, from a blank composition."""
    h, w = info.eye_height, info.eye_width
    blank = View(np.zeros((h, w, 3), np.float32), np.zeros((h, w), bool), 0.0)
    img = stream.compose([blank] * max(n_views, 1))
    return img.shape[1], img.shape[0]


def run(cfg: PipelineConfig, progress: ProgressFn | None = None, stop: Event | None = None) -> RunResult:
    """Run the whole job described by ``cfg``; returns what was written.

    ``progress(done, total)`` is called once before the first frame (``done = 0``) and after every
    frame (``total`` is ``None`` when the source cannot tell). When ``stop`` is set the run stops
    before the next frame, removes the outputs it had not finished (complete EXR/image files
    already written stay) and raises
    :class:`~stereo2view.errors.Cancelled`. Bad input and unwritable outputs raise
    :class:`~stereo2view.errors.S2VError` subclasses.
    """
    ic = cfg.input
    seconds = dict.fromkeys(("decode", "disparity", "synthesis", "encode", "export"), 0.0)
    try:
        backend = create_backend(cfg.disparity.model, **dict(cfg.disparity.options))
    except S2VError:
        raise
    except ValueError as e:
        raise S2VError(str(e)) from None
    with open_stereo_source(
        [str(p) for p in ic.paths],
        layout=ic.layout,
        swap_eyes=ic.swap_eyes,
        start=ic.start,
        frames=ic.frames,
        step=ic.step,
    ) as source:
        info = source.info
        drange = cfg.disparity.range_for(info.eye_width)
        if cfg.disparity.range is None:  # no --range, or --range auto; drange is the fallback
            drange = estimate_input_range(ic, info, fallback=drange).range
        plan = plan_outputs(cfg, info, input_image_ext(cfg, info) if info.kind != "video" else ".png")
        positions = cfg.views.positions if plan.streams else ()
        tfilter = TemporalFilter(cfg.temporal) if cfg.temporal.active_for(info.kind) else None
        total = info.frame_count
        log.info(
            "%s: %s, %dx%d per eye%s, %s frame(s); range %s, model %s; %d view(s) at %s; pack %s",
            output_stem(info),
            info.kind,
            info.eye_width,
            info.eye_height,
            f", {info.layout.value}" if info.layout is not None else "",
            total or "?",
            drange,
            cfg.disparity.model,
            len(positions),
            " ".join(f"{p:g}" for p in positions) or "-",
            plan.pack,
        )
        log.info("temporal filter %s", "on" if tfilter is not None else "off")
        for s in plan.streams:
            log.info("output %s -> %s", s.label, s.path)
        if plan.exr_dir is not None:
            log.info(
                "EXR (%s) -> %s", ",".join(cfg.output.export), plan.exr_dir / f"{plan.exr_name}.NNNNNN.exr"
            )
        if plan.preview_dir is not None:
            log.info("preview PNGs -> %s", plan.preview_dir / f"{plan.exr_name}.NNNNNN.<kind>.png")

        fingerprint = settings_hash(cfg, info, extra=str(drange))
        seg = cfg.resume.segment_frames
        done = kept = 0
        with contextlib.ExitStack() as stack:
            sinks: list[Any] = []
            for s in plan.streams:
                size = _frame_size(s, info, len(positions))
                if s.kind == "video":
                    sinks.append(stack.enter_context(_VideoSink(s, info, size, cfg, fingerprint)))
                else:
                    sinks.append(stack.enter_context(_ImageSink(s, plan, info, size, cfg, fingerprint)))
            exr = (
                stack.enter_context(_ExrSink(plan, cfg, info, fingerprint))
                if plan.exr_dir is not None
                else None
            )
            preview = (
                stack.enter_context(_PreviewSink(plan, cfg, total)) if plan.preview_dir is not None else None
            )
            writers = [*sinks, *([exr] if exr is not None else [])]
            first = _first_missing(writers, total) if cfg.resume.resume else 0
            # Work restarts at a segment boundary, where the temporal filter restarts anyway, so
            # a resumed run writes exactly what an uninterrupted one would.
            start = (first // seg) * seg
            if start:
                log.info("resuming at frame %d of the selection (%d complete before it)", start, first)
            frames = _frames_from(source, ic, start, total)
            done = start
            kept = first
            if progress is not None:
                progress(done, total)
            while True:
                if stop is not None and stop.is_set():
                    raise Cancelled(
                        f"interrupted after {done} frame(s); complete segments/frames kept "
                        "(rerun with --resume to continue)"
                    )
                t0 = time.perf_counter()
                pair = next(frames, None)
                t1 = time.perf_counter()
                seconds["decode"] += t1 - t0
                if pair is None:
                    break
                p = done
                if tfilter is not None and p % seg == 0:
                    tfilter.reset()
                skip = bool(writers) and all(w.done(p) for w in writers)
                if skip and tfilter is None:
                    done += 1
                    continue
                disp = backend.estimate(pair, drange)
                if tfilter is not None:
                    disp = tfilter(pair, disp)
                t2 = time.perf_counter()
                seconds["disparity"] += t2 - t1
                if skip:  # estimated only to warm the temporal filter up
                    done += 1
                    continue
                vpair, vdisp = (pair, disp) if plan.render_size is None else resize_for_views(
                    pair, disp, plan.render_size
                )
                views = synthesize_views(vpair, vdisp, positions, cfg.synthesis) if positions else []
                t3 = time.perf_counter()
                seconds["synthesis"] += t3 - t2
                for sink in sinks:
                    sink.write(p, pair, views)
                t4 = time.perf_counter()
                seconds["encode"] += t4 - t3
                if exr is not None:
                    exr.write(p, pair, disp)
                if preview is not None:
                    preview.write(pair, disp, views)
                seconds["export"] += time.perf_counter() - t4
                done += 1
                if progress is not None:
                    progress(done, total)
            if done == 0:
                raise S2VError("no frames decoded (check --start/--frames/--step against the input)")
            t5 = time.perf_counter()
        seconds["encode"] += time.perf_counter() - t5  # closing the videos flushes the encoders
    if total is not None and done != total:
        log.info("decoded %d frame(s); the container announced %d", done, total)
    log.info("done: %d frame(s); %s", done, ", ".join(f"{k} {v:.2f}s" for k, v in seconds.items()))
    return RunResult(plan.paths, done, seconds, drange, cfg.disparity.model, tuple(positions), kept)

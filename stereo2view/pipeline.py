"""The end-to-end job: decode -> disparity -> synthesis -> encode / export, frame by frame.

This is the only module that knows every stage. :func:`run` takes a
:class:`~stereo2view.config.PipelineConfig` and works in three steps: **plan** (open the input,
choose the search range, decide every output with :func:`stereo2view.outputs.plan_outputs`, so
an impossible request fails before the first frame), **sinks** (open one writer per output,
:func:`stereo2view.sinks.open_sinks`) and **loop** (stream the source one
:class:`~stereo2view.types.StereoPair` at a time, memory flat in the number of frames: disparity
from the registered backend, the temporal filter, views at the configured positions, then every
sink gets the frame; decoding runs ahead and views + sinks behind in their own threads,
:mod:`stereo2view.stages`, so the stages overlap). Progress is reported through an injected callback and a
``threading.Event`` stops the run between frames (the CLI maps Ctrl-C onto it).

Outputs and names: :mod:`stereo2view.outputs` and docs/usage.md. Video sources give videos
(input fps, audio copied), frame sources give images (input format and bit depth kept).
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from threading import Event

import numpy as np

from ._text import plural
from .analysis import frame_disparities
from .config import PipelineConfig
from .convergence import auto_convergence, budget_positions, shift_view, view_shift
from .disparity.autorange import estimate_range, sample_selection, stereo_evidence
from .disparity.base import DisparityBackend, backend_accepts, backend_default, create_backend
from .disparity.vertical import RowOffset, fit_row_offset
from .displays import resize_for_views
from .errors import Cancelled, InputError, S2VError
from .io.segments import segment_count
from .io.source import PairMaker, SourceInfo, StereoSource
from .outputs import Frame, OutputPlan, Sink, input_image_ext, output_stem, plan_outputs
from .sinks import open_sinks, settings_hash
from .stages import OrderedWorker, prefetch
from .synthesis.views import synthesize_views
from .temporal import Motion, MotionTracker, TemporalFilter
from .temporal_prior import PriorChain
from .threads import limit_this_thread, thread_limits
from .types import Disparity, DisparityRange, StereoPair

log = logging.getLogger(__name__)

__all__ = [
    "RunResult",
    "run",
    "search_range",
    "check_stereo",
    "block_segments",
    "warmup_frames",
    "prepare",
    "Settled",
]

ProgressFn = Callable[[int, "int | None"], None]
STAGES = ("decode", "disparity", "synthesis", "encode", "export")


@dataclass(frozen=True)
class RunResult:
    """What a run wrote. ``seconds``: wall time per stage (decode, disparity, synthesis,
    encode, export). ``range``: the disparity range searched. ``repeated``: frames written
    from the previous good frame because the source's could not be decoded
    (``--on-bad-frame repeat``)."""

    outputs: tuple
    frames: int
    seconds: dict[str, float]
    range: DisparityRange
    backend: str
    positions: tuple[float, ...]
    kept: int = 0  # frames of an interrupted run kept by --resume (not written again)
    repeated: int = 0


def _backend(cfg: PipelineConfig) -> DisparityBackend:
    """The configured backend; a bad name or bad ``options`` is the user's error."""
    d = cfg.disparity
    kwargs = dict(d.options)
    if backend_accepts(d.model, "device"):
        kwargs.setdefault("device", d.device)
    try:
        return create_backend(d.model, **kwargs)
    except (TypeError, ValueError) as e:  # unknown model, or options the factory rejects
        what = f" with options {dict(d.options)}" if d.options else ""
        raise S2VError(f"--model {d.model}{what}: {e}") from None


def _sample_pairs(cfg: PipelineConfig, info: SourceInfo) -> list[StereoPair]:
    """5 pairs spread over the selection (videos: over its first 10 s)."""
    fps = float(info.output_fps) if info.output_fps else None
    offset, count, stride = sample_selection(info.frame_count, 5, info.kind in ("video", "two_videos"), fps)
    with cfg.input.open(skip=offset, count=count, stride=stride) as src:
        return list(src)


def search_range(
    cfg: PipelineConfig, info: SourceInfo, samples: list[StereoPair] | None = None
) -> DisparityRange:
    """The range to search: the configured one, else the automatic estimate from a few pairs
    spread over the selection (``samples``, else :func:`_sample_pairs`; falling back to the
    default range for the eye width)."""
    drange = cfg.disparity.range_for(info.eye_width)
    if cfg.disparity.range is not None:
        return drange
    est = estimate_range(samples if samples is not None else _sample_pairs(cfg, info), fallback=drange)
    est.announce()
    return est.range


def check_stereo(info: SourceInfo, samples: list[StereoPair]) -> None:
    """A layout guessed from the aspect ratio alone must give halves that look like a stereo pair
    (:func:`~stereo2view.disparity.autorange.stereo_evidence`); else :class:`InputError` (a 2D
    video is not converted into scrambled views). An explicit ``--layout`` skips the check."""
    if info.layout_source != "aspect ratio" or info.layout is None:
        return
    ev = stereo_evidence(samples)
    log.debug("stereo evidence: %s", ev.describe())
    if not ev.stereo:
        name = info.paths[0].name if info.paths else info.input_stem
        halves = "halves" if info.layout.horizontal else "top and bottom"
        w, h = info.eye_width, info.eye_height
        w, h = (2 * w, h) if info.layout.horizontal else (w, 2 * h)  # the packed frame
        raise InputError(
            f"{name}: the {halves} do not look like a stereo pair ({ev.describe()}; a stereo pair "
            f"has most on agreeing rows): is it a 2D video? Its layout {info.layout.value} was only "
            f"guessed from the {w}x{h} aspect ratio; give --layout {info.layout.value} (or "
            "sbs/tab/htab) to convert it anyway"
        )


def depth_controls(
    cfg: PipelineConfig, info: SourceInfo, positions: tuple[float, ...], samples: list[StereoPair]
) -> tuple[tuple[float, ...], float]:
    """``(positions, convergence px)`` after ``--convergence`` and ``--max-parallax``
    (:mod:`stereo2view.convergence`), from the disparities of ``samples`` where needed."""
    v = cfg.views
    if v.convergence is None and v.max_parallax is None:
        return positions, 0.0
    values = np.zeros(0, np.float32)
    if v.convergence == "auto" or v.max_parallax is not None:
        values = np.concatenate([frame_disparities(p) for p in samples]) if samples else values
    if v.convergence == "auto":
        if values.size == 0:
            raise InputError("--convergence auto: no disparities found on the sampled frames; give PX")
        convergence = auto_convergence(values)
        how = "auto: the nearest large object"
    else:
        convergence, how = float(v.convergence or 0.0), "given"
    scale = 1.0
    if v.max_parallax is not None:
        positions, scale = budget_positions(positions, values, info.eye_width, convergence, v.max_parallax)
    log.info(
        "convergence %g px (%s)%s",
        convergence,
        how,
        f"; max parallax {v.max_parallax:g} %: positions {' '.join(f'{p:g}' for p in positions)} "
        f"(depth scaled by {scale:g})"
        if v.max_parallax is not None
        else "",
    )
    return positions, convergence


def _layout_text(info: SourceInfo) -> str:
    """``, hsbs (aspect ratio guess), left eye first`` for the plan's log line."""
    first = "right eye first" if info.swap_eyes else "left eye first"
    if info.layout is None:
        return (
            f", separate eyes, {'right' if info.swap_eyes else 'left'} input first"
            if info.kind != "frames"
            else ""
        )
    src = f" from the {info.layout_source}" if info.layout_source else ""
    if info.layout_source == "aspect ratio":
        src = " guessed from the aspect ratio"
    return f", {info.layout.value}{src}, {first}"


def _log_plan(
    cfg: PipelineConfig, info: SourceInfo, plan: OutputPlan, drange: DisparityRange, tfilter
) -> None:
    positions = cfg.views.positions if plan.streams else ()
    log.info(
        "%s: %s, %dx%d per eye%s, %s; range %s, model %s; %s at %s; pack %s",
        output_stem(info),
        info.kind,
        info.eye_width,
        info.eye_height,
        _layout_text(info),
        plural(info.frame_count, "frame"),
        drange,
        cfg.disparity.model,
        plural(len(positions), "view"),
        " ".join(f"{p:g}" for p in positions) or "-",
        plan.pack,
    )
    log.info("temporal filter %s", "on" if tfilter is not None else "off")
    for s in plan.streams:
        log.info("output %s -> %s", s.label, s.path)
    assert plan.names is not None
    if plan.exr_dir is not None:
        log.info("EXR (%s) -> %s", ",".join(cfg.output.export), plan.exr_dir / f"{plan.names.exr(0)}.exr")
    if plan.preview_dir is not None:
        log.info("preview PNGs -> %s", plan.preview_dir / f"{plan.names.preview(0)}.<kind>.png")


def _first_missing(sinks: Sequence[Sink], first: int, end: int | None) -> int:
    """First selection position from ``first`` on that some output still lacks (all complete:
    ``end``)."""
    p = first
    while (end is None or p < end) and sinks and all(s.done(p) for s in sinks):
        p += 1
    return p


def warmup_frames(cfg: PipelineConfig) -> int:
    """Frames before a segment that warm the temporal filter up: twice its memory (its history
    weight is saturated by then), at most 16."""
    return min(16, math.ceil(2 * cfg.temporal.memory))


def block_segments(block: tuple[int, int], total: int | None, segment_frames: int) -> tuple[int, int]:
    """Segment indices ``[k0, k1)`` of ``--segment K/N``: the K-th of N blocks of consecutive
    segments of ``segment_frames`` frames over a ``total``-frame selection, as equal as whole
    segments allow. ``S2VError`` when the total is unknown or there are fewer segments than N."""
    k, n = block
    if total is None:
        raise S2VError("--segment needs a known frame count; give --frames")
    count = segment_count(total, segment_frames)
    if n > count:
        raise S2VError(
            f"--segment {k}/{n}: the selection has only {plural(count, 'segment')} of {segment_frames} "
            f"frames; give N <= {count} or a smaller --segment-frames"
        )
    return (k - 1) * count // n, k * count // n


def _pairs_from(
    source: StereoSource,
    cfg: PipelineConfig,
    start: int,
    end: int | None,
    total: int | None,
    stack: contextlib.ExitStack,
) -> Iterator[PairMaker]:
    """The source's pairs of selection positions ``[start, end)``, decoded and converted when
    called (:meth:`StereoSource.decoded`; ``end`` ``None``: to the end; a fresh source past the
    skipped frames: they are decoded but not converted)."""
    if start == 0 and end == total:
        return source.decoded()
    if total is not None and start >= total:
        return iter(())
    count = None if end is None else end - start
    try:
        return stack.enter_context(cfg.input.open(skip=start, count=count)).decoded()
    except InputError:  # nothing left after the complete part
        return iter(())


@dataclass(frozen=True)
class Settled:
    """What the sampled frames decide for a run, made final: the search range (``--range auto``)
    and, where views are written, ``views``: the view positions (after ``--max-parallax``) and the
    convergence in px (``--convergence``, ``0.0`` when not given). :func:`prepare` settles them
    once for all the workers of a distributed run. ``rows_fitted``: the backend undoes the right
    view's vertical misalignment (``align_rows``), and ``row_offset`` is the one fitted to the
    sampled frames (``None``: none to undo), for every frame (:mod:`.disparity.vertical`)."""

    range: DisparityRange
    views: tuple[tuple[float, ...], float] | None = None
    row_offset: RowOffset | None = None
    rows_fitted: bool = False

    def apply(self, cfg: PipelineConfig) -> PipelineConfig:
        """``cfg`` with these values: what a run renders with and its resume guard hashes (the
        outputs are planned, and named, from the ``cfg`` given)."""
        cfg = dataclasses.replace(cfg, disparity=dataclasses.replace(cfg.disparity, range=self.range))
        if self.views is None:
            return cfg
        positions, convergence = self.views
        return dataclasses.replace(
            cfg, views=dataclasses.replace(cfg.views, positions=positions, convergence=convergence)
        )


def _settle(cfg: PipelineConfig, info: SourceInfo, plan: OutputPlan) -> Settled:
    """The range, convergence and positions of ``cfg`` for this source and plan (:class:`Settled`),
    from a few sampled pairs (:func:`_sample_pairs`) when one of them, or the 2D-input check
    (:func:`check_stereo`), needs them."""
    v = cfg.views
    shaping = bool(plan.streams) and (v.convergence == "auto" or v.max_parallax is not None)
    aligns = _aligns_rows(cfg)
    need = info.layout_source == "aspect ratio" or cfg.disparity.range is None or shaping or aligns
    samples = _sample_pairs(cfg, info) if need else None
    if samples is not None:
        check_stereo(info, samples)
    drange = search_range(cfg, info, samples)
    rows: dict = {}
    if aligns and samples:
        offset = fit_row_offset(samples)
        if offset is not None and not offset.worth_undoing():
            offset = None
        log.info("right view's rows: %s", f"realigned, {offset}" if offset else "aligned (nothing to undo)")
        rows = {"row_offset": offset, "rows_fitted": True}
    if not plan.streams:
        return Settled(drange, **rows)
    return Settled(drange, depth_controls(cfg, info, v.positions, samples or []), **rows)


def _aligns_rows(cfg: PipelineConfig) -> bool:
    """Whether the configured backend undoes vertical misalignment (its ``align_rows``)."""
    d = cfg.disparity
    if not backend_accepts(d.model, "align_rows"):
        return False
    return bool(d.options.get("align_rows", backend_default(d.model, "align_rows")))


def prepare(cfg: PipelineConfig) -> tuple[Settled, SourceInfo, OutputPlan]:
    """What a driver decides once for all the workers of a distributed run: the settings the
    sampled frames decide (:class:`Settled`: the range ``--range auto`` estimates, the view
    positions and convergence of ``--max-parallax`` / ``--convergence auto``), so every worker
    searches the same range and renders the same views without sampling again (give them
    ``run(cfg, ..., settled=...)``), the source description and the output plan. Checks like
    :func:`run` does."""
    with cfg.input.open() as source:
        info = source.info
    plan = plan_outputs(cfg, info, input_image_ext(cfg, info) if info.kind != "video" else ".png")
    return _settle(cfg, info, plan), info, plan


def run(
    cfg: PipelineConfig,
    progress: ProgressFn | None = None,
    stop: Event | None = None,
    *,
    segments: tuple[int, int] | None = None,
    backend: DisparityBackend | None = None,
    settled: Settled | None = None,
) -> RunResult:
    """Run the whole job described by ``cfg``; returns what was written.

    ``progress(done, total)`` is called once before the first frame (``done = 0``) and after every
    frame (``total`` is ``None`` when the source cannot tell). When ``stop`` is set the run stops
    before the next frame, removes the outputs it had not finished (complete segments, EXR and
    image files already written stay) and raises :class:`~stereo2view.errors.Cancelled`. Bad input
    and unwritable outputs raise :class:`~stereo2view.errors.S2VError` subclasses.

    ``segments``: compute only the segments ``[k0, k1)`` (``--segment K/N`` gives them through
    :func:`block_segments`): their outputs are written beside other processes' (video segments in
    ``<output>.parts/``, frame files in their folders) and nothing is joined (``stereo2view join``);
    ``progress`` then counts the block's frames. ``backend``: a backend already loaded (Ray workers
    load their model once); else it is created from ``cfg``. ``settled``: the range, convergence and
    positions :func:`prepare` decided for ``cfg`` (the input checked there too): no frame is
    sampled again (Ray workers).
    """
    backend = backend or _backend(cfg)  # imports torch for the learned backends, before the pools are set
    seconds = dict.fromkeys(STAGES, 0.0)
    with (
        thread_limits(cfg.runtime.threads) as threads,
        cfg.input.open() as source,
        contextlib.ExitStack() as stack,
    ):
        # plan
        info = source.info
        # Every output is decided (and checked writable) before any frame is read for the range.
        plan = plan_outputs(cfg, info, input_image_ext(cfg, info) if info.kind != "video" else ".png")
        total, seg = info.frame_count, cfg.resume.segment_frames
        if segments is None and cfg.resume.block is not None:
            segments = block_segments(cfg.resume.block, total, seg)
        first, end = 0, total
        if segments is not None:
            first = segments[0] * seg
            end = segments[1] * seg if total is None else min(segments[1] * seg, total)
        settled = settled or _settle(cfg, info, plan)
        if settled.rows_fitted and hasattr(backend, "fix_row_offset"):
            backend.fix_row_offset(settled.row_offset)  # one field for the whole run
        cfg = settled.apply(cfg)
        drange = settled.range
        positions, convergence = settled.views or ((), 0.0)
        tfilter = TemporalFilter(cfg.temporal) if cfg.temporal.active_for(info.kind) else None
        _log_plan(cfg, info, plan, drange, tfilter)
        # sinks: the resume guard hashes the settled settings, so "--range auto" and the range
        # it chose given explicitly are the same run
        shared = segments is not None
        sinks = open_sinks(stack, plan, cfg, info, settings_hash(cfg, info), len(positions), shared)
        kept = _first_missing(sinks, first, end) if cfg.resume.resume or shared else first
        # Work restarts at a segment boundary; the temporal filter is restarted there and warmed
        # up on the frames before it, in every run, so a resumed run, a --segment job or a Ray
        # worker writes exactly what one uninterrupted run would.
        start = (kept // seg) * seg
        if start > first:
            log.info("resuming at frame %d of the selection (%d complete before it)", start, kept)
        warm = max(0, start - warmup_frames(cfg)) if tfilter is not None else start
        if segments is not None and end is not None:
            log.info(
                "segments %d-%d: frames %d-%d of the selection", segments[0], segments[1] - 1, first, end - 1
            )
        # loop
        loop = _Loop(cfg, backend, drange, positions, tfilter, sinks, seconds, plan.render_size)
        loop.threads = threads
        loop.convergence = convergence * (plan.render_size[0] / info.eye_width if plan.render_size else 1.0)
        shown = (first, None if end is None else end - first) if shared else (0, total)
        if segments is not None and kept == end:  # the block is there already (a retried Ray task)
            log.info("segments %d-%d are complete already", segments[0], segments[1] - 1)
            done = kept
        else:
            pairs = _pairs_from(source, cfg, warm, end, total, stack)
            done = loop.run(pairs, warm, start, shown, progress, stop)
        t = time.perf_counter()
    seconds["encode"] += time.perf_counter() - t  # closing the videos flushes the encoders
    if not shared and total is not None and done != total:
        log.info("decoded %s; the container announced %d", plural(done, "frame"), total)
    log.info(
        "done: %s%s; %s",
        plural(done - first, "frame"),
        f" ({plural(loop.repeated, 'bad frame')} repeated)" if loop.repeated else "",
        ", ".join(f"{k} {v:.2f}s" for k, v in seconds.items()),
    )
    return RunResult(
        plan.paths,
        done - first,
        seconds,
        drange,
        cfg.disparity.model,
        tuple(positions),
        kept - first,
        loop.repeated,
    )


class _Loop:
    """The frame loop: disparity, temporal filter, views, then every sink; timings per stage
    (each stage's own time, in its thread: the stages overlap, so they add up to more than the
    wall time)."""

    def __init__(self, cfg, backend, drange, positions, tfilter, sinks: Sequence[Sink], seconds, render_size):
        self.cfg, self.backend, self.drange, self.positions = cfg, backend, drange, positions
        self.tfilter, self.sinks, self.seconds = tfilter, sinks, seconds
        self.render_size = render_size  # display quilts: views synthesized at their tile size
        self.convergence = 0.0  # px at the views' size: zero-parallax disparity (HIT)
        self.threads = 1  # --threads: numba's pool in the writer thread
        self.repeated = 0  # frames converted that the source gave as a repeat (--on-bad-frame)
        # The temporal filter each segment starts with: a fresh filter fed the raw disparities
        # of the ``warmup`` frames before it (those this run sees), keyed by the segment's first
        # position. One filter state instead of the frames and maps themselves (8 1080p pairs
        # with their disparities held 0.8 GB).
        self.warmup = warmup_frames(cfg)
        self.warmers: dict[int, TemporalFilter] = {}
        # The previous frame's maps for a backend that takes them (the learned ones: the
        # ``temporal_prior`` attribute and ``estimate_with_carry``), with the
        # temporal filter only. The chain restarts at fixed positions, ``warmup`` frames before
        # each segment start, where every run that writes the segment starts reading.
        self.chain = (
            PriorChain(flow=cfg.temporal.flow)
            if tfilter is not None and cfg.temporal.prior and getattr(backend, "temporal_prior", False)
            else None
        )
        self.chained: int | None = None  # the position whose maps the chain holds
        # One dense flow per frame, for the filter, its warm-up copies and the chain alike.
        self.tracker = MotionTracker(cfg.temporal.flow) if tfilter is not None else None

    def run(
        self,
        pairs: Iterator[PairMaker],
        p: int,
        start: int,
        shown: tuple[int, int | None],
        progress: ProgressFn | None,
        stop: Event | None,
    ) -> int:
        """Convert ``pairs`` (decoded frames of selection positions from ``p`` on, made into
        pairs here; those before ``start`` only warm the temporal filter up); returns the
        position after the last. ``shown``: ``(first, count)``: progress reports ``p - first``
        of ``count``.

        Stages overlap (:mod:`stereo2view.stages`): decoding runs ahead in a thread, the views and
        the sinks behind in another, disparity and the temporal filter (in frame order) here;
        ``progress`` counts frames whose sinks are written (a segment is complete, and recorded,
        once the writer thread has written its last frame)."""
        first, count = shown
        if progress is not None:
            progress(start - first, count)
        reported = start

        def report(upto: int) -> None:
            nonlocal reported
            while progress is not None and reported < upto:
                reported += 1
                progress(reported - first, count)

        def timed_decode(s: float) -> None:
            self.seconds["decode"] += s

        submitted, stopped = 0, False
        converted_s = 0.0  # the frames' float conversion, here: added to "decode" at the end
        # One frame ahead on each side: the disparity is the slow stage, so deeper queues only
        # hold frames (a 1080p pair with its maps is about 100 MB). The frame ahead waits decoded,
        # converted to float32 only when its turn comes (8-bit 1080p: 12 MB against 50 MB).
        with prefetch(pairs, 1, timed_decode) as queued, OrderedWorker(1) as writer:
            for make in queued:
                t = time.perf_counter()
                pair = make()
                del make  # its decoded frame
                converted_s += time.perf_counter() - t
                if stop is not None and stop.is_set():
                    # the frame being written finishes (closing its segment if it was the last);
                    # the frames queued behind it are dropped
                    writer.abort()
                    stopped = True
                    break
                if p < start:  # warm-up only: the temporal filter's history before a segment
                    self.warm(p, pair)
                else:
                    disp = self.estimate(p, pair)
                    writer.submit(self.write, p, pair, disp)
                    submitted += 1
                    self.repeated += pair.repeated and disp is not None  # written, not kept
                    report(start + writer.completed)
                p += 1
        self.seconds["decode"] += converted_s
        if stopped:  # counted once the writer has stopped: the frames really written
            raise Cancelled(
                f"interrupted after {plural(start - first + writer.completed, 'frame')}; "
                "complete segments/frames kept (rerun with --resume to continue)"
            )
        report(start + submitted)
        if submitted == 0:
            raise S2VError("no frames decoded (check --start/--frames/--step against the input)")
        return p

    def _motion(self, pair: StereoPair) -> Motion | None:
        """The frame's flow to the one before (every frame once, in order; with the filter only)."""
        if self.tracker is None:
            return None
        t = time.perf_counter()
        motion = self.tracker.step(pair)
        self.seconds["disparity"] += time.perf_counter() - t
        return motion

    def warm(self, p: int, pair: StereoPair) -> None:
        """Position ``p`` before the first written one: it only warms the filters and the chain."""
        self.raw(p, pair, self._motion(pair))

    def raw(self, p: int, pair: StereoPair, motion: Motion | None) -> Disparity:
        """The backend's disparity of ``pair`` (position ``p``; ``motion``: its flow, from
        :meth:`_motion`), fed to the filters that warm up for the segment starts within
        ``warmup`` frames after it."""
        t = time.perf_counter()
        if self.chain is None:
            disp = self.backend.estimate(pair, self.drange)
        else:
            restart = (p + self.warmup) % self.cfg.resume.segment_frames == 0 or self.chained != p - 1
            prior = None if restart else self.chain.prior(pair, motion)
            disp, carry = self.backend.estimate_with_carry(pair, self.drange, prior)
            self.chain.update(pair, carry, motion)
            self.chained = p
        if self.tfilter is not None:
            n = self.cfg.resume.segment_frames
            for s in range((p // n + 1) * n, p + self.warmup + 1, n):
                if s not in self.warmers:
                    self.warmers[s] = TemporalFilter(self.tfilter.cfg)
                self.warmers[s](pair, disp, motion)  # its state is what counts, not this frame's output
        self.seconds["disparity"] += time.perf_counter() - t
        return disp

    def estimate(self, p: int, pair: StereoPair) -> Disparity | None:
        """Disparity (temporally filtered) of selection position ``p``; ``None`` when every sink
        has it (then it is still estimated when it warms the temporal filter up). At a segment
        start the filter restarts, warmed up on the frames before it (``warmers``)."""
        if self.tfilter is not None and p % self.cfg.resume.segment_frames == 0:
            # a segment start: the state depends on the frames before it only
            warmed = self.warmers.pop(p, None)
            self.tfilter = warmed if warmed is not None else TemporalFilter(self.tfilter.cfg)
        skip = bool(self.sinks) and all(s.done(p) for s in self.sinks)
        if skip and self.tfilter is None:
            return None
        motion = self._motion(pair)
        disp = self.raw(p, pair, motion)
        t1 = time.perf_counter()
        if self.tfilter is not None:
            disp = self.tfilter(pair, disp, motion)
        self.seconds["disparity"] += time.perf_counter() - t1
        return None if skip else disp

    def write(self, p: int, pair: StereoPair, disp: Disparity | None) -> None:
        """Views of frame ``p`` and every sink (writer thread); nothing for a skipped frame."""
        if disp is None:
            return
        limit_this_thread(self.threads)  # numba's pool size is per thread (this is the writer's)
        t2 = time.perf_counter()
        vpair, vdisp = (
            (pair, disp) if self.render_size is None else resize_for_views(pair, disp, self.render_size)
        )
        views = synthesize_views(vpair, vdisp, self.positions, self.cfg.synthesis) if self.positions else []
        if self.convergence:
            views = [shift_view(w, view_shift(w.position, self.convergence)) for w in views]
        self.seconds["synthesis"] += time.perf_counter() - t2
        frame = Frame(pair, disp, views)
        for sink in self.sinks:
            t = time.perf_counter()
            sink.write(p, frame)
            self.seconds[sink.stage] += time.perf_counter() - t

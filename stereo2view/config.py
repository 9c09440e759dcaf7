"""Typed run configuration: one frozen dataclass per stage, a :class:`PipelineConfig`, presets.

Every user-settable field is declared once, with :func:`stereo2view.settings.setting` (type,
default, help, limits, choices); from that description come the flat setting keys
(:data:`SETTINGS`), the preset TOML keys (``[table] name``), the validation and the CLI flags
with their ``--help`` defaults. Data flow: ``settings`` (a flat mapping) ->
:func:`build_config` -> :class:`PipelineConfig` -> :func:`stereo2view.pipeline.run`.
:func:`merge_settings` layers ``defaults < preset < explicit`` so that a flag the user gave
always wins over the preset, and a flag the user did not give never overrides the preset.

Conventions: disparity ``d = x_L - x_R`` in px at input resolution (signed ranges allowed);
positions ``p``: 0 = left view, 1 = right view, outside ``[0, 1]`` extrapolates.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

from .disparity.autorange import DEFAULT_RANGE, NARROW_FACTOR, default_range
from .displays import DISPLAYS, QUILT_FITS
from .errors import RangeError, S2VError
from .io import BAD_FRAME_POLICIES, MAX_CRF, X264_PRESETS
from .settings import Setting, collect, derived, setting
from .synthesis.views import SynthesisConfig, evenly_spaced_positions
from .types import DisparityRange

if TYPE_CHECKING:
    from .io.source import StereoSource

try:  # Python >= 3.11
    import tomllib
except ImportError:  # pragma: no cover - Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]

log = logging.getLogger(__name__)

__all__ = [
    "LAYOUTS",
    "PACKS",
    "EXPORTS",
    "DEFAULT_RANGE",
    "DEFAULT_VIEWS",
    "SETTINGS",
    "InputConfig",
    "DisparityConfig",
    "ViewsConfig",
    "CameraConfig",
    "OutputConfig",
    "TemporalConfig",
    "ResumeConfig",
    "RuntimeConfig",
    "PipelineConfig",
    "Preset",
    "list_presets",
    "load_preset",
    "merge_settings",
    "build_config",
    "config_from_settings",
    "user_range",
]

LAYOUTS = ("auto", "sbs", "hsbs", "tab", "htab")
STEREO_PACKS = ("sbs", "hsbs", "tab", "htab")
PACKS = ("auto", *STEREO_PACKS, "anaglyph", "quilt", "separate", "frames", "none")
EXPORTS = ("disparity", "confidence", "depth")
TEMPORAL_MODES = ("auto", "on", "off")
#: ``--executor`` choices (see :mod:`stereo2view.executor`).
EXECUTORS = ("local", "ray")
#: ``--ray-transfer`` choices: how Ray workers reach the input and the outputs.
RAY_TRANSFERS = ("shared", "object-store")

#: Video outputs are written in segments of this many frames (joined at the end; see --resume).
DEFAULT_SEGMENT_FRAMES = 240
#: Number of evenly spaced views when neither ``--views`` nor ``--positions`` is set.
DEFAULT_VIEWS = 5


def evenly_spaced(k: int) -> tuple[float, ...]:
    """``k`` positions evenly spaced over ``[0, 1]`` (``k = 1`` -> ``(0.5,)``)."""
    if k == 1:
        return (0.5,)
    if k < 1:
        raise S2VError(f"--views must be >= 1, got {k}")
    return tuple(evenly_spaced_positions(k))


def user_range(dmin: float, dmax: float, origin: str = "--range") -> DisparityRange:
    """A :class:`DisparityRange` from user values; :class:`RangeError` (naming ``origin``) if bad."""
    try:
        return DisparityRange(float(dmin), float(dmax))
    except ValueError as e:
        raise RangeError(f"{origin}: {e}") from None


class _Checked:
    """Stage-config base: validate every setting field against its declaration on construction."""

    TABLE: ClassVar[str] = ""
    TITLE: ClassVar[str] = ""

    def __post_init__(self) -> None:
        for s in _FIELDS[type(self)]:
            try:
                s.check(getattr(self, s.field))  # type: ignore[arg-type]
            except ValueError as e:
                raise S2VError(f"{s.flag} {e}" if str(e).startswith("must") else str(e)) from None


def _backends() -> list[str]:
    from .disparity.base import list_backends

    return sorted(list_backends())


def _backend_help() -> str:
    from .disparity.base import list_backends

    return "disparity backend: " + "; ".join(f"{k}: {v}" for k, v in list_backends().items())


# ---------------------------------------------------------------------------------------------
# Stage configs


@dataclass(frozen=True)
class InputConfig(_Checked):
    """What to decode. ``paths``: one packed video/still/folder, or two (left, right) inputs.

    ``layout``: packing of a single input (``auto`` detects it); ``swap_eyes``: right eye first.
    ``start``/``frames``/``step``: frame selection in source frame numbers (``frames=None`` = to
    the end). ``on_bad_frame``: ``stop`` or ``repeat`` (:data:`stereo2view.io.BAD_FRAME_POLICIES`),
    what decoding a video does with a frame it cannot give or a truncated stream
    (:class:`stereo2view.io.video.VideoReader`); frame numbers stay the source's either way.
    """

    TABLE: ClassVar[str] = "input"
    TITLE: ClassVar[str] = "input"

    paths: tuple[Path, ...]
    layout: str = setting(
        "auto",
        choices=LAYOUTS,
        help="packing of a single input",
        default_text="auto: filename tag such as _SBS/_HSBS/_TB/_HTAB, stream metadata, else the "
        "aspect ratio",
    )
    swap_eyes: bool = setting(False, help="the first half holds the right eye (like _RL files)")
    start: int = setting(0, minimum=0, metavar="N", help="first frame to process, 0-based")
    frames: int | None = setting(
        None, kind="int", minimum=1, metavar="N", help="process at most N frames", default_text="all"
    )
    step: int = setting(
        1, minimum=1, metavar="N", help="take every Nth frame (video output fps is divided by N)"
    )
    on_bad_frame: str = setting(
        "stop",
        choices=BAD_FRAME_POLICIES,
        help="a video frame that cannot be decoded (a corrupt packet, a frame the decoder drops or "
        "flags as damaged) or a stream that ends before its container's frame count: stop with an "
        "error naming the frame and its time, or repeat the previous good frame in its place with a "
        "warning (frame numbers stay the source's, so audio and --segment jobs line up; the summary "
        "counts the repeats)",
    )

    def __post_init__(self) -> None:
        object.__setattr__(self, "paths", tuple(Path(p) for p in self.paths))
        if not 1 <= len(self.paths) <= 2:
            raise S2VError(f"give one packed input or two (left, right) inputs, got {len(self.paths)}")
        super().__post_init__()

    def open(self, skip: int = 0, count: int | None = None, stride: int = 1) -> StereoSource:
        """Open the selection as a :class:`~stereo2view.io.source.StereoSource` (the one way to
        open the input). ``skip``: start at this position of the selection; ``count``: at most
        this many pairs (default: to the selection's end); ``stride``: every ``stride``-th
        selected frame. Raises :class:`~stereo2view.errors.InputError`."""
        from .io.source import open_stereo_source

        if count is None and self.frames is not None:
            count = -(-(self.frames - skip) // stride)
        return open_stereo_source(
            [str(p) for p in self.paths],
            layout=self.layout,
            swap_eyes=self.swap_eyes,
            start=self.start + skip * self.step,
            frames=count,
            step=self.step * stride,
            on_bad_frame=self.on_bad_frame,
        )


@dataclass(frozen=True)
class DisparityConfig(_Checked):
    """Disparity stage: registered backend ``model`` and the signed search ``range``.

    ``range=None`` means automatic (``--range auto``, also without ``--range``): the pipeline
    estimates it from a few frames (:mod:`stereo2view.disparity.autorange`) and falls back to
    :meth:`range_for` (:func:`~stereo2view.disparity.autorange.default_range`).
    ``options``: extra keyword arguments for the backend factory (``[disparity.options]``).
    """

    TABLE: ClassVar[str] = "disparity"
    TITLE: ClassVar[str] = "disparity"

    model: str = setting("sgbm", choices=_backends, help=_backend_help)
    range: DisparityRange | None = setting(
        None,
        kind="range",
        metavar=("MIN", "MAX"),
        help="signed disparity search range in px, d = x_left - x_right, or 'auto': estimated from "
        "sparse feature matches on 5 frames plus a safety margin (see 'stereo2view analyze' for a "
        "per-shot report)",
        default_text="auto",
    )
    device: str = setting(
        "auto",
        choices=("auto", "cpu", "cuda"),
        help="where the learned backends run: 'auto' takes a CUDA GPU when torch sees one "
        "(backends without a device setting, such as sgbm, ignore it)",
    )
    options: Mapping[str, Any] = setting(
        kind="options",
        default_factory=dict,
        flag="--model-option",
        metavar="KEY=VALUE",
        help="keyword argument of the backend, repeatable (e.g. block_size=7 for sgbm, tau=0.3 for "
        "semidense); presets: a [disparity.options] table",
    )

    def range_for(self, image_width: int) -> DisparityRange:
        """The range to search in an image ``image_width`` px wide (raises
        :class:`~stereo2view.errors.RangeError` if an explicit range cannot fit)."""
        if self.range is not None:
            self.range.check_fits(image_width)
            return self.range
        rng = default_range(image_width)
        if (rng.dmin, rng.dmax) != DEFAULT_RANGE:
            log.info(
                "default range %s narrowed to %s for a %d px wide image",
                DisparityRange(*DEFAULT_RANGE),
                rng,
                image_width,
            )
        return rng


@dataclass(frozen=True)
class TemporalConfig(_Checked):
    """Temporal filter of the disparities (see :mod:`stereo2view.temporal`); preset table
    ``[temporal]``, flags ``--temporal`` and ``--temporal-<name>``.

    The steady-state weight of a new, fully confident frame at a static pixel is
    ``1 / (1 + memory)``; a pixel's history weight falls as ``exp(-(dI / change)^2 / 2)``.
    """

    TABLE: ClassVar[str] = "temporal"
    TITLE: ClassVar[str] = "temporal filter"

    mode: str = setting(
        "auto",
        key="temporal",
        name="mode",
        choices=TEMPORAL_MODES,
        help="temporal filtering of the disparities: static content stops flickering",
        default_text="auto: on for videos and frame folders, off for one pair",
    )
    memory: float = setting(
        4.0,
        key="temporal_memory",
        name="memory",
        minimum=0,
        metavar="F",
        help="cap of the accumulated history weight, in frames of confidence 1",
    )
    change: float = setting(
        0.03,
        key="temporal_change",
        name="change",
        minimum=0,
        strict=True,
        metavar="DI",
        help="intensity change (largest per RGB channel, [0, 1] units, after the blur) at which a "
        "pixel counts as changed",
    )
    jump: float = setting(
        0.0,
        key="temporal_jump",
        name="jump",
        minimum=0,
        metavar="PX",
        help="disparity change (5x5 median) at which the history is also forgotten, 0 = off (on "
        "the generated benchmark it costs half the flicker reduction for no accuracy gain)",
    )
    cut: float = setting(
        0.12,
        key="temporal_cut",
        name="cut",
        minimum=0,
        strict=True,
        metavar="DI",
        help="mean intensity change above which the frame is a cut and the history is dropped",
    )
    blur: float = setting(
        1.0,
        key="temporal_blur",
        name="blur",
        minimum=0,
        metavar="SIGMA",
        help="Gaussian sigma (px) applied before the change test",
    )
    flow: bool = setting(
        True,
        key="temporal_flow",
        name="flow",
        help="motion-compensate the history with dense optical flow for camera pans and dollies (on; "
        "--no-temporal-flow turns it off)",
    )
    flow_select: float = setting(
        1.5,
        key="temporal_flow_select",
        name="flow_select",
        minimum=0,
        metavar="F",
        help="the motion-compensated history is taken where its colour residual times F is below "
        "the unmoved history's (static content keeps its history); 0 = always compensated",
    )
    prior: bool = setting(
        True,
        key="temporal_prior",
        name="prior",
        help="the learned backends keep each pixel's previous-frame disparity (motion-compensated) "
        "unless the new one matches clearly better: less flicker (on; --no-temporal-prior turns "
        "it off)",
    )

    def active_for(self, source_kind: str) -> bool:
        """Whether the filter runs for a source of this kind (``auto``: every multi-frame source)."""
        if self.mode == "auto":
            return source_kind in ("video", "two_videos", "frames")
        return self.mode == "on"


@dataclass(frozen=True)
class ViewsConfig(_Checked):
    """Positions of the views to synthesize (0 = left, 1 = right); empty = no synthesis.
    The ``views`` setting (:data:`VIEWS`) is the same thing as a count."""

    TABLE: ClassVar[str] = "views"
    TITLE: ClassVar[str] = "views"

    positions: tuple[float, ...] = setting(
        evenly_spaced(DEFAULT_VIEWS),
        kind="floats",
        metavar="P",
        exclusive="views",
        help="explicit view positions: 0 = left, 1 = right, outside [0, 1] extrapolates "
        "(e.g. 0.25 0.75 halves the depth budget)",
        default_text=f"{DEFAULT_VIEWS} evenly spaced views",
    )

    convergence: float | str | None = setting(
        None,
        kind="px_or_auto",
        metavar="PX|auto",
        help="horizontal image translation: the disparity d (px) put at the screen plane (views "
        "shifted apart by (p - 0.5) * PX, so the pair's parallax becomes d - PX); 'auto': the "
        "nearest large object (the histogram peak of largest d holding >= 10 %% of the sampled "
        "disparities) goes to the screen",
        default_text="none: the input's own convergence",
    )
    max_parallax: float | None = setting(
        None,
        kind="percent",
        metavar="N%",
        help="depth budget: the positions are narrowed about their centre until p1 and p99 of the "
        "sampled on-screen parallax stay within N %% of the width (e.g. 2%%); never widened",
        default_text="no limit",
    )

    def __post_init__(self) -> None:
        object.__setattr__(self, "positions", tuple(float(p) for p in self.positions))
        if not all(math.isfinite(p) for p in self.positions):
            raise S2VError(f"view positions must be finite numbers, got {self.positions}")


#: ``--views K``: K positions evenly spaced over [0, 1] (sets :attr:`ViewsConfig.positions`).
VIEWS = derived(
    "views",
    "views",
    DEFAULT_VIEWS,
    minimum=1,
    metavar="K",
    exclusive="views",
    help="K views evenly spaced from 0 (left) to 1 (right)",
)


@dataclass(frozen=True)
class OutputConfig(_Checked):
    """Where and how to write. ``path=None``: next to the first input (``<stem>_s2v...``).

    ``pack``: one of :data:`PACKS`; ``auto`` = the input's own packing for two views, a quilt
    for three or more, one plain stream for one view. ``export``: subset of :data:`EXPORTS`.
    ``quilt_grid``: ``(cols, rows)`` or ``None`` for the default grid.
    ``quilt``: a display of :data:`stereo2view.displays.DISPLAYS` (grid, quilt size and view
    aspect from the manufacturer; views rendered at their tile size); ``quilt_size``: ``(w, h)``
    of the quilt frame (with or without ``quilt``); ``quilt_fit``: ``pad`` or ``crop`` where
    the input's aspect differs from the display's. Neither ``quilt`` nor ``quilt_size``: tiles
    at the input size (the legacy quilt).
    ``preview``: also write preview PNGs (:mod:`stereo2view.preview`) of some frames;
    ``preview_every``: every Nth processed frame from the first (``None``: about 5 per run).
    """

    TABLE: ClassVar[str] = "output"
    TITLE: ClassVar[str] = "output"

    path: Path | None = None
    pack: str = setting(
        "auto",
        choices=PACKS,
        help="sbs|hsbs|tab|htab: a stereo pair (exactly two positions); anaglyph: red-cyan (Dubois) "
        "of two positions, to check depth on a plain screen; quilt: Looking Glass quilt "
        "(view 0 bottom-left); separate: one video/image per view; frames: one image sequence "
        "folder per view; none: no views (with --export)",
        default_text="auto: see below",
    )
    export: tuple[str, ...] = setting(
        (),
        kind="names",
        choices=EXPORTS,
        metavar="LIST",
        help="EXR per frame <name>.<frame:06d>.exr, comma-separated: disparity (disparityL/R.x,y), "
        "confidence (confidence.L, mask.L), depth (depth.Z, needs --focal-px and --baseline)",
    )
    quilt_grid: tuple[int, int] | None = setting(
        None,
        kind="grid",
        minimum=1,
        metavar="COLSxROWS",
        help="quilt grid",
        default_text="the --quilt display's, else 45 -> 5x9, 48 -> 8x6, near-square",
    )
    quilt: str | None = setting(
        None,
        kind="str",
        choices=tuple(sorted(DISPLAYS)),
        help="Looking Glass display: its quilt grid, size and view aspect (manufacturer's figures); "
        "views are rendered at their tile size: "
        + "; ".join(f"{k} = {d.cols}x{d.rows} at {d.width}x{d.height}" for k, d in DISPLAYS.items()),
    )
    quilt_size: tuple[int, int] | None = setting(
        None,
        kind="grid",
        minimum=16,
        metavar="WxH",
        help="quilt frame size in px (overrides the display's; views rendered at WxH / grid)",
    )
    quilt_fit: str = setting(
        "pad",
        choices=QUILT_FITS,
        help="input aspect differs from the display's: pad (whole picture) or crop (fill)",
    )
    preview: bool = setting(
        False,
        help="also write preview PNGs (disparity and confidence with a px/0..1 colour bar, semi-dense "
        "mask, views with their holes, a contact sheet) of a few frames into <output folder>/preview/ "
        "(<name>_preview/ beside a single output file); the disparity colour scale is the search range",
    )
    preview_every: int | None = setting(
        None,
        kind="int",
        minimum=1,
        metavar="N",
        help="preview the first frame and every Nth processed frame after it (implies --preview)",
        default_text="about 5 previews per run, each frame of a run of up to 5 frames",
    )

    name: str | None = setting(
        None,
        kind="str",
        metavar="PATTERN",
        help="name of per-frame files (EXRs, view sequences, previews) with one frame-number "
        "placeholder, %%04d or ####, e.g. sh010_disparity.%%04d; the number is the plate's (frame "
        "folders) or the source frame number plus --frame-offset",
        default_text="frame folders: the plates' names, sh010.1001 -> sh010_disparity.1001.exr; "
        "other inputs: <stem>.<frame:06d>",
    )
    frame_offset: int = setting(
        0,
        minimum=0,
        metavar="N",
        help="number of the first source frame in per-frame file names of videos and images "
        "(e.g. 1001); frame folders keep their plates' numbers",
    )
    crf: int = setting(
        18,
        minimum=0,
        metavar="N",
        help="H.264 quality of video outputs, 0 (lossless) .. 51 (lower is better and larger; "
        "about 6 more halves the size); the mpeg4 fallback ignores it",
    )
    encoder_preset: str = setting(
        "medium",
        choices=X264_PRESETS,
        help="x264 speed preset of video outputs: faster presets encode sooner into larger files "
        "at the same --crf",
    )
    path_is_folder: bool = False  # -o given with a trailing slash: a folder, whatever its name

    def __post_init__(self) -> None:
        if self.path is not None:
            object.__setattr__(self, "path", Path(self.path))
        super().__post_init__()
        if self.crf > MAX_CRF:
            raise S2VError(f"--crf must be 0..{MAX_CRF}, got {self.crf}")
        if self.name is not None:
            from .outputs import name_pattern

            object.__setattr__(self, "name", name_pattern(self.name))


@dataclass(frozen=True)
class ResumeConfig(_Checked):
    """Resumable runs: video outputs are written in ``segment_frames``-frame segments under
    ``<output>.parts/`` and joined by stream copy at the end; ``resume`` continues an
    interrupted run with the same settings (complete segments / frame files are kept)."""

    TABLE: ClassVar[str] = "output"

    resume: bool = False
    segment_frames: int = setting(
        DEFAULT_SEGMENT_FRAMES,
        minimum=1,
        metavar="N",
        help="video outputs are written in segments of N frames, joined by stream copy at the end; "
        "segments are also the unit of --segment and --executor ray work",
    )
    segment: str | None = setting(
        None,
        kind="str",
        metavar="K/N",
        help="compute only the K-th of N equal blocks of segments (K = 1..N), e.g. one job of a "
        "render-farm array; outputs are left in <output>.parts/ and frame folders until "
        "'stereo2view join OUTPUT' assembles them (the result equals a single run's)",
        default_text="the whole selection",
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.segment is not None:
            parse_segment(self.segment)  # S2VError when malformed

    @property
    def block(self) -> tuple[int, int] | None:
        """``(K, N)`` of ``--segment K/N`` (``None``: the whole selection)."""
        return None if self.segment is None else parse_segment(self.segment)


def parse_segment(text: str) -> tuple[int, int]:
    """``"K/N"`` -> ``(K, N)`` with ``1 <= K <= N``; :class:`S2VError` otherwise."""
    try:
        k, n = (int(v) for v in str(text).split("/"))
    except ValueError:
        raise S2VError(f"--segment {text}: give K/N, e.g. 3/10 (the 3rd of 10 blocks)") from None
    if not 1 <= k <= n:
        raise S2VError(f"--segment {text}: K must be 1..N")
    return k, n


@dataclass(frozen=True)
class RuntimeConfig(_Checked):
    """How the run uses the machine: ``threads`` per thread pool (torch, OpenCV, numba; see
    :mod:`stereo2view.threads`); ``None`` = the cores this process may use."""

    TABLE: ClassVar[str] = "runtime"
    TITLE: ClassVar[str] = "runtime"

    threads: int | None = setting(
        None,
        kind="int",
        minimum=1,
        metavar="N",
        help="threads per pool (torch, OpenCV, numba: the stages run one after another); beside "
        "another busy process give fewer, e.g. 1",
        default_text="the machine's cores",
    )
    executor: str = setting(
        "local",
        choices=EXECUTORS,
        help="where segments are computed: local (this process) or ray (Ray tasks, one model load "
        "per worker, failed or lost segments retried; pip install 'stereo2view[ray]')",
    )
    ray_address: str | None = setting(
        None,
        kind="str",
        metavar="ADDRESS",
        help="Ray cluster to use (e.g. auto, or ray://head:10001); input and outputs on storage the "
        "workers share, unless --ray-transfer object-store",
        default_text="a local Ray instance started for the run",
    )
    ray_transfer: str = setting(
        "shared",
        choices=RAY_TRANSFERS,
        help="how Ray workers reach the input and outputs: shared (the same paths on every node) or "
        "object-store (each segment's input sent to its worker and its outputs back to this process, "
        "which writes them: for workers without the shared storage)",
    )
    workers: int | None = setting(
        None,
        kind="int",
        minimum=1,
        metavar="N",
        help="Ray workers (actors, one model each)",
        default_text="the cluster's CPUs / --threads",
    )


@dataclass(frozen=True)
class CameraConfig(_Checked):
    """Camera for ``depth`` export: ``Z = focal_px * baseline / (d - disparity_at_infinity)``."""

    TABLE: ClassVar[str] = "camera"
    TITLE: ClassVar[str] = "camera (for --export depth)"

    focal_px: float | None = setting(
        None, kind="float", minimum=0, strict=True, metavar="F", help="focal length in px at input resolution"
    )
    baseline: float | None = setting(
        None,
        kind="float",
        minimum=0,
        strict=True,
        metavar="B",
        help="camera baseline (depth comes out in its units)",
    )
    disparity_at_infinity: float = setting(
        0.0, metavar="D", help="disparity of points at infinity, px (negative for converged 3D movies)"
    )

    @property
    def complete(self) -> bool:
        return self.focal_px is not None and self.baseline is not None


_STAGES: tuple[type, ...] = (
    InputConfig,
    DisparityConfig,
    TemporalConfig,
    ViewsConfig,
    OutputConfig,
    ResumeConfig,
    CameraConfig,
    RuntimeConfig,
)

#: Every setting by flat key, in CLI/--help order: generated from the stage configs' fields
#: (:func:`stereo2view.settings.setting`) plus the derived ``views``.
SETTINGS: dict[str, Setting] = collect(
    InputConfig,
    DisparityConfig,
    TemporalConfig,
    VIEWS,
    ViewsConfig,
    OutputConfig,
    ResumeConfig,
    CameraConfig,
    RuntimeConfig,
)
_FIELDS: dict[type, list[Setting]] = {
    cls: [s for s in SETTINGS.values() if s.owner is cls] for cls in _STAGES
}
#: ``(table, name)`` of a preset -> the setting.
BY_TABLE: dict[tuple[str, str], Setting] = {(s.table, s.name): s for s in SETTINGS.values()}


def stage_titles() -> dict[str, str]:
    """Preset table -> the title of its group of flags in ``--help``."""
    return {c.TABLE: c.TITLE for c in reversed(_STAGES) if c.TITLE}  # type: ignore[attr-defined]


#: The preset tables, in order.
TABLES: tuple[str, ...] = tuple(dict.fromkeys(s.table for s in SETTINGS.values()))
#: Settings that describe the same thing: setting one explicitly drops the others from a preset.
EXCLUSIVE_GROUPS: tuple[frozenset[str], ...] = tuple(
    frozenset(k for k, s in SETTINGS.items() if s.exclusive == g)
    for g in dict.fromkeys(s.exclusive for s in SETTINGS.values() if s.exclusive)
)
#: --help text of the default range (the "400 px" follows from default_range's rule).
DEFAULT_RANGE_TEXT = (
    f"{DEFAULT_RANGE[0]:g}..{DEFAULT_RANGE[1]:g} px, narrowed to +-width/{NARROW_FACTOR} for eyes narrower "
    f"than {NARROW_FACTOR * max(-DEFAULT_RANGE[0], DEFAULT_RANGE[1]):g} px"
)


@dataclass(frozen=True)
class PipelineConfig:
    """Everything :func:`stereo2view.pipeline.run` needs; nothing else is read."""

    input: InputConfig
    disparity: DisparityConfig = field(default_factory=DisparityConfig)
    views: ViewsConfig = field(default_factory=ViewsConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    output: OutputConfig = field(default_factory=OutputConfig)
    synthesis: SynthesisConfig = field(default_factory=SynthesisConfig)
    temporal: TemporalConfig = field(default_factory=TemporalConfig)
    resume: ResumeConfig = field(default_factory=ResumeConfig)
    runtime: RuntimeConfig = field(default_factory=RuntimeConfig)

    def __post_init__(self) -> None:
        out, n = self.output, len(self.views.positions)
        if out.pack in (*STEREO_PACKS, "anaglyph") and n != 2:
            raise S2VError(f"--pack {out.pack} needs exactly two view positions, got {n}")
        if out.pack not in ("none", "auto") and n == 0:
            raise S2VError(f"--pack {out.pack} needs at least one view")
        if out.pack == "none" and not out.export:
            raise S2VError("nothing to write: --pack none without --export")
        if "depth" in out.export and not self.camera.complete:
            raise S2VError("--export depth needs the camera: give --focal-px and --baseline")


# ---------------------------------------------------------------------------------------------
# Settings: the flat namespace shared by presets (TOML) and the CLI


def parse_setting(key: str, value: Any, origin: str = "setting") -> Any:
    """Validate and normalise one setting value; ``S2VError`` names ``origin`` and the key."""
    if key not in SETTINGS:
        raise S2VError(f"{origin}: unknown setting {key!r}; known: {', '.join(SETTINGS)}")
    try:
        return SETTINGS[key].parse(value)
    except (TypeError, ValueError) as e:
        raise S2VError(f"{origin}: bad value {value!r} for {key!r}: {e}") from None


def merge_settings(*layers: Mapping[str, Any]) -> dict[str, Any]:
    """Merge setting layers, later layers winning (``defaults, preset, explicit``).

    A key set in a later layer also removes the keys of its :data:`EXCLUSIVE_GROUPS` set by
    earlier layers (``--views 9`` over a preset with ``positions`` means 9 views). Table values
    (``options``) merge key by key.
    """
    merged: dict[str, Any] = {}
    for layer in layers:
        for key, value in layer.items():
            for group in EXCLUSIVE_GROUPS:
                if key in group:
                    for other in group - {key}:
                        merged.pop(other, None)
            if isinstance(value, Mapping) and isinstance(merged.get(key), Mapping):
                value = {**merged[key], **value}
            merged[key] = value
    return merged


# ---------------------------------------------------------------------------------------------
# Presets


@dataclass(frozen=True)
class Preset:
    """A named set of settings loaded from a TOML file."""

    name: str
    description: str
    settings: Mapping[str, Any]
    synthesis: Mapping[str, Any]
    path: str

    def as_flags(self) -> str:
        """The settings written as the equivalent command-line flags."""
        parts = [SETTINGS[key].to_text(value) for key, value in self.settings.items()]
        parts += [f"synthesis.{k}={v}" for k, v in self.synthesis.items()]
        return " ".join(p for p in parts if p)


def _preset_dir():
    return resources.files("stereo2view.presets")


def list_presets() -> list[Preset]:
    """The built-in presets (``presets/*.toml`` shipped in the package), sorted by name."""
    names = sorted(p.name[:-5] for p in _preset_dir().iterdir() if p.name.endswith(".toml"))
    return [load_preset(n) for n in names]


def _table_setting(table: str, name: str, origin: str) -> str:
    """The flat key of ``[table] name``; ``S2VError`` for a key in the wrong table or unknown."""
    s = BY_TABLE.get((table, name))
    if s is not None:
        return s.key
    elsewhere = [t for (t, n) in BY_TABLE if n == name] or (
        [SETTINGS[name].table] if name in SETTINGS else []
    )
    if elsewhere:
        raise S2VError(f"{origin}: {name!r} belongs in [{elsewhere[0]}], not [{table}]")
    raise S2VError(f"{origin}: unknown setting {name!r} in [{table}]; known: {', '.join(SETTINGS)}")


def parse_preset(text: str, name: str, origin: str) -> Preset:
    """Parse preset TOML ``text``. Keys go in the tables of :data:`SETTINGS` (``[input]``,
    ``[disparity]`` with its ``[disparity.options]``, ``[temporal]``, ``[views]``, ``[output]``,
    ``[camera]``) or at top level by flat key; ``description`` is free text; a ``[synthesis]``
    table is passed to the synthesis stage."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise S2VError(f"{origin}: not valid TOML: {e}") from None
    description = str(data.pop("description", ""))
    synthesis = data.pop("synthesis", {})
    if not isinstance(synthesis, dict):
        raise S2VError(f"{origin}: [synthesis] must be a table")
    flat: dict[str, Any] = {}
    for key, value in data.items():
        if isinstance(value, dict) and key in TABLES:
            for sub, v in value.items():
                flat[_table_setting(key, sub, origin)] = v
        else:
            flat[key] = value
    settings = {k: parse_setting(k, v, origin) for k, v in flat.items()}
    try:
        synthesis_config(synthesis)
    except S2VError as e:
        raise S2VError(f"{origin}: {e}") from None
    return Preset(name, description, settings, dict(synthesis), origin)


def load_preset(name: str | Path) -> Preset:
    """Load a built-in preset by name (``3d-movie``) or a TOML file by path."""
    text_name = str(name)
    if text_name.endswith(".toml") or "/" in text_name or Path(text_name).is_file():
        path = Path(text_name)
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as e:
            raise S2VError(f"cannot read preset file {path}: {e.strerror or e}") from None
        return parse_preset(text, path.stem, str(path))
    res = _preset_dir() / f"{text_name}.toml"
    if not res.is_file():
        known = sorted(p.name[:-5] for p in _preset_dir().iterdir() if p.name.endswith(".toml"))
        raise S2VError(f"unknown preset {text_name!r}; choose one of: {', '.join(known)} (or a .toml file)")
    return parse_preset(res.read_text(encoding="utf-8"), text_name, f"preset {text_name}")


# ---------------------------------------------------------------------------------------------
# Building the config


def build_config(
    inputs: Iterable[str | Path],
    explicit: Mapping[str, Any] | None = None,
    preset: str | Path | Preset | None = None,
    output: str | Path | None = None,
    synthesis: Mapping[str, Any] | None = None,
    resume: bool = False,
) -> PipelineConfig:
    """Build a :class:`PipelineConfig` from ``explicit`` settings layered over a ``preset``.

    ``explicit`` holds only the settings the user actually gave (keys of :data:`SETTINGS`,
    values as parsed by the CLI or as TOML would hold them); they override the preset's.
    """
    explicit = {
        k: parse_setting(k, v, SETTINGS[k].flag if k in SETTINGS else "option")
        for k, v in (explicit or {}).items()
    }
    p = load_preset(preset) if isinstance(preset, (str, Path)) else preset
    layers: list[Mapping[str, Any]] = [p.settings] if p else []
    settings = merge_settings(*layers, explicit)
    synth = {**(p.synthesis if p else {}), **(synthesis or {})}
    return config_from_settings(
        inputs,
        settings,
        output=output,
        synthesis=synth,
        views_implied="views" in settings or "positions" in settings or "pack" in settings,
        resume=resume,
    )


def _stage(cls: type, s: Mapping[str, Any], **fixed: Any) -> Any:
    """An instance of the stage config ``cls`` from the settings ``s`` (defaults for the rest)."""
    kw: dict[str, Any] = {st.field: s[st.key] for st in _FIELDS[cls] if st.field and st.key in s}
    return cls(**{**kw, **fixed})


def config_from_settings(
    inputs: Iterable[str | Path],
    settings: Mapping[str, Any],
    output: str | Path | None = None,
    synthesis: Mapping[str, Any] | None = None,
    views_implied: bool = True,
    resume: bool = False,
) -> PipelineConfig:
    """Turn merged, parsed settings into the stage configs (defaults for missing keys).

    The settings map onto their fields generically; what is derived is spelled out here:
    ``range`` (``auto`` = ``None``), ``views`` (a count of positions), ``preview_every``
    (implies ``preview``) and, with ``export`` set and no view settings (``views_implied=False``),
    no views at all (``pack = none``): the run only writes the EXRs.
    """
    s = dict(settings)
    drange = None  # no range, or "auto": estimated from the input by the pipeline
    if "range" in s and s["range"] != "auto":
        drange = user_range(*s["range"])
    export = tuple(s.get("export", ()))
    pack = s.get("pack", "auto")
    if "positions" in s:
        positions = tuple(s["positions"])
        if not positions:
            raise S2VError("--positions needs at least one value")
    elif "views" in s:
        positions = evenly_spaced(s["views"])
    elif export and not views_implied:
        positions, pack = (), "none"
    else:
        positions = evenly_spaced(DEFAULT_VIEWS)
    if pack == "none":
        positions = ()
    return PipelineConfig(
        input=_stage(InputConfig, s, paths=tuple(inputs)),
        disparity=_stage(DisparityConfig, s, range=drange),
        views=_stage(ViewsConfig, s, positions=positions),
        camera=_stage(CameraConfig, s),
        output=_stage(
            OutputConfig,
            s,
            path=Path(output) if output else None,
            path_is_folder=bool(output) and str(output).endswith(("/", os.sep)),
            pack=pack,
            preview=bool(s.get("preview", False)) or "preview_every" in s,
        ),
        synthesis=synthesis_config(synthesis or {}),
        temporal=_stage(TemporalConfig, s),
        resume=_stage(ResumeConfig, s, resume=resume),
        runtime=_stage(RuntimeConfig, s),
    )


def synthesis_config(options: Mapping[str, Any]) -> SynthesisConfig:
    """A :class:`SynthesisConfig` from a preset's ``[synthesis]`` table (unknown keys rejected)."""
    known = set(SynthesisConfig.__dataclass_fields__)
    bad = sorted(set(options) - known)
    if bad:
        raise S2VError(f"unknown synthesis setting {bad[0]!r}; known: {', '.join(sorted(known))}")
    try:
        return SynthesisConfig(**options)
    except TypeError as e:
        raise S2VError(f"bad synthesis settings: {e}") from None

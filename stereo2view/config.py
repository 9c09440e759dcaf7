"""Typed run configuration: one frozen dataclass per stage, a :class:`PipelineConfig`, presets.

Data flow: ``settings`` (a flat mapping, see :data:`SETTINGS`) -> :func:`build_config` ->
:class:`PipelineConfig` -> :func:`stereo2view.pipeline.run`. Presets are TOML files whose keys are
the same settings (grouped in tables for readability). :func:`merge_settings` layers
``defaults < preset < explicit`` so that a flag the user gave always wins over the preset,
and a flag the user did not give never overrides the preset.

Conventions: disparity ``d = x_L - x_R`` in px at input resolution (signed ranges allowed);
positions ``p``: 0 = left view, 1 = right view, outside ``[0, 1]`` extrapolates.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from .displays import DISPLAYS, QUILT_FITS
from .errors import S2VError
from .synthesis.views import SynthesisConfig, evenly_spaced_positions
from .types import DisparityRange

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
    "PipelineConfig",
    "Preset",
    "list_presets",
    "load_preset",
    "merge_settings",
    "build_config",
    "config_from_settings",
]

LAYOUTS = ("auto", "sbs", "hsbs", "tab", "htab")
STEREO_PACKS = ("sbs", "hsbs", "tab", "htab")
PACKS = ("auto", *STEREO_PACKS, "anaglyph", "quilt", "separate", "frames", "none")
EXPORTS = ("disparity", "confidence", "depth")
TEMPORAL_MODES = ("auto", "on", "off")
#: Video outputs are written in segments of this many frames (joined at the end; see --resume).
DEFAULT_SEGMENT_FRAMES = 240

#: Fallback of the automatic range (no ``--range``, or ``--range auto``) when an input gives too
#: few feature matches (a 3D movie's signed range).
#: It is narrowed to fit images narrower than 4x its extent (see :meth:`DisparityConfig.range_for`).
DEFAULT_RANGE = (-100.0, 100.0)
#: Number of evenly spaced views when neither ``--views`` nor ``--positions`` is set.
DEFAULT_VIEWS = 5


def evenly_spaced(k: int) -> tuple[float, ...]:
    """``k`` positions evenly spaced over ``[0, 1]`` (``k = 1`` -> ``(0.5,)``)."""
    if k == 1:
        return (0.5,)
    if k < 1:
        raise S2VError(f"--views must be >= 1, got {k}")
    return tuple(evenly_spaced_positions(k))


# ---------------------------------------------------------------------------------------------
# Stage configs


@dataclass(frozen=True)
class InputConfig:
    """What to decode. ``paths``: one packed video/still/folder, or two (left, right) inputs.

    ``layout``: packing of a single input (``auto`` detects it); ``swap_eyes``: right eye first.
    ``start``/``frames``/``step``: frame selection in source frame numbers (``frames=None`` = to
    the end).
    """

    paths: tuple[Path, ...]
    layout: str = "auto"
    swap_eyes: bool = False
    start: int = 0
    frames: int | None = None
    step: int = 1

    def __post_init__(self) -> None:
        object.__setattr__(self, "paths", tuple(Path(p) for p in self.paths))
        if not 1 <= len(self.paths) <= 2:
            raise S2VError(f"give one packed input or two (left, right) inputs, got {len(self.paths)}")
        if self.layout not in LAYOUTS:
            raise S2VError(f"unknown layout {self.layout!r}; choose one of: {', '.join(LAYOUTS)}")
        if self.start < 0:
            raise S2VError(f"--start must be >= 0, got {self.start}")
        if self.frames is not None and self.frames < 1:
            raise S2VError(f"--frames must be >= 1, got {self.frames}")
        if self.step < 1:
            raise S2VError(f"--step must be >= 1, got {self.step}")


@dataclass(frozen=True)
class DisparityConfig:
    """Disparity stage: registered backend ``model`` and the signed search ``range``.

    ``range=None`` means automatic (``--range auto``, also without ``--range``): the pipeline
    estimates it from a few frames (:mod:`stereo2view.disparity.autorange`) and falls back to
    :meth:`range_for` (the default :data:`DEFAULT_RANGE`, narrowed for small images).
    ``options``: extra keyword arguments for the backend factory.
    """

    model: str = "sgbm"
    range: DisparityRange | None = None
    options: Mapping[str, Any] = field(default_factory=dict)

    def range_for(self, image_width: int) -> DisparityRange:
        """The range to search in an image ``image_width`` px wide (raises ``S2VError`` if an
        explicit range cannot fit)."""
        if self.range is not None:
            try:
                self.range.check_fits(image_width)
            except ValueError as e:
                raise S2VError(str(e)) from None
            return self.range
        lo, hi = DEFAULT_RANGE
        limit = max(1, image_width // 4)
        if max(-lo, hi) > limit:
            log.info(
                "default range %g..%g narrowed to %d..%d for a %d px wide image",
                lo,
                hi,
                -limit,
                limit,
                image_width,
            )
            lo, hi = -limit, limit
        return DisparityRange(float(lo), float(hi))


@dataclass(frozen=True)
class ViewsConfig:
    """Positions of the views to synthesize (0 = left, 1 = right); empty = no synthesis."""

    positions: tuple[float, ...] = evenly_spaced(DEFAULT_VIEWS)

    def __post_init__(self) -> None:
        object.__setattr__(self, "positions", tuple(float(p) for p in self.positions))
        if not all(math.isfinite(p) for p in self.positions):
            raise S2VError(f"view positions must be finite numbers, got {self.positions}")


@dataclass(frozen=True)
class CameraConfig:
    """Camera for ``depth`` export: ``Z = focal_px * baseline / (d - disparity_at_infinity)``."""

    focal_px: float | None = None
    baseline: float | None = None
    disparity_at_infinity: float = 0.0

    def __post_init__(self) -> None:
        if self.focal_px is not None and not (self.focal_px > 0 and math.isfinite(self.focal_px)):
            raise S2VError(f"--focal-px must be > 0, got {self.focal_px}")
        if self.baseline is not None and not (self.baseline > 0 and math.isfinite(self.baseline)):
            raise S2VError(f"--baseline must be > 0, got {self.baseline}")

    @property
    def complete(self) -> bool:
        return self.focal_px is not None and self.baseline is not None


@dataclass(frozen=True)
class OutputConfig:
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

    path: Path | None = None
    pack: str = "auto"
    export: tuple[str, ...] = ()
    quilt_grid: tuple[int, int] | None = None
    quilt: str | None = None
    quilt_size: tuple[int, int] | None = None
    quilt_fit: str = "pad"
    preview: bool = False
    preview_every: int | None = None

    def __post_init__(self) -> None:
        if self.path is not None:
            object.__setattr__(self, "path", Path(self.path))
        if self.pack not in PACKS:
            raise S2VError(f"unknown --pack {self.pack!r}; choose one of: {', '.join(PACKS)}")
        bad = [e for e in self.export if e not in EXPORTS]
        if bad:
            raise S2VError(f"unknown --export {bad[0]!r}; choose from: {', '.join(EXPORTS)}")
        if self.quilt_grid is not None and (len(self.quilt_grid) != 2 or min(self.quilt_grid) < 1):
            raise S2VError(f"quilt grid must be COLSxROWS with both >= 1, got {self.quilt_grid}")
        if self.quilt is not None and self.quilt not in DISPLAYS:
            raise S2VError(f"unknown --quilt {self.quilt!r}; choose one of: {', '.join(DISPLAYS)}")
        if self.quilt_size is not None and (len(self.quilt_size) != 2 or min(self.quilt_size) < 16):
            raise S2VError(f"--quilt-size must be WxH with both >= 16, got {self.quilt_size}")
        if self.quilt_fit not in QUILT_FITS:
            raise S2VError(f"unknown --quilt-fit {self.quilt_fit!r}; choose one of: {', '.join(QUILT_FITS)}")
        if self.preview_every is not None and self.preview_every < 1:
            raise S2VError(f"--preview-every must be >= 1, got {self.preview_every}")


@dataclass(frozen=True)
class TemporalConfig:
    """Temporal filter of the disparities (see :mod:`stereo2view.temporal`).

    ``mode``: ``on``, ``off`` or ``auto`` (on for videos and frame folders, off for one pair).
    ``memory``: cap of the accumulated history weight, in frames of confidence 1 (the steady-state
    weight of a new, fully confident frame at a static pixel is ``1 / (1 + memory)``).
    ``change``: intensity change (largest per RGB channel, ``[0, 1]`` units, after a
    ``blur``-sigma Gaussian) at which a pixel counts as changed (its history weight falls as
    ``exp(-(dI / change)^2 / 2)``).
    ``jump``: disparity change (5x5 median), px, at which the history is also forgotten (0 = off:
    on the generated benchmark it costs half the flicker reduction for no accuracy gain once the
    change test is per colour channel).
    ``cut``: mean intensity change above which the frame is a cut and the history is dropped.
    ``flow``: motion-compensate the history with dense optical flow (for camera motion).
    """

    mode: str = "auto"
    memory: float = 4.0
    change: float = 0.03
    jump: float = 0.0
    cut: float = 0.12
    blur: float = 1.0
    flow: bool = False

    def __post_init__(self) -> None:
        if self.mode not in TEMPORAL_MODES:
            raise S2VError(f"unknown --temporal {self.mode!r}; choose one of: {', '.join(TEMPORAL_MODES)}")
        if not (self.memory >= 0 and self.change > 0 and self.cut > 0 and self.blur >= 0 and self.jump >= 0):
            raise S2VError("temporal filter: memory, jump, blur must be >= 0, change and cut > 0")

    def active_for(self, source_kind: str) -> bool:
        """Whether the filter runs for a source of this kind (``auto``: every multi-frame source)."""
        if self.mode == "auto":
            return source_kind in ("video", "two_videos", "frames")
        return self.mode == "on"


@dataclass(frozen=True)
class ResumeConfig:
    """Resumable runs: video outputs are written in ``segment_frames``-frame segments under
    ``<output>.parts/`` and joined by stream copy at the end; ``resume`` continues an
    interrupted run with the same settings (complete segments / frame files are kept)."""

    resume: bool = False
    segment_frames: int = DEFAULT_SEGMENT_FRAMES

    def __post_init__(self) -> None:
        if self.segment_frames < 1:
            raise S2VError(f"--segment-frames must be >= 1, got {self.segment_frames}")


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


def _float_pair(v: Any) -> tuple[float, float]:
    if isinstance(v, str):
        v = v.replace(",", " ").split()
    vals = tuple(float(x) for x in v)
    if len(vals) != 2:
        raise ValueError("expected two numbers MIN MAX")
    return vals  # type: ignore[return-value]


def _range(v: Any) -> tuple[float, float] | str:
    """``MIN MAX`` or ``"auto"`` (estimated from the input, see stereo2view.disparity.autorange)."""
    if isinstance(v, str) and v.strip().lower() == "auto":
        return "auto"
    return _float_pair(v)


def _floats(v: Any) -> tuple[float, ...]:
    if isinstance(v, (int, float)):
        return (float(v),)
    if isinstance(v, str):
        v = v.replace(",", " ").split()
    return tuple(float(x) for x in v)


def _names(v: Any) -> tuple[str, ...]:
    if isinstance(v, str):
        v = v.split(",")
    return tuple(dict.fromkeys(str(x).strip().lower() for x in v if str(x).strip()))


def _grid(v: Any) -> tuple[int, int]:
    if isinstance(v, str):
        v = v.lower().split("x")
    vals = tuple(int(x) for x in v)
    if len(vals) != 2:
        raise ValueError("expected COLSxROWS")
    return vals  # type: ignore[return-value]


def _bool(v: Any) -> bool:
    if isinstance(v, bool):
        return v
    raise ValueError("expected true or false")


def _int(v: Any) -> int:
    if isinstance(v, bool) or (isinstance(v, float) and not v.is_integer()):
        raise ValueError("expected an integer")
    return int(v)


def _str(v: Any) -> str:
    if not isinstance(v, str):
        raise ValueError("expected a string")
    return v


def _opt_float(v: Any) -> float:
    if isinstance(v, bool):
        raise ValueError("expected a number")
    return float(v)


@dataclass(frozen=True)
class Setting:
    """One setting: preset table, value parser, CLI flag (for messages and listings)."""

    table: str
    parse: Any
    flag: str


#: Every key a preset may set (grouped in these TOML tables) and the CLI flag that sets it.
SETTINGS: dict[str, Setting] = {
    "layout": Setting("input", _str, "--layout"),
    "swap_eyes": Setting("input", _bool, "--swap-eyes"),
    "start": Setting("input", _int, "--start"),
    "frames": Setting("input", _int, "--frames"),
    "step": Setting("input", _int, "--step"),
    "model": Setting("disparity", _str, "--model"),
    "temporal": Setting("disparity", _str, "--temporal"),
    "range": Setting("disparity", _range, "--range"),
    "views": Setting("views", _int, "--views"),
    "positions": Setting("views", _floats, "--positions"),
    "pack": Setting("output", _str, "--pack"),
    "export": Setting("output", _names, "--export"),
    "quilt_grid": Setting("output", _grid, "--quilt-grid"),
    "quilt": Setting("output", _str, "--quilt"),
    "quilt_size": Setting("output", _grid, "--quilt-size"),
    "quilt_fit": Setting("output", _str, "--quilt-fit"),
    "preview": Setting("output", _bool, "--preview"),
    "preview_every": Setting("output", _int, "--preview-every"),
    "segment_frames": Setting("output", _int, "--segment-frames"),
    "focal_px": Setting("camera", _opt_float, "--focal-px"),
    "baseline": Setting("camera", _opt_float, "--baseline"),
    "disparity_at_infinity": Setting("camera", _opt_float, "--disparity-at-infinity"),
}

#: Settings that describe the same thing: setting one explicitly drops the others from a preset.
EXCLUSIVE_GROUPS: tuple[frozenset[str], ...] = (frozenset({"views", "positions"}),)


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
    earlier layers (``--views 9`` over a preset with ``positions`` means 9 views).
    """
    merged: dict[str, Any] = {}
    for layer in layers:
        for key in layer:
            for group in EXCLUSIVE_GROUPS:
                if key in group:
                    for other in group - {key}:
                        merged.pop(other, None)
        merged.update(layer)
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
        parts = []
        for key, value in self.settings.items():
            flag = SETTINGS[key].flag
            if isinstance(value, bool):
                parts.append(flag if value else "")
            elif key == "export":
                parts.append(f"{flag} {','.join(value)}")
            elif key in ("quilt_grid", "quilt_size"):
                parts.append(f"{flag} {value[0]}x{value[1]}")
            elif isinstance(value, tuple):
                parts.append(f"{flag} " + " ".join(f"{v:g}" for v in value))
            else:
                parts.append(f"{flag} {value}")
        parts += [f"synthesis.{k}={v}" for k, v in self.synthesis.items()]
        return " ".join(p for p in parts if p)


def _preset_dir():
    return resources.files("stereo2view.presets")


def list_presets() -> list[Preset]:
    """The built-in presets (``presets/*.toml`` shipped in the package), sorted by name."""
    names = sorted(p.name[:-5] for p in _preset_dir().iterdir() if p.name.endswith(".toml"))
    return [load_preset(n) for n in names]


def parse_preset(text: str, name: str, origin: str) -> Preset:
    """Parse preset TOML ``text``. Keys go in the tables of :data:`SETTINGS` (or at top level);
    ``description`` is free text; a ``[synthesis]`` table is passed to the synthesis stage."""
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
        if isinstance(value, dict):
            for sub, v in value.items():
                if sub in SETTINGS and SETTINGS[sub].table != key:
                    raise S2VError(f"{origin}: {sub!r} belongs in [{SETTINGS[sub].table}], not [{key}]")
                flat[sub] = v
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


def config_from_settings(
    inputs: Iterable[str | Path],
    settings: Mapping[str, Any],
    output: str | Path | None = None,
    synthesis: Mapping[str, Any] | None = None,
    views_implied: bool = True,
    resume: bool = False,
) -> PipelineConfig:
    """Turn merged, parsed settings into the stage configs (defaults for missing keys).

    With ``export`` set and no view settings (``views_implied=False``), no views are
    synthesized (``pack = none``): the run only writes the EXRs.
    """
    s = dict(settings)
    inp = InputConfig(
        paths=tuple(inputs),
        layout=s.get("layout", "auto"),
        swap_eyes=s.get("swap_eyes", False),
        start=s.get("start", 0),
        frames=s.get("frames"),
        step=s.get("step", 1),
    )
    drange = None  # no range, or "auto": estimated from the input by the pipeline
    if "range" in s and s["range"] != "auto":
        try:
            drange = DisparityRange(*s["range"])
        except ValueError as e:
            raise S2VError(f"--range: {e}") from None
    disp = DisparityConfig(model=s.get("model", "sgbm"), range=drange)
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
    cam = CameraConfig(
        focal_px=s.get("focal_px"),
        baseline=s.get("baseline"),
        disparity_at_infinity=s.get("disparity_at_infinity", 0.0),
    )
    out = OutputConfig(
        path=Path(output) if output else None,
        pack=pack,
        export=export,
        quilt_grid=s.get("quilt_grid"),
        quilt=s.get("quilt"),
        quilt_size=s.get("quilt_size"),
        quilt_fit=s.get("quilt_fit", "pad"),
        preview=bool(s.get("preview", False)) or "preview_every" in s,  # --preview-every N implies it
        preview_every=s.get("preview_every"),
    )
    return PipelineConfig(
        input=inp,
        disparity=disp,
        views=ViewsConfig(positions),
        camera=cam,
        output=out,
        synthesis=synthesis_config(synthesis or {}),
        temporal=TemporalConfig(mode=s.get("temporal", "auto")),
        resume=ResumeConfig(resume=resume, segment_frames=s.get("segment_frames", DEFAULT_SEGMENT_FRAMES)),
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

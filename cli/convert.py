"""The convert command: ``stereo2view INPUT [INPUT2] [flags]``.

Only the flags the user actually typed become explicit settings (argparse defaults are
suppressed), so a preset's values survive unless a flag overrides them; the rest is
:func:`stereo2view.config.build_config` and :func:`stereo2view.pipeline.run`.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
from collections.abc import Sequence
from contextlib import contextmanager

from ..config import DEFAULT_RANGE, DEFAULT_VIEWS, EXPORTS, LAYOUTS, PACKS, build_config
from ..disparity.base import list_backends
from ..displays import DISPLAYS, QUILT_FITS
from .main import PROG, Parser, global_options, setup_logging, version_string

log = logging.getLogger("stereo2view.cli")

S = argparse.SUPPRESS

DESCRIPTION = """\
Estimate a signed disparity map for every stereo frame and synthesize new views:
a gentler stereo pair for a 3D movie, many views for a multiview display (Looking Glass
quilt), or disparity/depth EXRs for a compositor.

Inputs: a side-by-side or top-bottom video (full or half), two videos (left right), a folder of
frames (left/ + right/ subfolders, *_L/*_R or *.left/*.right names, or packed frames), one
image pair (left right) or one packed still (.jps: right eye first)."""

EPILOG = f"""\
defaults (no flags): range auto (feature matches on 5 frames plus a safety margin, shown on stderr;
  {DEFAULT_RANGE[0]:g}..{DEFAULT_RANGE[1]:g} px, narrowed to +-width/4 for eyes narrower than 400 px, when
  too few matches), model sgbm, {DEFAULT_VIEWS} views evenly spaced from the left (0) to the
  right (1) view, --pack auto (a quilt for 3+ views, the input's own packing for 2 views, a plain
  stream for 1), output next to the first input as <stem>_s2v... (a folder <stem>_s2v/ when the
  run writes several files or EXRs). With --export and no view flags only the EXRs are written.

examples:
  {PROG} movie_SBS.mkv --range -100 100            5-view quilt video, audio copied
  {PROG} movie.mkv --preset comfort                gentler 3D: positions 0.25 0.75, packed like the input
  {PROG} left.mp4 right.mp4 --positions 0.25 0.75 --pack sbs -o out.mp4
  {PROG} shots/sh010/ --preset comfort -o out/     frame folder in, frame folders out (bit depth kept)
  {PROG} movie.mkv --export disparity,confidence -o exr/    EXRs only: exr/movie.000000.exr ...
  {PROG} pair_L.png pair_R.png --range 0 64 --views 9 --pack frames
  {PROG} clip.mp4 --preset lookingglass            48 views, 8x6 quilt named *_qs8x6a<aspect>
  {PROG} presets                                   list the presets and what they set

other commands: {PROG} presets | eval | train  (see '{PROG} COMMAND --help')
exit status: 0 ok, 1 error, 2 bad usage, 130 interrupted (Ctrl-C); docs/usage.md has the details."""


def _export_list(text: str) -> tuple[str, ...]:
    names = tuple(dict.fromkeys(t.strip().lower() for t in text.split(",") if t.strip()))
    bad = [n for n in names if n not in EXPORTS]
    if bad or not names:
        raise argparse.ArgumentTypeError(
            f"invalid choice {bad[0] if bad else text!r} (choose from {', '.join(EXPORTS)}, comma-separated)"
        )
    return names


def _grid(text: str) -> tuple[int, int]:
    try:
        cols, rows = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected COLSxROWS like 8x6, got {text!r}") from None
    if cols < 1 or rows < 1:
        raise argparse.ArgumentTypeError(f"expected COLSxROWS with both >= 1, got {text!r}")
    return cols, rows


def _nonneg_int(text: str) -> int:
    v = int(text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {v}")
    return v


def _pos_int(text: str) -> int:
    v = int(text)
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {v}")
    return v


def _pos_float(text: str) -> float:
    v = float(text)
    if not v > 0 or v == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text}")
    return v


def build_parser() -> argparse.ArgumentParser:
    backends = list_backends()
    p = Parser(
        prog=PROG,
        usage=f"{PROG} INPUT [INPUT2] [options]\n       {PROG} {{presets,eval,train}} ...",
        description=DESCRIPTION,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        parents=[global_options()],
        argument_default=S,
    )
    p.add_argument("--version", action="version", version=version_string())
    p.add_argument(
        "inputs",
        nargs="+",
        metavar="INPUT",
        help="one packed video / still / frame folder, or two inputs: left right",
    )

    g = p.add_argument_group("input")
    g.add_argument(
        "--layout",
        choices=LAYOUTS,
        help="packing of a single input (default auto: filename tag such as _SBS/_HSBS/_TB/_HTAB, "
        "stream metadata, else the aspect ratio)",
    )
    g.add_argument(
        "--swap-eyes", action="store_true", help="the first half holds the right eye (like _RL files)"
    )
    g.add_argument(
        "--start", type=_nonneg_int, metavar="N", help="first frame to process, 0-based (default 0)"
    )
    g.add_argument("--frames", type=_pos_int, metavar="N", help="process at most N frames (default: all)")
    g.add_argument(
        "--step",
        type=_pos_int,
        metavar="N",
        help="take every Nth frame (default 1; video output fps is divided by N)",
    )

    g = p.add_argument_group("disparity")
    g.add_argument(
        "--range",
        nargs=2,
        type=float,
        metavar=("MIN", "MAX"),
        help="signed disparity search range in px, d = x_left - x_right, or 'auto' (the default): "
        "estimated from sparse feature matches on 5 frames plus a safety margin (see "
        "'stereo2view analyze' for a per-shot report)",
    )
    g.add_argument("--range-auto", dest="range", action="store_const", const="auto", help=S)
    g.add_argument(
        "--model",
        choices=sorted(backends),
        help="disparity backend (default sgbm): " + "; ".join(f"{k}: {v}" for k, v in backends.items()),
    )

    g.add_argument(
        "--temporal",
        choices=("auto", "on", "off"),
        help="temporal filtering of the disparities: static content stops flickering "
        "(default auto: on for videos and frame folders, off for one pair)",
    )

    g = p.add_argument_group("views")
    v = g.add_mutually_exclusive_group()
    v.add_argument(
        "--views",
        type=_pos_int,
        metavar="K",
        help=f"K views evenly spaced from 0 (left) to 1 (right) (default {DEFAULT_VIEWS})",
    )
    v.add_argument(
        "--positions",
        nargs="+",
        type=float,
        metavar="P",
        help="explicit view positions: 0 = left, 1 = right, outside [0, 1] extrapolates "
        "(e.g. 0.25 0.75 halves the depth budget)",
    )

    g = p.add_argument_group("output")
    g.add_argument(
        "--pack",
        choices=PACKS,
        help="sbs|hsbs|tab|htab: a stereo pair (exactly two positions); anaglyph: red-cyan (Dubois) "
        "of two positions, to check depth on a plain screen; quilt: Looking Glass quilt "
        "(view 0 bottom-left); separate: one video/image per view; frames: one image sequence "
        "folder per view; none: no views (with --export); auto (default): see below",
    )
    g.add_argument(
        "--quilt-grid",
        type=_grid,
        metavar="COLSxROWS",
        help="quilt grid (default: the --quilt display's, else 45 -> 5x9, 48 -> 8x6, near-square)",
    )
    g.add_argument(
        "--quilt",
        choices=sorted(DISPLAYS),
        help="Looking Glass display: its quilt grid, size and view aspect (manufacturer's figures); "
        "views are rendered at their tile size: "
        + "; ".join(f"{k} = {d.cols}x{d.rows} at {d.width}x{d.height}" for k, d in DISPLAYS.items()),
    )
    g.add_argument(
        "--quilt-size",
        type=_grid,
        metavar="WxH",
        help="quilt frame size in px (overrides the display's; views rendered at WxH / grid)",
    )
    g.add_argument(
        "--quilt-fit",
        choices=QUILT_FITS,
        help="input aspect differs from the display's: pad (default, whole picture) or crop (fill)",
    )
    g.add_argument(
        "--export",
        type=_export_list,
        metavar="LIST",
        help="EXR per frame <name>.<frame:06d>.exr, comma-separated: disparity (disparityL/R.x,y), "
        "confidence (confidence.L, mask.L), depth (depth.Z, needs --focal-px and --baseline)",
    )
    g.add_argument(
        "--preview",
        action="store_true",
        help="also write preview PNGs (disparity and confidence with a px/0..1 colour bar, semi-dense "
        "mask, views with their holes, a contact sheet) of a few frames into <output folder>/preview/ "
        "(<name>_preview/ beside a single output file); the disparity colour scale is the search range",
    )
    g.add_argument(
        "--preview-every",
        type=_pos_int,
        metavar="N",
        help="preview the first frame and every Nth processed frame after it (implies --preview; "
        "default: about 5 previews per run, each frame of a run of up to 5 frames)",
    )
    g.add_argument(
        "-o",
        "--output",
        metavar="PATH",
        help="output file (one video/image) or folder (default: next to the first input)",
    )
    g.add_argument(
        "--preset",
        metavar="NAME",
        help="preset name (see 'stereo2view presets') or a .toml file; flags given override it",
    )
    g.add_argument(
        "--resume",
        action="store_true",
        help="continue an interrupted run with the same settings: complete video segments "
        "(<output>.parts/) and frame/EXR files are kept, the rest is written (a run with other "
        "settings is refused)",
    )
    g.add_argument(
        "--segment-frames",
        type=_pos_int,
        metavar="N",
        help="video outputs are written in segments of N frames, joined by stream copy at the end "
        "(default 240; the temporal filter restarts at each segment)",
    )

    g = p.add_argument_group("camera (for --export depth)")
    g.add_argument("--focal-px", type=_pos_float, metavar="F", help="focal length in px at input resolution")
    g.add_argument(
        "--baseline", type=_pos_float, metavar="B", help="camera baseline (depth comes out in its units)"
    )
    g.add_argument(
        "--disparity-at-infinity",
        type=float,
        metavar="D",
        help="disparity of points at infinity, px (default 0; negative for converged 3D movies)",
    )
    return p


#: argparse destination -> settings key (see stereo2view.config.SETTINGS)
_SETTING_KEYS = (
    "layout",
    "swap_eyes",
    "start",
    "frames",
    "step",
    "range",
    "model",
    "temporal",
    "views",
    "positions",
    "pack",
    "quilt_grid",
    "quilt",
    "quilt_size",
    "quilt_fit",
    "export",
    "preview",
    "preview_every",
    "segment_frames",
    "focal_px",
    "baseline",
    "disparity_at_infinity",
)


def explicit_settings(args: argparse.Namespace) -> dict:
    """The settings the user gave on the command line (argparse defaults are suppressed)."""
    ns = vars(args)
    return {k: ns[k] for k in _SETTING_KEYS if k in ns}


class _Progress:
    """tqdm bar fed by the pipeline's ``progress(done, total)`` callback."""

    def __init__(self, enabled: bool):
        self.enabled, self.bar = enabled, None

    def __call__(self, done: int, total: int | None) -> None:
        if not self.enabled:
            return
        if self.bar is None:
            from tqdm import tqdm

            self.bar = tqdm(
                total=total, unit="frame", desc=PROG, dynamic_ncols=True, file=sys.stderr, smoothing=0.1
            )
        if total is not None and self.bar.total != total:
            self.bar.total = total
        self.bar.update(done - self.bar.n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


@contextmanager
def _stop_on_sigint(stop: threading.Event):
    """First Ctrl-C: stop after the current frame; a second one interrupts at once."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        if stop.is_set():
            raise KeyboardInterrupt
        stop.set()
        log.warning("stopping after the current frame (Ctrl-C again to abort now)")

    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _range_auto(argv: Sequence[str]) -> list[str]:
    """``--range auto`` / ``--range=auto`` -> the hidden ``--range-auto`` (``--range`` takes 2 numbers)."""
    out: list[str] = []
    for arg in argv:
        if out and out[-1] == "--range" and arg.lower() == "auto":
            out[-1] = "--range-auto"
        elif arg.lower() == "--range=auto":
            out.append("--range-auto")
        else:
            out.append(arg)
    return out


def main(argv: Sequence[str]) -> int:
    parser = build_parser()
    args = parser.parse_args(_range_auto(argv))
    setup_logging(args.quiet, args.verbose, args.debug)
    if not args.quiet:  # the automatic range's choice is always shown (stderr)
        auto_log = logging.getLogger("stereo2view.disparity.autorange")
        auto_log.setLevel(min(auto_log.getEffectiveLevel(), logging.INFO))
    if len(args.inputs) > 2:
        parser.error(
            f"give one packed input or two inputs (left right), got {len(args.inputs)}: "
            "put --positions after the inputs"
        )
    cfg = build_config(
        args.inputs,
        explicit_settings(args),
        preset=getattr(args, "preset", None),
        output=getattr(args, "output", None),
        resume=getattr(args, "resume", False),
    )
    log.debug("config: %s", cfg)

    from ..pipeline import run

    stop = threading.Event()
    progress = _Progress(enabled=not args.quiet)
    try:
        with _stop_on_sigint(stop):
            result = run(cfg, progress=progress, stop=stop)
    finally:
        progress.close()
    if not args.quiet:
        secs = sum(result.seconds.values())
        print(
            f"{PROG}: {result.frames} frame(s) in {secs:.1f}s (range {result.range}, {result.backend})"
            + (f"; {result.kept} kept from the interrupted run" if result.kept else ""),
            file=sys.stderr,
        )
    for path in result.outputs:  # stdout carries only the output paths, -q or not
        print(path)
    return 0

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
import time
from collections.abc import Sequence
from contextlib import contextmanager
from typing import Any

from .._text import plural
from ..config import DEFAULT_RANGE_TEXT, DEFAULT_VIEWS, SETTINGS, build_config, stage_titles
from ..settings import Setting
from .main import PROG, SUBCOMMANDS, Parser, global_options, setup_logging, version_string

log = logging.getLogger("stereo2view.cli")

S = argparse.SUPPRESS
TITLES = stage_titles()

DESCRIPTION = """\
Estimate a signed disparity map for every stereo frame and synthesize new views:
a gentler stereo pair for a 3D movie, many views for a multiview display (Looking Glass
quilt), or disparity/depth EXRs for a compositor.

Inputs: a side-by-side or top-bottom video (full or half), two videos (left right), a folder of
frames (left/ + right/ subfolders, *_L/*_R or *.left/*.right names, or packed frames), one
image pair (left right) or one packed still (.jps: right eye first)."""

EPILOG = f"""\
defaults (no flags): range auto (feature matches on 5 frames plus a safety margin, shown on stderr;
  {DEFAULT_RANGE_TEXT}, when too few matches), model sgbm,
  {DEFAULT_VIEWS} views evenly spaced from the left (0) to the right (1) view, --pack auto (a quilt for
  3+ views, the input's own packing for 2 views, a plain stream for 1), output next to the first
  input as <stem>_s2v... (a folder <stem>_s2v/ when the run writes several files or EXRs). With
  --export and no view flags only the EXRs are written. Presets set the same settings in TOML
  tables named like the groups above ([input], [disparity] with [disparity.options], [temporal],
  [views], [output], [camera], [runtime]).

examples:
  {PROG} movie_SBS.mkv --range -100 100            5-view quilt video, audio copied
  {PROG} movie.mkv --preset comfort                gentler 3D: positions 0.25 0.75, packed like the input
  {PROG} left.mp4 right.mp4 --positions 0.25 0.75 --pack sbs -o out.mp4
  {PROG} shots/sh010/ --preset comfort -o out/     frame folder in, frame folders out (bit depth kept)
  {PROG} movie.mkv --export disparity,confidence -o exr/    EXRs only: exr/movie.000000.exr ...
  {PROG} pair_L.png pair_R.png --range 0 64 --views 9 --pack frames
  {PROG} clip.mp4 --preset lookingglass            48 views, 8x6 quilt named *_qs8x6a<aspect>
  {PROG} analyze movie.mkv                         depth budget per shot, suggested --range
  {PROG} presets                                   list the presets and what they set

other commands: {PROG} {" | ".join(SUBCOMMANDS)}  (see '{PROG} COMMAND --help')
exit status: 0 ok, 1 error, 2 bad usage, 130 interrupted (Ctrl-C); docs/usage.md has the details."""


def _cli_type(s: Setting):
    """argparse ``type`` for one value of the setting ``s``: its parser and check, one line."""

    def convert(text: str):
        try:
            return s.parse(text)
        except ValueError as e:
            raise argparse.ArgumentTypeError(str(e)) from None

    convert.__name__ = s.kind  # argparse names it in "invalid <name> value"
    return convert


def limited(kind: str, minimum: float, strict: bool = False):
    """argparse ``type`` for other commands' numbers: ``int``/``float`` at least ``minimum``
    (above it with ``strict``), parsed and checked like a setting."""
    s = Setting(key=kind, table="", name=kind, field=None, kind=kind, help="", minimum=minimum, strict=strict)
    return _cli_type(s)


def add_setting(group, s: Setting) -> None:
    """The argparse flag of the setting ``s`` (generated from its declaration)."""
    kw: dict = {"dest": s.key, "help": s.help_text()}
    if s.metavar is not None:
        kw["metavar"] = s.metavar
    if s.kind == "bool":  # a setting that is on by default can be turned off: --no-<flag>
        kw["action"] = argparse.BooleanOptionalAction if s.default is True else "store_true"
    elif s.kind == "options":
        kw["action"] = "append"
    elif s.kind in ("floats", "range"):  # one float per argument; the setting parser checks the rest
        kw.update(nargs="+" if s.kind == "floats" else 2, type=float)
    elif s.kind == "str" and s.choices is not None:
        kw["choices"] = tuple(s.choices() if callable(s.choices) else s.choices)
    else:
        kw["type"] = _cli_type(s)
    group.add_argument(s.flag, **kw)
    if s.kind == "range":
        group.add_argument(f"{s.flag}-auto", dest=s.key, action="store_const", const="auto", help=S)


def build_parser() -> argparse.ArgumentParser:
    p = Parser(
        prog=PROG,
        usage=f"{PROG} INPUT [INPUT2] [options]\n       {PROG} {{{','.join(SUBCOMMANDS)}}} ...",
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
    groups: dict[str, argparse._ArgumentGroup] = {}
    exclusive: dict[str, argparse._MutuallyExclusiveGroup] = {}
    for s in SETTINGS.values():
        if s.table not in groups:
            groups[s.table] = p.add_argument_group(TITLES.get(s.table, s.table))
        g = groups[s.table]
        if s.exclusive is not None:
            g = exclusive.setdefault(s.exclusive, g.add_mutually_exclusive_group())
        add_setting(g, s)
    g = groups["output"]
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
    return p


def explicit_settings(args: argparse.Namespace) -> dict:
    """The settings the user gave on the command line (argparse defaults are suppressed)."""
    ns = vars(args)
    return {k: ns[k] for k in SETTINGS if k in ns}


class _Progress:
    """Progress fed by the pipeline's ``progress(done, total)`` callback: a tqdm bar on a
    terminal; otherwise (a log file, a pipe) one line every ``every_pct`` % of a known total (every
    ``every_frames`` frames of an unknown one), so logs do not fill with redrawn bars."""

    def __init__(self, enabled: bool, tty: bool | None = None, every_pct: int = 10, every_frames: int = 100):
        self.enabled = enabled
        self.bar: Any = None  # a tqdm bar once the first frame is reported
        self.tty = sys.stderr.isatty() if tty is None else tty
        self.every_pct, self.every_frames = every_pct, every_frames
        self._last_step, self._t0 = -1, 0.0

    def _line(self, done: int, total: int | None) -> None:
        if done == 0:
            self._t0 = time.perf_counter()
            return
        step = done * 100 // (total * self.every_pct) if total else done // self.every_frames
        if step == self._last_step and done != total:
            return
        self._last_step = step
        rate = done / max(time.perf_counter() - self._t0, 1e-9)
        where = f"{done * 100 // total} % ({done}/{total} frames)" if total else plural(done, "frame")
        sys.stderr.write(f"{PROG}: {where}, {rate:.2f} frames/s\n")
        sys.stderr.flush()

    def __call__(self, done: int, total: int | None) -> None:
        if not self.enabled:
            return
        if not self.tty:
            self._line(done, total)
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
    """First Ctrl-C (or SIGTERM, as a batch scheduler sends before killing a job): stop after the
    current frame, keeping complete segments and frames for --resume; a second one interrupts at once."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        if stop.is_set():
            raise KeyboardInterrupt
        stop.set()
        what = "Ctrl-C" if signum == signal.SIGINT else signal.Signals(signum).name
        log.warning("%s: stopping after the current frame (Ctrl-C again to abort now)", what)

    previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, h in previous.items():
            signal.signal(sig, h)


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

    stop = threading.Event()
    progress = _Progress(enabled=not args.quiet)
    t0 = time.perf_counter()
    try:
        with _stop_on_sigint(stop):
            if cfg.runtime.executor == "ray":
                from ..executor import run_ray

                rt = cfg.runtime
                result = run_ray(cfg, progress, stop, address=rt.ray_address, workers=rt.workers)
            else:
                from ..pipeline import run

                result = run(cfg, progress=progress, stop=stop)
    finally:
        progress.close()
    if cfg.resume.segment is not None and not args.quiet:
        print(
            f"{PROG}: segment {cfg.resume.segment} done; when every job is, run "
            f"'{PROG} join {result.outputs[0] if len(result.outputs) == 1 else '<output folder>'}'",
            file=sys.stderr,
        )
    if not args.quiet:
        secs = time.perf_counter() - t0  # wall time: the stages overlap, their sum is not the time taken
        print(
            f"{PROG}: {plural(result.frames, 'frame')} in {secs:.1f}s "
            f"(range {result.range}, {result.backend})"
            + (f"; {result.kept} kept from the interrupted run" if result.kept else "")
            + (
                f"; {plural(result.repeated, 'bad input frame')} replaced by the previous one"
                if result.repeated
                else ""
            ),
            file=sys.stderr,
        )
    for path in result.outputs:  # stdout carries only the output paths, -q or not
        print(path)
    return 0

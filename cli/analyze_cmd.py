"""``stereo2view analyze INPUT [INPUT2]``: depth-budget report per shot (see stereo2view.analysis)."""

from __future__ import annotations

import argparse
import json
import sys
import threading
from pathlib import Path

import numpy as np

from .._text import plural
from ..analysis import AnalysisOptions, analyze
from ..analysis_plot import plot_report
from ..config import LAYOUTS
from ..disparity.vertical import MIN_OFFSET
from ..errors import OutputError
from ..io import BAD_FRAME_POLICIES
from ..io.frames import write_image
from ..io.source import open_stereo_source
from .convert import _Progress, _stop_on_sigint, limited
from .main import PROG

_nonneg_int, _pos_int, _pos_float = limited("int", 0), limited("int", 1), limited("float", 0, strict=True)

DESCRIPTION = """\
Report the disparity (depth budget) of a stereo input per shot: cuts are detected on the decoded
frames; a sample of frames (default about one per second of video) gets a fast estimate (sparse
feature matches, then a coarse dense SGBM); per shot and overall it prints the distribution in px
and in % of the eye width (min, p1, p5, p50, p95, p99, max), a suggested --range (p0.5..p99.5
plus 15 % of the span + 8 px) and comfort --positions: the pair (0.5 - s/2, 0.5 + s/2) that
scales disparities by s so that p1 stays within --max-behind % (behind the screen, d < 0) and p99
within --max-front % (in front, d > 0). Writes <stem>_analyze.png (histogram + timeline) and
<stem>_analyze.json into the report folder."""


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "analyze",
        help="per-shot disparity / depth-budget report, suggested range and comfort positions",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("inputs", nargs="+", metavar="INPUT", help="one packed input, or two inputs: left right")
    p.add_argument(
        "--layout", choices=LAYOUTS, default="auto", help="packing of a single input (default auto)"
    )
    p.add_argument("--swap-eyes", action="store_true", help="the first half holds the right eye")
    p.add_argument("--start", type=_nonneg_int, default=0, metavar="N", help="first frame (default 0)")
    p.add_argument("--frames", type=_pos_int, default=None, metavar="N", help="at most N frames")
    p.add_argument(
        "--on-bad-frame",
        choices=BAD_FRAME_POLICIES,
        default="stop",
        help="a video frame that cannot be decoded or a truncated stream: stop with an error, or "
        "repeat the previous good frame with a warning (default stop)",
    )
    p.add_argument(
        "--every",
        type=_pos_int,
        default=None,
        metavar="N",
        help="estimate every Nth frame of a shot (default: one per second of video, 24 for frame "
        "folders; at least 8 samples for short inputs); the first frame of each shot is always sampled",
    )
    p.add_argument(
        "--max-width", type=_pos_int, default=480, metavar="PX", help="dense estimate width (default 480)"
    )
    p.add_argument(
        "--max-behind",
        type=_pos_float,
        default=2.0,
        metavar="PCT",
        help="comfort budget behind the screen (d < 0), %% of width (default 2)",
    )
    p.add_argument(
        "--max-front",
        type=_pos_float,
        default=3.0,
        metavar="PCT",
        help="comfort budget in front of the screen (d > 0), %% of width (default 3)",
    )
    p.add_argument("--json", action="store_true", help="print the report as JSON on stdout")
    p.add_argument(
        "-o", "--output", metavar="DIR", help="folder for the PNG and JSON (default: next to the input)"
    )
    p.set_defaults(func=run)


def _fmt_stats(d: dict, unit: str) -> str:
    return "  ".join(f"{k} {v:g}{unit}" for k, v in d.items()) if d else "-"


def format_report(rep: dict) -> str:
    """The human-readable report (stdout without --json)."""
    lines = [
        f"{rep['input']}: eyes {rep['eye_width']}x{rep['eye_height']}, "
        f"{plural(rep['frames_decoded'], 'frame')}, {plural(len(rep['shots']), 'shot')} "
        f"(cuts at {', '.join(map(str, rep['cuts'])) or 'none'}), "
        f"{rep['frames_sampled']} sampled (every {rep['sample_every']})",
    ]
    for s in [*rep["shots"], rep["overall"]]:
        head = "overall" if s["index"] < 0 else f"shot {s['index']}"
        rng = s["suggested_range"]
        lines += [
            f"{head}: frames {s['start']}..{s['end']} ({s['frames']}, {s['samples']} sampled)",
            f"  d px : {_fmt_stats(s['disparity_px'], '')}",
            f"  d %W : {_fmt_stats(s['disparity_pct'], '%')}",
            f"  budget used: behind {s['behind_pct']:g}%, front {s['front_pct']:g}% of width; "
            f"suggested --range {rng[0]:g} {rng[1]:g}"
            if rng
            else "  no disparities found",
            f"  comfort --positions {s['comfort_positions'][0]:g} {s['comfort_positions'][1]:g} "
            f"(scale {s['scale']:g})",
        ]
        vert = s.get("vertical")
        if vert:
            note = (
                "; the learned backend undoes it (sgbm: --model-option align_rows=true)"
                if vert["max_px"] >= MIN_OFFSET
                else ""
            )
            lines.append(
                f"  vertical: right view's rows off by dy = {vert['offset_px']:+g} {vert['roll_px']:+g} u "
                f"{vert['scale_px']:+g} v px, up to {vert['max_px']:g} px ({vert['max_pct_of_height']:g}% "
                f"of the height; {plural(vert['frames'], 'frame')}){note}"
            )
        if s.get("convergence") is not None:
            lines.append(
                f"  converged: --convergence {s['convergence']:g} --max-parallax {s['max_parallax']:g}% "
                "(nearest large object at the screen, depth within the budget)"
            )
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    if len(args.inputs) > 2:
        from .main import UsageError

        raise UsageError(f"give one packed input or two inputs (left right), got {len(args.inputs)}")
    opts = AnalysisOptions(
        every=args.every, max_width=args.max_width, max_behind=args.max_behind, max_front=args.max_front
    )
    stop = threading.Event()
    progress = _Progress(enabled=not args.quiet)
    with open_stereo_source(
        args.inputs,
        layout=args.layout,
        swap_eyes=args.swap_eyes,
        start=args.start,
        frames=args.frames,
        on_bad_frame=args.on_bad_frame,
    ) as src:
        info = src.info
        name = Path(args.inputs[0]).name
        try:
            with _stop_on_sigint(stop):
                report = analyze(
                    src,
                    info.eye_width,
                    info.eye_height,
                    fps=float(info.fps) if info.fps else None,
                    frame_count=info.frame_count,
                    options=opts,
                    name=name,
                    progress=progress,
                    stop=stop,
                )
        finally:
            progress.close()
    stem = info.input_stem
    folder = Path(args.output) if args.output else Path(args.inputs[0]).absolute().parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError(f"cannot create the report folder {folder}: {e.strerror or e}") from None
    png, js = folder / f"{stem}_analyze.png", folder / f"{stem}_analyze.json"
    data = report.to_dict()
    data["plot"] = str(png)
    write_image(png, plot_report(report).astype("float32") / 255.0, np.uint8)
    tmp = js.with_name(f".{js.name}.part")
    tmp.write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")
    tmp.replace(js)
    print(json.dumps(data, indent=1) if args.json else format_report(data))
    if not args.quiet:
        print(f"{PROG}: wrote {png} and {js}", file=sys.stderr)
    return 0

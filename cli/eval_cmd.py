"""``stereo2view eval``: score disparity backends and view synthesis on data with ground truth.

Sub-commands::

    stereo2view eval disparity [DATASET ...] --model sgbm semidense --protocol plain shift range [--json]
    stereo2view eval views [middlebury2006] --model gt sgbm dissolve [--json]
    stereo2view eval disparity --model learned --model-option learned.edge_median=0   # a variant
    stereo2view eval speed --model sgbm --size 1920x1080 --range -100 100 --repeat 3

Tables show means over each dataset's samples; ``--json`` prints everything (per sample too).
Data are read from ``--data-root``, else ``$STEREO2VIEW_DATA``, else ``../shared/data/dev``.
"""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

from stereo2view.config import user_range
from stereo2view.disparity.autorange import DEFAULT_RANGE
from stereo2view.disparity.base import list_backends
from stereo2view.errors import S2VError
from stereo2view.evaluation.datasets import DATASETS, dataset_available
from stereo2view.evaluation.disparity_eval import PROTOCOLS, WIDE_RANGE, evaluate_disparity
from stereo2view.evaluation.speed import benchmark_backend
from stereo2view.evaluation.view_eval import SPECIAL_SOURCES, evaluate_views
from stereo2view.settings import parse_options

_DISP_COLS = (
    ("EPE", "epe"),
    ("bad1", "bad1"),
    ("bad2", "bad2"),
    ("bad3", "bad3"),
    ("D1", "d1"),
    ("dens", "density"),
)
_DISP_LEGEND = (
    "dense = Disparity.left on every GT pixel; valid = only Disparity.valid pixels (dens = % of GT pixels\n"
    "covered); all = GT pixels, noc = non-occluded; |Δbad2| = mean over samples of |bad2 - bad2(plain)| on\n"
    "the same pixels (valid rows: the pixels valid in both runs)."
)
_VIEW_COLS = (("PSNR", "psnr"), ("SSIM", "ssim"), ("PSNRb", "psnr_both"), ("SSIMb", "ssim_both"))


def register(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add ``eval`` (with ``disparity``, ``views``, ``speed``) to the top-level sub-parsers."""
    backends = list(list_backends())
    p = subparsers.add_parser(
        "eval",
        help="score disparity backends and view synthesis against ground truth",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = p.add_subparsers(dest="eval_command", metavar="{disparity,views,speed}", required=True)

    d = sub.add_parser(
        "disparity", help="EPE / bad-x / D1 / density under the plain, shift and range protocols"
    )
    d.add_argument(
        "datasets", nargs="*", metavar="DATASET", help=f"datasets (default: all found): {', '.join(DATASETS)}"
    )
    d.add_argument("--model", nargs="+", default=["sgbm"], choices=backends, help="backends (default: sgbm)")
    d.add_argument(
        "--protocol",
        nargs="+",
        default=list(PROTOCOLS),
        choices=PROTOCOLS,
        help="plain: dataset range; shift: right view shifted so GT is signed; range: wide range",
    )
    d.add_argument(
        "--wide-range",
        type=int,
        default=WIDE_RANGE,
        metavar="R",
        help=f"the range protocol searches -R..R, clamped to the image (default {WIDE_RANGE})",
    )
    d.add_argument("--pad", choices=("edge", "reflect"), default="edge", help="padding of the shift protocol")
    _common(d)

    v = sub.add_parser("views", help="PSNR / SSIM of synthesized intermediate and outer views")
    v.add_argument(
        "dataset", nargs="?", default="middlebury2006", help="a multi-view dataset (middlebury2006)"
    )
    v.add_argument(
        "--model",
        nargs="+",
        default=["gt", "sgbm", "dissolve"],
        choices=[*SPECIAL_SOURCES, *backends],
        help="disparity sources: gt, dissolve (cross-dissolve baseline) or backends",
    )
    v.add_argument(
        "--position", nargs="+", type=float, help="view positions (default: every real extra view)"
    )
    _common(v)

    s = sub.add_parser("speed", help="time a backend on a synthetic pair (seconds, peak memory, JSON)")
    s.add_argument("--model", default="sgbm", choices=backends)
    s.add_argument("--size", default="1920x1080", type=_size, help="WIDTHxHEIGHT (default 1920x1080)")
    s.add_argument(
        "--range",
        nargs=2,
        type=float,
        default=list(DEFAULT_RANGE),
        metavar=("MIN", "MAX"),
        help=f"signed search range, px (default {DEFAULT_RANGE[0]:g} {DEFAULT_RANGE[1]:g})",
    )
    s.add_argument("--repeat", type=int, default=3, help="timed runs after one untimed warm-up (default 3)")
    s.add_argument("--no-trace-memory", action="store_true", help="skip the tracemalloc warm-up run")
    _model_option(s)
    for sp in (d, v, s):
        sp.set_defaults(func=run)
    return p


def _model_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--model-option",
        action="append",
        default=[],
        metavar="MODEL.KEY=VALUE",
        help="keyword argument of one backend, repeatable (e.g. learned.edge_median=0, sgbm.block_size=7)",
    )


def _common(p: argparse.ArgumentParser) -> None:
    _model_option(p)
    p.add_argument("--sample", nargs="+", metavar="NAME", help="only these samples (e.g. Aloe Cloth1)")
    p.add_argument("--data-root", help="folder holding the dataset folders")
    p.add_argument("--json", action="store_true", help="print the full result as JSON instead of tables")


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size must be WIDTHxHEIGHT, got {text!r}") from None
    return w, h


def _fmt(v: Any, key: str) -> str:
    if not isinstance(v, (int, float)) or math.isnan(v):
        return "-"
    return f"{v:.4f}" if key.startswith("ssim") else f"{v:.2f}"


def _table(rows: list[list[str]], n_label: int) -> str:
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = []
    for r in rows:
        cells = [
            c.ljust(w) if i < n_label else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths, strict=True))
        ]
        lines.append("  ".join(cells))
    return "\n".join(lines)


def format_disparity_table(result: dict[str, Any]) -> str:
    """Per dataset: protocol x (dense|valid, all|noc) rows, backends side by side (means)."""
    backends, protocols = result["config"]["backends"], result["config"]["protocols"]
    blocks = []
    for dname, dres in result["datasets"].items():
        n = len(dres["samples"])
        head = ["protocol", "map", "pixels"]
        for b in backends:
            head += [f"{b}:{c}" if i == 0 else c for i, (c, _) in enumerate(_DISP_COLS)] + ["|Δbad2|"]
        rows = [head]
        for proto in protocols:
            for kind in ("dense", "valid"):
                for region in ("all", "noc"):
                    recs = [dres["mean"][b].get(proto, {}) for b in backends]
                    if not any(region in r.get(kind, {}) for r in recs):
                        continue
                    row = [proto, kind, region]
                    for r in recs:
                        m = r.get(kind, {}).get(region, {})
                        delta = r.get("delta_bad2", {}).get(
                            f"{'dense' if kind == 'dense' else 'common'}_{region}"
                        )
                        row += [_fmt(m.get(k), k) for _, k in _DISP_COLS] + [_fmt(delta, "d")]
                    rows.append(row)
        ranges = "; ".join(
            f"{s}: {_range_text(rec[backends[0]]['plain'])}"
            for s, rec in dres["samples"].items()
            if "plain" in rec[backends[0]]
        )
        blocks.append(
            f"{dname} ({n} sample{'s' * (n != 1)}, mean; EPE px, others %)\n"
            + _table(rows, 3)
            + (f"\nplain ranges: {ranges}" if ranges else "")
        )
    blocks.append(_DISP_LEGEND)
    return "\n\n".join(blocks)


def _range_text(rec: dict[str, Any]) -> str:
    return f"{rec['range'][0]:g}..{rec['range'][1]:g}"


def format_views_table(result: dict[str, Any]) -> str:
    """Rows = view positions, sources side by side (means over samples)."""
    sources = result["config"]["sources"]
    head = ["position"]
    for s in sources:
        head += [f"{s}:{c}" if i == 0 else c for i, (c, _) in enumerate(_VIEW_COLS)]
    rows = [head]
    positions = list(result["mean"][sources[0]])
    for p in positions:
        row = [p]
        for s in sources:
            m = result["mean"][s].get(p, {})
            row += [_fmt(m.get(k), k) for _, k in _VIEW_COLS]
        rows.append(row)
    n = len(result["samples"])
    return (
        f"{result['config']['dataset']} ({n} sample{'s' * (n != 1)}, mean; PSNR dB, SSIM on luminance; "
        f"'b' = pixels visible in both sources)\n" + _table(rows, 1)
    )


def to_json(result: dict[str, Any]) -> str:
    """JSON text of a result, NaN/inf written as null."""

    def clean(o: Any) -> Any:
        if isinstance(o, dict):
            return {str(k): clean(v) for k, v in o.items()}
        if isinstance(o, (list, tuple)):
            return [clean(v) for v in o]
        if isinstance(o, float) and not math.isfinite(o):
            return None
        return o

    return json.dumps(clean(result), indent=2)


def backend_options(items: list[str], models: list[str]) -> dict[str, dict[str, Any]]:
    """``MODEL.KEY=VALUE`` items as ``{model: {key: value}}``; ``S2VError`` for a malformed item
    or a model not among ``models``."""
    out: dict[str, dict[str, Any]] = {}
    for item in items:
        model, dot, option = item.partition(".")
        if not dot or model not in models:
            raise S2VError(
                f"--model-option {item!r}: give MODEL.KEY=VALUE, MODEL one of --model ({', '.join(models)})"
            )
        try:
            out.setdefault(model, {}).update(parse_options([option]))
        except ValueError as e:
            raise S2VError(f"--model-option {item!r}: {e}") from None
    return out


def compute(args: argparse.Namespace) -> dict[str, Any]:
    """Run the evaluation an ``eval`` sub-command describes and return its result dict."""
    samples = tuple(args.sample) if getattr(args, "sample", None) else None
    models = [args.model] if isinstance(args.model, str) else list(args.model)
    kwargs = backend_options(getattr(args, "model_option", []), models)
    if args.eval_command == "disparity":
        names = args.datasets or [n for n in DATASETS if dataset_available(n, args.data_root)]
        if not names:
            raise S2VError("no dataset found; pass --data-root or set STEREO2VIEW_DATA")
        return evaluate_disparity(
            names,
            args.model,
            args.protocol,
            root=args.data_root,
            samples=samples,
            wide_range=args.wide_range,
            pad=args.pad,
            backend_kwargs=kwargs,
        )
    if args.eval_command == "views":
        return evaluate_views(
            args.dataset,
            args.model,
            args.position,
            root=args.data_root,
            samples=samples,
            backend_kwargs=kwargs,
        )
    w, h = args.size
    return benchmark_backend(
        args.model,
        w,
        h,
        user_range(*args.range),
        args.repeat,
        trace_memory=not args.no_trace_memory,
        backend_kwargs=kwargs.get(args.model),
    )


def run(args: argparse.Namespace) -> int:
    """Entry point set by :func:`register`: compute, then print a table or JSON. Returns 0."""
    result = compute(args)
    if args.eval_command == "speed" or args.json:
        print(to_json(result))
    elif args.eval_command == "disparity":
        print(format_disparity_table(result))
    else:
        print(format_views_table(result))
    return 0


def parse_args(argv: list[str]) -> argparse.Namespace:
    """Parse ``eval ...`` arguments with a stand-alone parser (for benchmarks and tests)."""
    parser = argparse.ArgumentParser(prog="stereo2view")
    register(parser.add_subparsers(dest="command", required=True))
    return parser.parse_args(argv)

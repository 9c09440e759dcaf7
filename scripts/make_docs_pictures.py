#!/usr/bin/env python3
"""Regenerate every picture of the docs: ``docs/images/*.png`` and ``docs/gallery.md``.

    python scripts/make_docs_pictures.py [--out docs/images] [--shared ../shared] [--models sgbm,semidense]

(``make docs`` runs it.) Pictures of the embedded sample (scikit-image's motorcycle, right view
shifted 30 px so the disparities are signed) are always made; those of the dev data
(``<shared>/data/dev``: Middlebury 2006 Aloe view1/view5 with ground truth ``d = value / 3``, and
the sView robot JPS whose left half is the right eye) are skipped when it is absent. Every
picture goes through :mod:`stereo2view.preview`, so the docs show what ``--preview`` writes.
Rerun it whenever the backends change (e.g. new ``semidense`` weights): nothing is cached.
Each PNG is downscaled until it is at most ``MAX_BYTES``.
"""

from __future__ import annotations

import argparse
import logging
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

from stereo2view import __version__ as S2V_VERSION
from stereo2view import preview as P
from stereo2view.disparity.base import create_backend, list_backends
from stereo2view.io.frames import read_image
from stereo2view.io.layouts import quilt
from stereo2view.io.source import open_stereo_source
from stereo2view.samples import load_truth, make_motorcycle_clip, make_motorcycle_pair
from stereo2view.synthesis.views import SynthesisConfig, synthesize_views
from stereo2view.types import DisparityRange, StereoPair

ROOT = Path(__file__).resolve().parents[1]
MAX_BYTES = 300_000
log = logging.getLogger("make_docs_pictures")


class Gallery:
    """Writes the PNGs and collects the markdown that shows them."""

    def __init__(self, out: Path):
        self.out = out
        self.md: list[str] = []
        self.written: list[Path] = []

    def save(self, name: str, rgb: np.ndarray, caption: str = "") -> None:
        """Write ``rgb`` (uint8) as ``<out>/<name>.png``, downscaled until <= MAX_BYTES."""
        path = self.out / f"{name}.png"
        img = rgb
        while True:
            ok, buf = cv2.imencode(".png", img[:, :, ::-1], [cv2.IMWRITE_PNG_COMPRESSION, 9])
            if not ok:
                raise RuntimeError(f"cannot encode {path}")
            if buf.size <= MAX_BYTES or img.shape[1] < 200:
                break
            img = P.fit_width(rgb, int(img.shape[1] * 0.85))
        path.write_bytes(buf.tobytes())
        self.written.append(path)
        rel = os.path.relpath(path, ROOT / "docs")
        self.md.append(f"![{name}]({rel})" + (f"\n*{caption}*" if caption else "") + "\n")
        log.info("%s: %dx%d, %d KB", path.name, img.shape[1], img.shape[0], buf.size // 1000)

    def text(self, s: str) -> None:
        self.md.append(s + "\n")


def load_pair(left: Path, right: Path, scale: int = 1) -> StereoPair:
    l, dt = read_image(left)
    r, _ = read_image(right)
    if scale > 1:
        size = (l.shape[1] // scale, l.shape[0] // scale)
        l, r = (cv2.resize(x, size, interpolation=cv2.INTER_AREA) for x in (l, r))
    return StereoPair(l, r, dtype=dt)


def pair_sheet(pair: StereoPair, labels=("left view", "right view")) -> np.ndarray:
    return P.contact_sheet([pair.left, pair.right], list(labels), cols=2)


def scene_pictures(
    g: Gallery,
    key: str,
    pair: StereoPair,
    drange: DisparityRange,
    models: list[str],
    positions: list[float],
    gt: np.ndarray | None = None,
    real_views: dict[float, np.ndarray] | None = None,
    view_model: str | None = None,
) -> None:
    """Input pair, GT, per-model disparity / confidence / mask, views (with holes) and a quilt."""
    g.save(f"{key}_input", pair_sheet(pair), f"input pair, {pair.width}x{pair.height} per eye")
    if gt is not None:
        g.save(
            f"{key}_gt_disparity",
            P.disparity_preview(gt, limits=(drange.dmin, drange.dmax), title="ground truth"),
            "ground-truth disparity on the same colour scale (grey: unknown)",
        )
    disps = {}
    for m in models:
        disp = create_backend(m).estimate(pair, drange)
        disps[m] = disp
        version = f" {disp.version}" if disp.version else ""
        tiles = [
            P.disparity_preview(disp, title=f"disparity ({m})"),
            P.confidence_preview(disp, title=f"confidence ({m})"),
            P.mask_overlay(pair.left, disp.valid, f"semi-dense mask ({m})"),
        ]
        g.save(
            f"{key}_{m}",
            P.contact_sheet(tiles, cols=3),
            f"{m}{version}: disparity (colour scale = search range {drange}), confidence, "
            "semi-dense mask (magenta: pixels that failed the checks and were filled)",
        )
    vm = view_model if view_model in disps else models[0]
    views = synthesize_views(pair, disps[vm], positions, SynthesisConfig())

    def title(p: float) -> str:
        return f"p = {p:g}" + (" (extrapolated)" if not 0 <= p <= 1 else "")

    tiles = [P.holes_overlay(v, title=title(v.position)) for v in views]
    g.save(
        f"{key}_views",
        P.contact_sheet(tiles, cols=min(len(tiles), 3)),
        f"views synthesized from {vm} disparities (0 = left, 1 = right, outside [0, 1] extrapolates; "
        "magenta: holes seen by neither view, filled from the background side)",
    )
    if real_views:
        tiles, labels = [], []
        for p, real in real_views.items():
            synth = next(v for v in views if abs(v.position - p) < 1e-6)
            tiles += [P.to_rgb8(real), P.to_rgb8(synth.image)]
            labels += [f"real view at p = {p:g}", f"synthesized ({vm})"]
        g.save(
            f"{key}_real_vs_synth", P.contact_sheet(tiles, labels, cols=2), "real camera views vs synthesized"
        )
    qv = synthesize_views(pair, disps[vm], [i / 4 for i in range(5)], SynthesisConfig())
    q, _ = quilt([v.image for v in qv], 3, 2)
    g.save(
        f"{key}_quilt",
        P.to_rgb8(q),
        "a 5-view Looking Glass quilt (3x2, view 0 bottom-left, last tile unused)",
    )


def cli_preview_sheet(g: Gallery, left: Path, right: Path, tmp: Path) -> None:
    """What ``stereo2view L R --preview`` writes for the user (the contact sheet)."""
    out = tmp / "cli_preview"
    cmd = [sys.executable, "-m", "stereo2view.cli.main", str(left), str(right), "--range", "-40", "40",
           "--views", "3", "--preview", "-o", str(out), "-q"]  # fmt: skip
    subprocess.run(cmd, check=True)
    sheet = next((out / "preview").glob("*.sheet.png"))
    img, _ = read_image(sheet)
    caption = "`stereo2view L.png R.png --range -40 40 --views 3 --preview`: preview/<name>.000000.sheet.png"
    g.save("sample_cli_preview_sheet", P.to_rgb8(img), caption)


def analyze_picture(g: Gallery, video: Path, tmp: Path) -> None:
    """The depth-budget plot of ``stereo2view analyze`` (another engineer's command)."""
    probe = subprocess.run(
        [sys.executable, "-m", "stereo2view.cli.main", "analyze", "--help"], capture_output=True, text=True
    )
    # without the subcommand, "analyze" is taken as an input and the convert help comes back
    if probe.returncode != 0 or not probe.stdout.startswith("usage: stereo2view analyze"):
        # TODO(analyze): `stereo2view analyze INPUT` is not in this checkout yet. When it lands, run it
        # here on `video` with its PNG-plot option (see `stereo2view analyze --help`), then
        # g.save("sample_analyze", <its PNG>, "stereo2view analyze: disparity distribution per shot").
        g.text(
            "> **TODO:** the `stereo2view analyze` plot goes here (the command is not in this checkout "
            "yet; rerun `make docs` once it is)."
        )
        log.warning(
            "stereo2view analyze not available: analyze plot skipped (TODO in %s)", Path(__file__).name
        )
        return
    out = tmp / "analyze"
    run = subprocess.run(
        [sys.executable, "-m", "stereo2view.cli.main", "analyze", str(video), "-o", str(out)],
        capture_output=True,
        text=True,
    )
    pngs = sorted(out.glob("*_analyze.png"))
    if run.returncode != 0 or not pngs:
        g.text(f"> **TODO:** `stereo2view analyze` failed here (exit {run.returncode}); rerun `make docs`.")
        log.warning("stereo2view analyze failed: %s", run.stderr.strip()[-300:])
        return
    img, _ = read_image(pngs[0])
    g.save("sample_analyze", P.to_rgb8(img), f"`stereo2view analyze {video.name}`: {pngs[0].name}")


# benchmarks/synthesis_quality.py --targets view0 view6 [--set extrap_trim=0 hole_blend=2]
# -> docs/results/extrapolation_quality.json
EXTRAP_TABLE = """| view0 (-0.25) / view6 (1.25) PSNR, dB, mean of 7 scenes | GT disparity | sgbm |
|---|---|---|
| before: the background pixel beside the hole copied (trim 0, blend 2) | 34.03 / 34.43 | 34.08 / 35.04 |
| after: 1 px of mixed colour dropped first (trim 1, vertical blend 4) | 34.22 / 34.72 | 34.12 / 35.00 |
| 2 px dropped (trim 2, blend 2) | 33.82 / 34.40 | 34.05 / 34.90 |
| colour from 2 px deeper into the background instead of dropping | 33.63 / 34.15 | 33.79 / 34.56 |
| foreground-side edge pixel dropped instead | 32.74 / 33.93 | 33.79 / 35.00 |
"""


def extrapolation_section(g: Gallery, scene: Path, view: int = 0, crop=(200, 0, 110, 150)) -> None:
    """Before/after crops (``crop`` = y, x, h, w) of the extrapolated ``view`` (0: position
    -0.25, 6: 1.25) with GT disparities, without and with the 1 px trim of the mixed edge colour."""
    from stereo2view.disparity.postprocess import fill_from_background
    from stereo2view.synthesis.views import SynthesisConfig, synthesize_view
    from stereo2view.types import Disparity

    pair = load_pair(scene / "view1.png", scene / "view5.png")
    maps = []
    for name in ("disp1.png", "disp5.png"):
        raw = cv2.imread(str(scene / name), cv2.IMREAD_GRAYSCALE).astype(np.float32) / 3.0
        maps.append(fill_from_background(raw, raw > 0))
    one = np.ones(maps[0].shape, np.float32)
    disp = Disparity(maps[0], maps[1], one, one > 0, one, one > 0, DisparityRange(0, 96), "gt")
    pos = (view - 1) / 4
    real = read_image(scene / f"view{view}.png")[0]
    before = synthesize_view(pair, disp, pos, SynthesisConfig(extrap_trim=0, hole_blend=2)).image
    after = synthesize_view(pair, disp, pos).image
    y0, x0, h, w = crop
    tiles = [np.clip(a[y0 : y0 + h, x0 : x0 + w], 0, 1) for a in (real, before, after)]
    row = np.concatenate([np.pad(t, ((0, 0), (0, 4), (0, 0)), constant_values=1.0) for t in tiles], 1)
    big = cv2.resize((row * 255).astype(np.uint8), None, fx=2, fy=2, interpolation=cv2.INTER_NEAREST)
    g.text("## Extrapolated views: the fill beside a disocclusion\n")
    g.text(
        "Views outside [0, 1] open holes no camera saw; they are filled from the background side. "
        "The background pixel right beside the hole often carries some foreground colour (a mixed "
        "edge pixel), and copying it across the hole draws a light outline; the synthesizer drops "
        "that 1 px before filling (`SynthesisConfig.extrap_trim = 1`, vertical blend 4). Middlebury "
        f"{scene.name}, view{view} (position {pos:g}) from view1 + view5 with ground-truth "
        "disparities, a crop at 2x:\n"
    )
    g.save("extrapolation_before_after", big, f"real view{view} | before (trim 0) | after (trim 1)")
    g.text(EXTRAP_TABLE)


def convergence_picture(g: Gallery, left: Path, right: Path, tmp: Path) -> None:
    """Before/after ``--convergence auto --max-parallax 2%`` on a parallel-camera pair, as
    red-cyan anaglyphs (what ``stereo2view L R --positions 0 1 --pack anaglyph ...`` writes)."""
    from stereo2view.config import build_config
    from stereo2view.pipeline import run

    outs = []
    for name, extra in (("before", {}), ("after", {"convergence": "auto", "max_parallax": "2%"})):
        explicit = {"range": (0, 280), "positions": (0, 1), "pack": "anaglyph", **extra}
        out = tmp / f"conv_{name}.png"
        run(build_config([left, right], explicit, output=out))
        outs.append(read_image(out)[0])
    h, w = outs[0].shape[:2]
    small = [cv2.resize(o, (w // 2, h // 2), interpolation=cv2.INTER_AREA) for o in outs]
    gap = np.ones((h // 2, 8, 3), np.float32)
    pic = np.concatenate([small[0], gap, small[1]], axis=1)
    g.save(
        "motorcycle_convergence",
        (np.clip(pic, 0, 1) * 255 + 0.5).astype(np.uint8),
        "parallel cameras (all d >= 0, everything in front of the screen), red-cyan: left as "
        "shot, right with `--convergence auto --max-parallax 2%` (the motorcycle, the nearest "
        "large object, at the screen plane; the depth budget narrowed to 2 % of the width)",
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "images")
    ap.add_argument("--shared", type=Path, default=ROOT.parent / "shared")
    ap.add_argument("--models", default=",".join(m for m in ("sgbm", "semidense") if m in list_backends()))
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    models = [m for m in args.models.split(",") if m]
    view_model = "semidense" if "semidense" in models else models[0]
    args.out.mkdir(parents=True, exist_ok=True)
    for old in args.out.glob("*.png"):  # regenerated from scratch: no stale pictures
        old.unlink()
    g = Gallery(args.out)
    g.text("# Gallery\n")
    g.text(
        "Generated by `scripts/make_docs_pictures.py` (`make docs`) with stereo2view "
        f"{S2V_VERSION}, backends: {', '.join(models)}; do not edit by hand. Disparity "
        "`d = x_left - x_right` in px at input resolution; larger is nearer whatever the sign. "
        "Disparity pictures use the search range as colour scale: signed ranges a diverging map "
        "(blue = behind the screen / far, white = 0 = screen, red = in front / near, one px scale "
        "for both signs), one-sided ranges viridis (dark = far). Views are synthesized from the "
        f"`{view_model}` disparities. The same pictures come out of `stereo2view ... --preview`."
    )

    with tempfile.TemporaryDirectory() as td:
        tmp = Path(td)
        # -- embedded sample ------------------------------------------------------------------
        l, r, gtp = make_motorcycle_pair(tmp, shift=30, scale=2)
        pair = load_pair(l, r)
        gt = load_truth(gtp).frame(0)
        g.text("## Embedded sample: motorcycle, right view shifted 30 px (signed disparities)\n")
        scene_pictures(g, "sample", pair, DisparityRange(-40, 40), models, [-0.5, 0, 0.5, 1, 1.5],
                       gt=gt, view_model=view_model)  # fmt: skip
        cli_preview_sheet(g, l, r, tmp)
        g.text("## Depth-budget analysis of the sample clip\n")
        analyze_picture(g, make_motorcycle_clip(tmp / "clip")[0], tmp)

        dev = args.shared / "data" / "dev"
        if not dev.is_dir():
            g.text(f"*(dev-data pictures skipped: {dev} not found)*")
            log.warning("%s not found: dev-data pictures skipped", dev)
        else:
            aloe = dev / "middlebury2006_third" / "Aloe"
            if (aloe / "view1.png").is_file():
                g.text("## Middlebury 2006 Aloe (view1 / view5, ground truth d = value / 3)\n")
                pair = load_pair(aloe / "view1.png", aloe / "view5.png")
                raw = cv2.imread(str(aloe / "disp1.png"), cv2.IMREAD_GRAYSCALE).astype(np.float32)
                gt = np.where(raw > 0, raw / 3.0, np.nan).astype(np.float32)
                real = {p: read_image(aloe / f"view{k}.png")[0] for p, k in ((0.5, 3), (1.25, 6))}
                scene_pictures(g, "aloe", pair, DisparityRange(0, 80), models, [-0.25, 0.5, 1.25],
                               gt=gt, real_views=real, view_model=view_model)  # fmt: skip
                midd = dev / "middlebury2006_third" / "Midd1"
                if (midd / "view0.png").is_file():
                    extrapolation_section(g, midd)
            moto = dev / "skimage_motorcycle"
            if (moto / "motorcycle_left.png").is_file():
                g.text("## Convergence and depth budget (Middlebury motorcycle, parallel cameras)\n")
                convergence_picture(g, moto / "motorcycle_left.png", moto / "motorcycle_right.png", tmp)
            jps = dev / "sbs3d" / "demo_robot.jps"
            if jps.is_file():
                g.text(
                    "## sView robot (JPS: right eye on the left half), downscaled 4x, signed disparities\n"
                )
                with open_stereo_source([str(jps)]) as src:
                    full = next(iter(src))
                size = (full.width // 4, full.height // 4)
                small = [cv2.resize(x, size, interpolation=cv2.INTER_AREA) for x in (full.left, full.right)]
                pair = StereoPair(*small)
                scene_pictures(g, "robot", pair, DisparityRange(-16, 8), models, [-0.5, 0.5, 1.5],
                               view_model=view_model)  # fmt: skip

    (ROOT / "docs" / "gallery.md").write_text("\n".join(g.md), encoding="utf-8")
    big = [p for p in g.written if p.stat().st_size > MAX_BYTES]
    print(
        f"{len(g.written)} pictures in {args.out}, docs/gallery.md"
        + (f"; over {MAX_BYTES} B: {big}" if big else "")
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

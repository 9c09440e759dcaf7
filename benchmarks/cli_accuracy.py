"""Disparity accuracy through the CLI and the EXR export, and view3 PSNR, on the dev data.

    python benchmarks/cli_accuracy.py [--model sgbm] [--data ../shared/data/dev]

Middlebury 2006 third-size (view1/view5, GT ``disp1 / 3``, 0 = unknown) and the scikit-image
motorcycle pair (GT ``inf`` = unknown): once as stored (range 0..96) and once with the right
view shifted right so the disparities are signed (range shifted by the same amount); the EXR's
``-disparityL.x`` plus the shift is compared with the GT on all GT pixels. View3 is synthesized
at position 0.5 from view1 + view5 and compared with the real view3. Prints a table and JSON.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

from stereo2view.evaluation.image_metrics import psnr
from stereo2view.evaluation.metrics import disparity_metrics
from stereo2view.io.exr import read_exr
from stereo2view.io.frames import read_image, write_image

EXE = str(Path(sys.executable).with_name("stereo2view"))


def _cli(*args) -> None:
    r = subprocess.run([EXE, *map(str, args), "-q"], capture_output=True, text=True)
    if r.returncode:
        raise SystemExit(r.stderr)


def _shift_right(img: np.ndarray, s: int) -> np.ndarray:
    out = np.empty_like(img)
    out[:, s:] = img[:, : img.shape[1] - s]
    out[:, :s] = img[:, :1]
    return out


def _scene(work: Path, model: str, name: str, lp: Path, rp: Path, gt: np.ndarray, shift: int) -> dict:
    left, _ = read_image(lp)
    right, _ = read_image(rp)
    d = work / f"{name}_s{shift}"
    d.mkdir(parents=True, exist_ok=True)
    if shift:
        right = _shift_right(right, shift)
    write_image(d / "v_L.png", left)
    write_image(d / "v_R.png", right)
    lo, hi = 0 - shift, 96 - shift
    _cli(d / "v_L.png", d / "v_R.png", "--model", model, "--range", lo, hi, "--export", "disparity", "-o", d)
    ch, _ = read_exr(d / "v.000000.exr")
    m = disparity_metrics(-ch["disparityL.x"] + shift, gt)
    return {
        "scene": name,
        "shift": shift,
        "range": f"{lo}..{hi}",
        "epe": round(m["epe"], 3),
        "bad2": round(m["bad2"], 2),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", default="sgbm")
    dev = Path(__file__).resolve().parents[2] / "shared" / "data" / "dev"
    ap.add_argument("--data", type=Path, default=dev)
    a = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="s2v_cli_acc_"))
    rows, psnrs = [], {}
    m2006 = a.data / "middlebury2006_third"
    for sc in sorted(p for p in m2006.iterdir() if p.is_dir()):
        gt = cv2.imread(str(sc / "disp1.png"), cv2.IMREAD_UNCHANGED).astype(np.float32) / 3
        gt[gt == 0] = np.inf
        for s in (0, 40):
            rows.append(_scene(work, a.model, sc.name, sc / "view1.png", sc / "view5.png", gt, s))
        out = work / f"{sc.name}_v3.png"
        _cli(
            sc / "view1.png",
            sc / "view5.png",
            "--model",
            a.model,
            "--range",
            0,
            96,
            "--positions",
            0.5,
            "-o",
            out,
        )
        psnrs[sc.name] = round(psnr(read_image(out)[0], read_image(sc / "view3.png")[0]), 2)
    moto = a.data / "skimage_motorcycle"
    z = np.load(moto / "motorcycle_disp.npz")
    gt = z[z.files[0]].astype(np.float32)
    for s in (0, 30):
        rows.append(
            _scene(
                work,
                a.model,
                "motorcycle",
                moto / "motorcycle_left.png",
                moto / "motorcycle_right.png",
                gt,
                s,
            )
        )
    summary = {}
    for label, shifted in (("m2006_unshifted", False), ("m2006_shifted", True)):
        sel = [r for r in rows if r["scene"] != "motorcycle" and bool(r["shift"]) == shifted]
        summary[label] = {
            "epe": round(float(np.mean([r["epe"] for r in sel])), 3),
            "bad2": round(float(np.mean([r["bad2"] for r in sel])), 2),
        }
    summary["view3_psnr_mean"] = round(float(np.mean(list(psnrs.values()))), 2)
    for r in rows:
        print(
            f"{r['scene']:11s} shift {r['shift']:3d} range {r['range']:>8s}  EPE {r['epe']:6.3f}  "
            f"bad-2 {r['bad2']:6.2f} %"
        )
    print(json.dumps({"model": a.model, "rows": rows, "view3_psnr": psnrs, "summary": summary}, indent=2))


if __name__ == "__main__":
    main()

"""Plot a training run's loss terms and synthetic validation metrics (for the model card).

python scripts/training_curves.py runs/semidense docs/images/semidense_training.png
python scripts/training_curves.py runs/full docs/images/training/learned_v1.png     # the full model

A run folder of the full model (``stereo2view train full``) is recognised by its loss columns; a
step logged twice (a run resumed from an earlier checkpoint) keeps its last row.
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def _read(path: Path) -> dict[str, np.ndarray]:
    with path.open() as fh:
        rows = list(csv.DictReader(fh))
    last = {r["step"]: r for r in rows}  # a resumed run repeats steps: keep the last row of each
    rows = sorted(last.values(), key=lambda r: float(r["step"]))
    out = {}
    for k in rows[0]:
        try:
            out[k] = np.array([float(r[k]) for r in rows])
        except ValueError:
            continue
    return out


def _smooth(y: np.ndarray, n: int = 50) -> np.ndarray:
    if len(y) < n:
        return y
    k = np.ones(n) / n
    return np.convolve(y, k, mode="valid")


def full_model(run: Path, out: Path) -> None:
    """Curves of ``stereo2view train full``: both losses, synthetic validation, dev transfer."""
    import json

    log = _read(run / "log.csv")
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    steps = log["step"]
    for key, label in (
        ("stage1", "stage 1 (l_dvr + l_ur + l_trr)"),
        ("completion", "completion (smooth L1, px)"),
    ):
        y = _smooth(log[key], 100)
        axes[0].plot(steps[len(steps) - len(y) :], y, label=label)
    axes[0].set_yscale("log")
    axes[0].set_xlabel("step")
    axes[0].set_title("training losses (100-step mean)")
    axes[0].legend()
    val_path = run / "val.csv"
    if val_path.exists():
        val = _read(val_path)
        axes[1].plot(val["step"], 100 * val["bad2"], "o-", label="completed map")
        axes[1].plot(val["step"], 100 * val["bad2_fill"], "s-", label="stage 1, background-filled")
        axes[1].plot(val["step"], 100 * val["density"], "^-", label="semi-dense density")
        axes[1].legend()
    axes[1].set_title("synthetic validation: bad-2 all px (%)")
    axes[1].set_xlabel("step")
    dev = run / "dev_transfer.jsonl"
    if dev.exists():
        lines = [json.loads(x) for x in dev.read_text().splitlines() if x.strip()]
        keys = sorted({k for x in lines for k in x["results"] if "/learned/plain" in k})

        def variant_of(x: dict) -> str:
            up = x.get("upsampling", "convex")
            prop, fill = any(x.get("propagation") or ()), bool(x.get("occlusion_fill"))
            if not (prop or fill):
                return up
            # the shipped chain: the network's maps after propagation and the occlusion fill
            return "post" if prop and fill and up == "convex" else "other"

        suffix = {"convex": "", "fill": ", stage 1 filled", "post": ", + propagation and occlusion fill"}
        for variant, style in (("convex", "o-"), ("fill", "s--"), ("post", "^:")):
            for k in keys:
                pts = [
                    (x["step"], x["results"][k]["bad2"])
                    for x in lines
                    if k in x["results"] and variant_of(x) == variant and x.get("refine") is not False
                ]
                if pts:
                    axes[2].plot(*zip(*pts, strict=True), style, label=k.split("/")[0] + suffix[variant])
        axes[2].legend(fontsize=7)
    axes[2].set_title("dev transfer check: dense bad-2 all px (%)")
    axes[2].set_xlabel("step")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    print(f"wrote {out}")


def main(run: Path, out: Path) -> None:
    log = _read(run / "log.csv")
    if "completion" in log:
        full_model(run, out)
        return
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    steps = log["step"]
    for key, label in (("dvr_l", "l_dvr"), ("ur_l", "l_ur"), ("trr_l", "l_trr"), ("total", "total")):
        y = _smooth(log[key])
        axes[0].plot(steps[len(steps) - len(y) :], y, label=label)
    axes[0].set_xlabel("step")
    axes[0].set_ylabel("loss (left view, 50-step mean)")
    axes[0].legend()
    axes[0].set_title("training losses")
    axes[1].plot(steps, log["lr"])
    axes[1].set_yscale("log")
    axes[1].set_title("learning rate")
    axes[1].set_xlabel("step")
    val_path = run / "val.csv"
    if val_path.exists():
        val = _read(val_path)
        axes[2].plot(val["step"], 100 * val["bad2_kept"], "o-", label="bad-2 on kept px (%)")
        axes[2].plot(val["step"], 100 * val["density"], "s-", label="density (%)")
        axes[2].plot(val["step"], 100 * val["bad2_all"], "^-", label="bad-2 all px (%)")
        axes[2].legend()
    axes[2].set_title("synthetic validation (tau=0.3, LR check)")
    axes[2].set_xlabel("step")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    print(f"wrote {out}")


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(sys.argv[2]))

"""Plot a training run's loss terms and synthetic validation metrics (for the model card).

python scripts/training_curves.py runs/semidense docs/images/semidense_training.png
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


def main(run: Path, out: Path) -> None:
    log = _read(run / "log.csv")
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

"""``stereo2view train``: train the learned stages on procedural scenes, export shipped weights."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "train", help="train the learned disparity model on procedural scenes",
        description="Train the semi-dense stage on procedural stereo scenes generated on the fly "
                    "(resumes from <out>/last.pt), or export a checkpoint as shipped weights.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    sub = p.add_subparsers(dest="train_what", required=True)
    s = sub.add_parser("semidense", help="train stage 1 (features + correlation + reliability)",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    s.add_argument("--out", type=Path, default=Path("runs/semidense"), help="checkpoint/log folder")
    s.add_argument("--steps", type=int, default=20000)
    s.add_argument("--max-hours", type=float, default=None,
                   help="wall-time budget; the learning-rate schedule follows whichever ends first")
    s.add_argument("--batch-size", type=int, default=8)
    s.add_argument("--crop", type=int, nargs=2, default=(192, 384), metavar=("H", "W"))
    s.add_argument("--lr", type=float, default=5e-4)
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--features", default="s2d_unet_v1")
    s.add_argument("--threads", type=int, default=2)
    s.add_argument("--workers", type=int, default=1, help="data-generation processes")
    s.add_argument("--device", default="cpu", help="cpu or cuda")
    s.add_argument("--no-bf16", action="store_true", help="train the feature net in float32")
    s.set_defaults(func=run_semidense)
    e = sub.add_parser("export", help="write a checkpoint as shipped weights (safetensors + json)")
    e.add_argument("checkpoint", type=Path)
    e.add_argument("--name", default="semidense_v1")
    e.add_argument("--dest", type=Path, default=None, help="folder (default: the package's weights/)")
    e.set_defaults(func=run_export)


def run_semidense(args) -> int:
    from stereo2view.training.trainer import TrainConfig, train_semidense

    cfg = TrainConfig(out=args.out, steps=args.steps, batch_size=args.batch_size, height=args.crop[0],
                      width=args.crop[1], lr=args.lr, seed=args.seed, features=args.features,
                      threads=args.threads, workers=args.workers, device=args.device,
                      max_hours=args.max_hours, bf16=not args.no_bf16)
    logging.getLogger("stereo2view").setLevel(logging.INFO)
    train_semidense(cfg, progress=_progress(args))
    return 0


def _progress(args):
    from tqdm import tqdm

    bar = tqdm(total=args.steps, unit="step", disable=getattr(args, "quiet", False))

    def cb(step: int, total: int, row: dict) -> None:
        bar.n = step
        bar.set_postfix(loss=row["total"], refresh=False)
        bar.refresh()

    return cb


def run_export(args) -> int:
    from stereo2view.disparity.weights import export_checkpoint

    path = export_checkpoint(args.checkpoint, args.name, args.dest)
    print(f"wrote {path}")
    return 0

"""``stereo2view train``: train the learned stages on procedural scenes, export shipped weights."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "train",
        help="train the learned disparity model on procedural scenes",
        description="Train the semi-dense stage on procedural stereo scenes generated on the fly "
        "(resumes from <out>/last.pt), or export a checkpoint as shipped weights.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    sub = p.add_subparsers(dest="train_what", required=True)
    s = sub.add_parser(
        "semidense",
        help="train stage 1 (features + correlation + reliability)",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    s.add_argument("--out", type=Path, default=Path("runs/semidense"), help="checkpoint/log folder")
    s.add_argument("--steps", type=int, default=20000)
    s.add_argument(
        "--max-hours",
        type=float,
        default=None,
        help="wall-time budget; the learning-rate schedule follows whichever ends first",
    )
    s.add_argument("--batch-size", type=int, default=8)
    s.add_argument("--crop", type=int, nargs=2, default=(192, 384), metavar=("H", "W"))
    s.add_argument("--lr", type=float, default=5e-4)
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--features", default="s2d_unet_v1")
    s.add_argument("--threads", type=int, default=2)
    s.add_argument("--workers", type=int, default=1, help="data-generation processes")
    s.add_argument("--device", default="cpu", help="cpu or cuda")
    _bf16_flag(s)
    s.set_defaults(func=run_semidense)
    f = sub.add_parser(
        "full",
        help="train the whole model (stage 1 + completion/refinement)",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
        description="Train stage 1 and the completion/refinement networks together on "
        "procedural scenes; resumes from <out>/last.pt, or from --init when "
        "<out> has no checkpoint yet (e.g. the committed training state).",
    )
    f.add_argument("--out", type=Path, default=Path("runs/full"), help="checkpoint/log folder")
    f.add_argument("--init", type=Path, default=None, help="checkpoint to resume from when <out> has none")
    f.add_argument("--steps", type=int, default=200_000, help="total steps (over all resumed runs)")
    f.add_argument("--max-hours", type=float, default=None, help="wall-time budget of this run")
    f.add_argument("--batch-size", type=int, default=8)
    f.add_argument("--crop", type=int, nargs=2, default=(192, 384), metavar=("H", "W"))
    f.add_argument("--stage1-lr", type=float, default=5e-4, help="0 freezes stage 1")
    f.add_argument("--completion-lr", type=float, default=1e-3)
    f.add_argument(
        "--lr-half-every", type=int, default=0, help="halve both rates every N steps (0: constant)"
    )
    f.add_argument(
        "--textures",
        choices=("permissive", "all"),
        default="permissive",
        help="'all' includes research-use-only photos: comparison runs only, never shipped",
    )
    f.add_argument(
        "--refine",
        type=int,
        default=0,
        metavar="C",
        help="add the local-cost refinement with C channels to a net that lacks it (0: as saved)",
    )
    f.add_argument(
        "--ema", type=float, default=0.999, help="per-step decay of the exported weight average (0: none)"
    )
    f.add_argument(
        "--consistency",
        type=float,
        default=0.0,
        metavar="W",
        help="weight of the noise-consistency term: each scene twice under independent noise, "
        "their maps pulled together (half as many scenes a step; 0: off)",
    )
    f.add_argument(
        "--consistency-noise", type=float, default=0.01, metavar="STD", help="std of that noise, 0..1 scale"
    )
    f.add_argument("--seed", type=int, default=1)
    f.add_argument("--threads", type=int, default=2)
    f.add_argument("--workers", type=int, default=1, help="data-generation processes")
    f.add_argument("--device", default="cpu", help="cpu or cuda")
    _bf16_flag(f)
    f.set_defaults(func=run_full)
    e = sub.add_parser("export", help="write a checkpoint as shipped weights (safetensors + json)")
    e.add_argument("checkpoint", type=Path)
    e.add_argument("--name", default="semidense_v1")
    e.add_argument("--dest", type=Path, default=None, help="folder (default: the package's weights/)")
    e.set_defaults(func=run_export)


def _bf16_flag(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--bf16",
        choices=("auto", "on", "off"),
        default="auto",
        help="bfloat16 autocast: 'auto' where the hardware computes it (AVX512-BF16/AMX, a bf16 "
        "GPU), else float32 (emulated bf16 is slower)",
    )


def run_semidense(args) -> int:
    from stereo2view.training.trainer import TrainConfig, train_semidense

    cfg = TrainConfig(
        out=args.out,
        steps=args.steps,
        batch_size=args.batch_size,
        height=args.crop[0],
        width=args.crop[1],
        lr=args.lr,
        seed=args.seed,
        features=args.features,
        threads=args.threads,
        workers=args.workers,
        device=args.device,
        max_hours=args.max_hours,
        bf16=args.bf16,
    )
    logging.getLogger("stereo2view").setLevel(logging.INFO)
    train_semidense(cfg, progress=_progress(args))
    return 0


def run_full(args) -> int:
    import shutil

    from stereo2view.training.full_trainer import FullTrainConfig, train_full

    args.out.mkdir(parents=True, exist_ok=True)
    if args.init is not None and not (args.out / "last.pt").exists():
        if not args.init.exists():
            raise SystemExit(f"stereo2view: error: --init {args.init} does not exist")
        shutil.copy(args.init, args.out / "last.pt")
    cfg = FullTrainConfig(
        out=args.out,
        steps=args.steps,
        batch_size=args.batch_size,
        height=args.crop[0],
        width=args.crop[1],
        stage1_lr=args.stage1_lr,
        completion_lr=args.completion_lr,
        lr_half_every=args.lr_half_every,
        refine=args.refine,
        ema=args.ema,
        consistency=args.consistency,
        consistency_noise=args.consistency_noise,
        textures=args.textures,
        seed=args.seed,
        threads=args.threads,
        workers=args.workers,
        device=args.device,
        max_hours=args.max_hours,
        bf16=args.bf16,
    )
    logging.getLogger("stereo2view").setLevel(logging.INFO)
    train_full(cfg, progress=_progress(args))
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

"""CPU (or GPU) training of the semi-dense stage on procedural scenes, resumable.

``train_semidense(cfg)`` writes ``<out>/last.pt`` (model + optimiser + step) every
``cfg.checkpoint_every`` steps, ``<out>/log.csv`` with the loss terms and ``<out>/val.csv`` with
bad-2/density of the semi-dense map on a fixed synthetic validation set (never on dev data).
"""

from __future__ import annotations

import csv
import logging
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from ..disparity.model.precision import resolve_bf16
from ..disparity.model.semidense import SemiDenseNet, candidate_range, lr_consistent, upsample_to_input
from .data import Batch, SceneStream, make_batch, scene_loader
from .losses import stage1_loss, to_feature_scale
from .scenes import SceneConfig
from .textures import TexturePool

log = logging.getLogger(__name__)


@dataclass
class TrainConfig:
    out: Path = Path("runs/semidense")
    steps: int = 20000
    batch_size: int = 8
    height: int = 192
    width: int = 384
    lr: float = 5e-4
    seed: int = 0
    features: str = "s2d_unet_v1"
    feature_kwargs: dict = field(default_factory=dict)
    ur_threshold: float = 0.5
    checkpoint_every: int = 100
    val_every: int = 500
    val_scenes: int = 24
    range_limit: float = 192.0
    threads: int = 2
    device: str = "cpu"
    workers: int = 1
    max_hours: float | None = None  # stop (with a checkpoint) after this much wall time
    bf16: bool | str = "auto"  # bf16 autocast of the feature net: True, False or "auto" (native only)


def autocast_bf16(choice: bool | str, device: str) -> bool:
    """Whether a run's autocast is bf16 (:func:`resolve_bf16` of the config's ``bf16``), logged."""
    bf16 = resolve_bf16(choice, torch.device(device))
    log.info("autocast: %s", "bf16" if bf16 else "float32")
    return bf16


def progress_fraction(step: int, wall_s: float, cfg: TrainConfig) -> float:
    """Training progress in [0, 1]: by steps, or by wall time when a time budget is set."""
    frac = step / cfg.steps
    if cfg.max_hours:
        frac = max(frac, wall_s / (cfg.max_hours * 3600))
    return min(frac, 1.0)


def lr_at(frac: float, cfg: TrainConfig) -> float:
    """The paper's schedule shape: constant for the first third, then halved every sixth."""
    if frac < 1 / 3:
        return cfg.lr
    return cfg.lr * 0.5 ** (1 + int((frac - 1 / 3) // (1 / 6)))


def _to(batch: Batch, device: str) -> Batch:
    keys = ("left", "right", "disp_left", "disp_right", "occ_left", "occ_right")
    return Batch(**{k: getattr(batch, k).to(device) for k in keys}, drange=batch.drange)


def batch_loss(net: SemiDenseNet, batch: Batch, ur_threshold: float) -> dict[str, torch.Tensor]:
    kmin, kmax = candidate_range(*batch.drange)
    reg_l, reg_r = net(batch.left, batch.right, kmin, kmax)
    out = {}
    for name, reg, d, o in (
        ("l", reg_l, batch.disp_left, batch.occ_left),
        ("r", reg_r, batch.disp_right, batch.occ_right),
    ):
        dq, oq = to_feature_scale(d, o)
        for k, v in stage1_loss(reg, dq, oq, kmin, ur_threshold).items():
            out[f"{k}_{name}"] = v
    out["total"] = 0.5 * (out["total_l"] + out["total_r"])
    return out


@torch.no_grad()
def validate(
    net: SemiDenseNet, batches: list[Batch], tau: float = 0.3, lr_tol: float = 1.0, bf16: bool = True
) -> dict:
    """bad-2 on kept pixels and density (of non-occluded GT pixels) of the semi-dense map
    (``bf16``: the features in bfloat16, as the run trains them)."""
    net.eval()
    bad = kept = total = 0
    bad_dense = 0
    for b in batches:
        kmin, kmax = candidate_range(*b.drange)
        reg_l, reg_r = net.infer(b.left, b.right, kmin, kmax, bf16=bf16)
        h, w = b.left.shape[-2:]
        dl, rl = upsample_to_input(reg_l, h, w)
        dr, _ = upsample_to_input(reg_r, h, w)
        keep = (rl > tau) & lr_consistent(dl, dr, -1, lr_tol)
        vis = ~b.occ_left
        err = (dl - b.disp_left).abs()
        kept += int((keep & vis).sum())
        bad += int(((err > 2) & keep & vis).sum())
        total += int(vis.sum())
        bad_dense += int(((err > 2) & vis).sum())
    net.train()
    return {
        "bad2_kept": bad / max(kept, 1),
        "density": kept / max(total, 1),
        "bad2_all": bad_dense / max(total, 1),
    }


_HEADERS: dict[Path, list[str]] = {}  # CSV log -> its header, read once per process


def _write_row(path: Path, row: dict) -> None:
    """Append ``row`` to the CSV log ``path``. A key the header lacks (a loss term a resumed run
    adds) extends the header once, earlier rows leaving that column empty; a key the row lacks
    is left empty."""
    new = not path.exists()
    if new:
        _HEADERS[path] = list(row)
    elif path not in _HEADERS:
        with path.open(newline="") as fh:
            _HEADERS[path] = next(csv.reader(fh), [])
    header = _HEADERS[path]
    extra = [k for k in row if k not in header]
    if extra:  # rewrite the log once with the longer header
        with path.open(newline="") as fh:
            rows = list(csv.DictReader(fh))
        header = _HEADERS[path] = header + extra
        tmp = path.with_suffix(".tmp")
        with tmp.open("w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=header, restval="")
            w.writeheader()
            w.writerows(rows)
        tmp.replace(path)
    with path.open("a", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=header, restval="")
        if new:
            w.writeheader()
        w.writerow(row)


def train_semidense(cfg: TrainConfig, progress=None) -> Path:
    """Train (or resume) and return the path of the last checkpoint."""
    torch.set_num_threads(cfg.threads)
    cfg.out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(cfg.seed)
    net = SemiDenseNet(cfg.features, cfg.feature_kwargs).to(cfg.device)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr, betas=(0.9, 0.999))
    ckpt_path = cfg.out / "last.pt"
    step, wall = 0, 0.0
    if ckpt_path.exists():
        ck = torch.load(ckpt_path, map_location=cfg.device, weights_only=False)
        net.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optim"])
        step, wall = ck["step"], ck.get("wall", 0.0)
        log.info("resumed from %s at step %d", ckpt_path, step)
    scene_cfg = SceneConfig(height=cfg.height, width=cfg.width)
    val_rng_pool = TexturePool()
    val_batches = [
        _to(
            make_batch(
                np.random.default_rng([cfg.seed + 10_000, i]),
                val_rng_pool,
                4,
                scene_cfg,
                range_limit=cfg.range_limit,
            ),
            cfg.device,
        )
        for i in range(max(1, cfg.val_scenes // 4))
    ]
    del val_rng_pool
    stream = SceneStream(cfg.seed, step, cfg.batch_size, scene_cfg, range_limit=cfg.range_limit)
    loader = scene_loader(stream, cfg.workers)

    def save() -> None:
        tmp = ckpt_path.with_suffix(".tmp")
        torch.save(
            {
                "model": net.state_dict(),
                "optim": opt.state_dict(),
                "step": step,
                "wall": wall,
                "config": net.config,
                "train_config": {k: str(v) for k, v in asdict(cfg).items()},
            },
            tmp,
        )
        tmp.replace(ckpt_path)

    net.train()
    t_last = time.time()
    bf16 = autocast_bf16(cfg.bf16, cfg.device)
    it = iter(loader)
    try:
        while step < cfg.steps:
            if cfg.max_hours is not None and wall > cfg.max_hours * 3600:
                log.info("time budget reached at step %d", step)
                break
            batch = _to(next(it), cfg.device)
            lr = lr_at(progress_fraction(step, wall, cfg), cfg)
            for g in opt.param_groups:
                g["lr"] = lr
            with torch.autocast(cfg.device, dtype=torch.bfloat16, enabled=bf16):
                losses = batch_loss(net, batch, cfg.ur_threshold)
            opt.zero_grad(set_to_none=True)
            losses["total"].backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), 5.0)
            opt.step()
            step += 1
            now = time.time()
            wall += now - t_last
            t_last = now
            row = {
                "step": step,
                "wall_s": round(wall, 1),
                "lr": lr,
                "range": f"{batch.drange[0]}..{batch.drange[1]}",
                "scale": round(float(net.log_scale.detach().exp()), 3),
            }
            row.update({k: round(float(v.detach()), 5) for k, v in losses.items()})
            if not all(math.isfinite(float(v.detach())) for v in losses.values()):
                raise FloatingPointError(f"non-finite loss at step {step}: {row}")
            _write_row(cfg.out / "log.csv", row)
            if progress is not None:
                progress(step, cfg.steps, row)
            if step % cfg.checkpoint_every == 0 or step == cfg.steps:
                save()
            if step % cfg.val_every == 0 or step == cfg.steps:
                v = validate(net, val_batches, bf16=bf16)
                _write_row(
                    cfg.out / "val.csv",
                    {"step": step, "wall_s": round(wall, 1), **{k: round(x, 5) for k, x in v.items()}},
                )
                log.info("step %d val %s", step, v)
    finally:
        save()
        del it  # shut the data worker down before the interpreter exits
    return ckpt_path

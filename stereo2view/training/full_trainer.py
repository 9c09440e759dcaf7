"""Training of the whole learned model (stage 1 + completion/refinement) on procedural scenes.

One run trains both stages at once with the paper's losses: stage 1 on ``l_dvr + l_ur + l_trr``
(both views) and the completion on a multi-scale smooth-L1 against the dense ground truth (both
views; the right one mirrored). The completion's inputs are detached, so it sees stage 1 as a
frozen module at every step (the paper's "stage 1 frozen"); ``stage1_lr = 0`` freezes stage 1
outright for a completion-only phase.

Resumable and accumulating: ``<out>/last.pt`` holds the model, the optimiser, the step, the wall
time, the torch RNG state and the data-stream position (batch ``i`` depends only on ``(seed, i)``),
so a resumed run continues the same stream. ``<out>/log.csv`` has the loss terms per step and
``<out>/val.csv`` dense bad-2 on a fixed synthetic validation set (never on dev data).

An exponential moving average of the weights (``ema``, decay per step; buffers copied) is kept
beside them and saved as ``"ema"``: with constant learning rates the raw weights wander between
checkpoints, the average does not. Validation, export and checkpoint evaluation use it.
"""

from __future__ import annotations

import copy
import logging
import math
import signal
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from ..disparity.model.full import FullNet
from ..disparity.model.semidense import candidate_range
from .data import Batch, SceneStream, make_batch, scene_loader
from .losses import stage1_loss, to_feature_scale
from .scenes import SceneConfig
from .textures import TexturePool, find_texture_root, permissive_texture_files
from .trainer import _to, _write_row, autocast_bf16

log = logging.getLogger(__name__)

SCALE_WEIGHTS = (0.2, 0.3, 0.5, 0.7, 1.0, 1.0)  # 1/32, 1/16, 1/8, 1/4, 1/2, full


@dataclass
class FullTrainConfig:
    out: Path = Path("runs/full")
    steps: int = 200_000
    batch_size: int = 8
    height: int = 192
    width: int = 384
    stage1_lr: float = 5e-4
    completion_lr: float = 1e-3
    seed: int = 1
    threads: int = 2
    workers: int = 1
    device: str = "cpu"
    max_hours: float | None = None  # stop (with a checkpoint) after this much wall time in this run
    checkpoint_every: int = 100
    val_every: int = 500
    val_scenes: int = 32
    textures: str = "permissive"  # "permissive" (shipped weights) or "all" (comparison runs only)
    ranges: str = "movie"
    bf16: bool | str = "auto"  # bf16 autocast: True, False or "auto" (where the hardware has it)
    min_layers: int = 1
    max_layers: int = 8
    photo_prob: float = 0.85  # real footage is photo-textured: procedural patterns are the minority
    plain_bg_prob: float = 0.1
    lr_half_every: int = 0  # steps; 0 = constant learning rates
    refine: int = 0  # channels of the local-cost refinement; > 0 adds it to a net that lacks it
    ema: float = 0.999  # decay of the weight average (0: none)
    # Noise consistency (0: off): each step trains on batch_size // 2 scenes, each twice with
    # independent Gaussian noise of std ``consistency_noise`` added to both views, and adds
    # ``consistency`` x the smooth-L1 (px) between the two copies' full-resolution maps (both views).
    # Sensor grain then moves the maps less from frame to frame (flicker).
    consistency: float = 0.0
    consistency_noise: float = 0.01


def texture_files(kind: str) -> list[Path] | None:
    """The image files a run trains on: the permissive pool, or ``None`` for every texture."""
    if kind == "all":
        return None
    if kind != "permissive":
        raise ValueError(f"textures must be 'permissive' or 'all', got {kind!r}")
    root = find_texture_root()
    if root is None:
        raise FileNotFoundError("no texture folder found (set STEREO2VIEW_TEXTURES or place ../shared)")
    return permissive_texture_files(root.parent)


def completion_loss(outs: list[torch.Tensor], full: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    """Weighted smooth-L1 (px) of every output, bilinearly brought to ``gt``'s ``(B, H, W)`` grid."""
    h, w = gt.shape[-2:]
    total = gt.new_zeros(())
    for wt, o in zip(SCALE_WEIGHTS, [*outs, full], strict=True):
        if o.shape[-2:] != (h, w):
            o = F.interpolate(o.unsqueeze(1), size=(h, w), mode="bilinear", align_corners=False)[:, 0]
        total = total + wt * F.smooth_l1_loss(o.float(), gt)
    return total


def noisy_copies(batch: Batch, std: float) -> Batch:
    """``batch`` twice along the batch axis, each copy with its own Gaussian noise of ``std`` on
    both views (clipped to [0, 1]; torch's global RNG: resumable); the ground truth repeated."""

    def twice(x: torch.Tensor) -> torch.Tensor:
        return torch.cat([x, x], 0)

    def noisy(x: torch.Tensor) -> torch.Tensor:
        x2 = twice(x)
        return (x2 + std * torch.randn_like(x2)).clamp_(0.0, 1.0)

    return Batch(
        left=noisy(batch.left),
        right=noisy(batch.right),
        disp_left=twice(batch.disp_left),
        disp_right=twice(batch.disp_right),
        occ_left=twice(batch.occ_left),
        occ_right=twice(batch.occ_right),
        drange=batch.drange,
    )


def consistency_loss(full: torch.Tensor) -> torch.Tensor:
    """Smooth-L1 (px) between the two halves of a ``(2B, H, W)`` batch of maps from
    :func:`noisy_copies` (the same scenes under different noise); gradients reach both."""
    a, b = full.float().chunk(2, 0)
    return F.smooth_l1_loss(a, b)


def batch_losses(net: FullNet, batch: Batch, consistency: float = 0.0) -> dict[str, torch.Tensor]:
    """The training losses of ``batch``; ``consistency > 0``: ``batch`` comes from
    :func:`noisy_copies` and the noise-consistency term is added with that weight."""
    kmin, kmax = candidate_range(*batch.drange)
    out = net(batch.left, batch.right, kmin, kmax)
    losses: dict[str, torch.Tensor] = {}
    s1 = []
    for _view, reg, d, o in (
        ("l", out.reg_left, batch.disp_left, batch.occ_left),
        ("r", out.reg_right, batch.disp_right, batch.occ_right),
    ):
        dq, oq = to_feature_scale(d, o)
        terms = stage1_loss(reg, dq, oq, kmin, 0.5)
        s1.append(terms["total"])
    losses["stage1"] = 0.5 * (s1[0] + s1[1])
    comp_l = completion_loss(out.left.scales, out.left.full, batch.disp_left)
    comp_r = completion_loss(out.right_mirrored.scales, out.right_mirrored.full, batch.disp_right.flip(-1))
    losses["completion"] = 0.5 * (comp_l + comp_r)
    losses["density"] = out.mask_left.float().mean().detach()
    losses["total"] = losses["stage1"] + losses["completion"]
    if consistency > 0:
        losses["consistency"] = 0.5 * (
            consistency_loss(out.left.full) + consistency_loss(out.right_mirrored.full)
        )
        losses["total"] = losses["total"] + consistency * losses["consistency"]
    return losses


@torch.no_grad()
def validate(net: FullNet, batches: list[Batch], bf16: bool = True) -> dict[str, float]:
    """Dense bad-2 / EPE (all pixels) of the completed left map and of the background-filled
    stage-1 map it starts from, plus the semi-dense density (``bf16``: autocast, as the run
    trains)."""
    from ..disparity.model.completion import fill_background_torch

    was_training = net.training
    net.eval()
    acc = {"bad2": 0.0, "epe": 0.0, "bad2_fill": 0.0, "epe_fill": 0.0, "bad2_keep": 0.0, "density": 0.0}
    n = 0
    for b in batches:
        kmin, kmax = candidate_range(*b.drange)
        with torch.autocast(b.left.device.type, dtype=torch.bfloat16, enabled=bf16):
            out = net(b.left, b.right, kmin, kmax)
        d = out.left.full.float()
        gt = b.disp_left
        fill = fill_background_torch(out.reg_left.disp.float(), out.mask_left) * 4
        fill = F.interpolate(fill.unsqueeze(1), scale_factor=4, mode="bilinear", align_corners=False)[:, 0]
        acc["bad2"] += float(((d - gt).abs() > 2).float().mean())
        acc["epe"] += float((d - gt).abs().mean())
        acc["bad2_fill"] += float(((fill - gt).abs() > 2).float().mean())
        acc["epe_fill"] += float((fill - gt).abs().mean())
        keep = F.interpolate(out.mask_left[:, None].float(), scale_factor=4, mode="nearest")[:, 0] > 0.5
        acc["bad2_keep"] += float(((torch.where(keep, fill, d) - gt).abs() > 2).float().mean())
        acc["density"] += float(out.mask_left.float().mean())
        n += 1
    net.train(was_training)
    return {k: v / max(n, 1) for k, v in acc.items()}


@torch.no_grad()
def update_ema(avg: torch.nn.Module, net: torch.nn.Module, decay: float) -> None:
    """``avg <- decay * avg + (1 - decay) * net`` for parameters; buffers (batch-norm statistics)
    are copied."""
    for a, p in zip(avg.parameters(), net.parameters(), strict=True):
        a.lerp_(p.detach(), 1 - decay)
    for buf, src in zip(avg.buffers(), net.buffers(), strict=True):
        buf.copy_(src)


def _lr_scale(step: int, cfg: FullTrainConfig) -> float:
    return 0.5 ** (step // cfg.lr_half_every) if cfg.lr_half_every else 1.0


def train_full(cfg: FullTrainConfig, progress=None) -> Path:
    """Train (or resume from ``<out>/last.pt``) and return the checkpoint path."""
    if cfg.consistency < 0 or cfg.consistency_noise < 0:
        raise ValueError("consistency and consistency_noise must be >= 0")
    if cfg.consistency and cfg.batch_size < 2:
        raise ValueError("the noise consistency needs a batch of at least 2 (two copies of each scene)")
    torch.set_num_threads(cfg.threads)
    cfg.out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(cfg.seed)
    ckpt_path = cfg.out / "last.pt"
    ck = torch.load(ckpt_path, map_location=cfg.device, weights_only=False) if ckpt_path.exists() else None
    config = dict(ck["config"]) if ck is not None and "config" in ck else {}
    comp = dict(config.get("completion", {}))
    if cfg.refine and not comp.get("refine"):
        comp["refine"] = cfg.refine
    config["completion"] = comp
    net = FullNet(**config).to(cfg.device)
    refine_params = net.completion.refine_parameters()
    refine_ids = {id(p) for p in refine_params}
    groups = [
        {"params": list(net.stage1.parameters()), "lr": cfg.stage1_lr, "name": "stage1"},
        {
            "params": [p for p in net.completion.parameters() if id(p) not in refine_ids],
            "lr": cfg.completion_lr,
            "name": "completion",
        },
    ]
    refine_groups = (
        [{"params": refine_params, "lr": cfg.completion_lr, "name": "refine"}] if refine_params else []
    )
    # The refinement joins a trained net whose optimiser state has no group for it yet.
    late_refine = bool(refine_groups) and ck is not None and len(ck["optim"]["param_groups"]) == len(groups)
    opt = torch.optim.Adam(groups if late_refine else groups + refine_groups, betas=(0.9, 0.999))
    step, wall = 0, 0.0
    if ck is not None:
        missing, unexpected = net.load_state_dict(ck["model"], strict=False)
        if unexpected or any(not k.startswith("completion.ref_") for k in missing):
            raise RuntimeError(
                f"{ckpt_path}: does not fit the model (missing {missing}, unexpected {unexpected})"
            )
        opt.load_state_dict(ck["optim"])
        if late_refine:  # zero residual: the run goes on from the same quality
            opt.add_param_group(refine_groups[0])
            log.info("added the local-cost refinement (%d channels) to %s", cfg.refine, ckpt_path)
        step, wall = ck["step"], ck.get("wall", 0.0)
        if "torch_rng" in ck:
            torch.set_rng_state(ck["torch_rng"])
        log.info("resumed from %s at step %d (%.2f h trained)", ckpt_path, step, wall / 3600)
    ema_net = copy.deepcopy(net).eval() if cfg.ema else None
    if ema_net is not None and ck is not None and "ema" in ck:
        missing, _ = ema_net.load_state_dict(ck["ema"], strict=False)  # a new refinement: from net
        log.info("weight average resumed (%d new tensors start from the model)", len(missing))
    del ck
    files = texture_files(cfg.textures)
    scene_cfg = SceneConfig(
        height=cfg.height,
        width=cfg.width,
        min_layers=cfg.min_layers,
        max_layers=cfg.max_layers,
        photo_prob=cfg.photo_prob,
        plain_bg_prob=cfg.plain_bg_prob,
    )
    val_pool = TexturePool(files=files)
    val_batches = [
        _to(
            make_batch(
                np.random.default_rng([cfg.seed + 10_000, i]), val_pool, 4, scene_cfg, ranges=cfg.ranges
            ),
            cfg.device,
        )
        for i in range(max(1, cfg.val_scenes // 4))
    ]
    del val_pool
    scenes_per_step = cfg.batch_size // 2 if cfg.consistency else cfg.batch_size
    stream = SceneStream(cfg.seed, step, scenes_per_step, scene_cfg, texture_files=files, ranges=cfg.ranges)
    loader = scene_loader(stream, cfg.workers)

    def save() -> None:
        tmp = ckpt_path.with_suffix(".tmp")
        torch.save(
            {
                "model": net.state_dict(),
                **({"ema": ema_net.state_dict()} if ema_net is not None else {}),
                "optim": opt.state_dict(),
                "step": step,
                "wall": wall,
                "torch_rng": torch.get_rng_state(),
                "data_stream": {"seed": cfg.seed, "next_batch": step},
                "config": net.config,
                "arch": "FullNet",
                "train_config": {k: str(v) for k, v in asdict(cfg).items()},
            },
            tmp,
        )
        tmp.replace(ckpt_path)

    def on_term(signum, frame):  # SIGTERM (kill, a batch scheduler) ends the run like Ctrl-C: saved
        raise KeyboardInterrupt

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, on_term)
    net.train()
    t_start = time.time()
    t_last = t_start
    bf16 = autocast_bf16(cfg.bf16, cfg.device)
    it = iter(loader)
    try:
        while step < cfg.steps:
            if cfg.max_hours is not None and time.time() - t_start > cfg.max_hours * 3600:
                log.info("time budget reached at step %d", step)
                break
            batch = _to(next(it), cfg.device)
            if cfg.consistency:
                batch = noisy_copies(batch, cfg.consistency_noise)
            scale = _lr_scale(step, cfg)
            for g in opt.param_groups:
                g["lr"] = scale * (cfg.stage1_lr if g["name"] == "stage1" else cfg.completion_lr)
            with torch.autocast(cfg.device, dtype=torch.bfloat16, enabled=bf16):
                losses = batch_losses(net, batch, cfg.consistency)
            opt.zero_grad(set_to_none=True)
            losses["total"].backward()
            # Clipped per stage: the completion's px-scale gradients must not shrink stage 1's.
            torch.nn.utils.clip_grad_norm_(net.stage1.parameters(), 5.0)
            torch.nn.utils.clip_grad_norm_(net.completion.parameters(), 5.0)
            opt.step()
            if ema_net is not None:
                update_ema(ema_net, net, cfg.ema)
            step += 1
            now = time.time()
            wall += now - t_last
            t_last = now
            row = {"step": step, "wall_s": round(wall, 1), "range": f"{batch.drange[0]}..{batch.drange[1]}"}
            row.update({k: round(float(v.detach()), 5) for k, v in losses.items()})
            if not all(math.isfinite(float(v.detach())) for v in losses.values()):
                raise FloatingPointError(f"non-finite loss at step {step}: {row}")
            _write_row(cfg.out / "log.csv", row)
            if progress is not None:
                progress(step, cfg.steps, row)
            if step % cfg.checkpoint_every == 0:
                save()
            if step % cfg.val_every == 0:
                v = validate(ema_net if ema_net is not None else net, val_batches, bf16=bf16)
                _write_row(
                    cfg.out / "val.csv",
                    {"step": step, "wall_s": round(wall, 1), **{k: round(x, 5) for k, x in v.items()}},
                )
                log.info("step %d val %s", step, v)
    except KeyboardInterrupt:
        log.info("interrupted at step %d; checkpoint saved", step)
    finally:
        save()
        del it
    return ckpt_path

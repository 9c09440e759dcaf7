"""Stage 1 of the method: semi-dense disparity straight from features (paper Sec. 2.1).

Conventions: candidates are integer disparities ``k`` at feature scale ``a = 1/4`` for the signed
range ``[kmin, kmax] = [floor(a*dmin), ceil(a*dmax)]``; ``d = x_L - x_R`` everywhere. The
left-referenced cost is ``c_L(i, j, k) = s * <f_L(i, j), f_R(i, j - k)>`` and the right-referenced
cost ``c_R(i, j, k) = s * <f_R(i, j), f_L(i, j + k)>`` (features L2-normalised, ``s`` learned).
Candidates whose match falls outside the image get ``-inf``.

Regression: ``p = softmax_k(c)``, ``k_hat = argmax p``, ``o = sum_{t=-1..1} t p(k_hat+t) / sum p``,
``d_init = k_hat + o`` (feature px) and reliability ``r = sum_{t=-1..1} p(k_hat+t)`` in [0, 1].

The cost volume is built in row chunks (a bounded number of feature rows at a time, each matched
in column blocks) and never kept: memory is flat in image height and bounded per chunk.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from ...threads import in_parallel
from .features import FEATURE_NETS, fused_copy
from .precision import inference_dtype

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
SCALE = 4  # input px per feature px


def candidate_range(dmin: float, dmax: float) -> tuple[int, int]:
    """Integer feature-scale candidates covering the input-scale range ``[dmin, dmax]``."""
    return math.floor(dmin / SCALE), math.ceil(dmax / SCALE)


def _band_correlation(
    fa: torch.Tensor, fb: torch.Tensor, kmin: int, kmax: int, block: int = 64
) -> torch.Tensor:
    """``c(b, i, x, k) = <fa(i, x), fb(i, x - k)>`` for ``k`` in ``[kmin, kmax]``: ``(B, h, w, D)``.

    Column blocks of ``block`` pixels are matched against the window of ``block + D - 1`` columns
    they can reach with one matmul each (BLAS speed, about 2x redundant work), then the band is
    gathered. Columns outside ``fb`` read zeros (masked by the caller).
    """
    b, _, h, w = fa.shape
    d = kmax - kmin + 1
    a = fa.permute(0, 2, 3, 1).contiguous()  # (B, h, w, C)
    pad_l, pad_r = max(kmax, 0), max(-kmin, 0) + block
    bp = F.pad(fb.permute(0, 2, 3, 1), (0, 0, pad_l, pad_r))  # (B, h, pad_l + w + pad_r, C)
    ks = torch.arange(kmin, kmax + 1, device=fa.device)
    out = []
    for x0 in range(0, w, block):
        n = min(block, w - x0)
        r0 = x0 - kmax + pad_l  # first reachable column of fb, in padded coordinates
        m = torch.matmul(a[:, :, x0 : x0 + n], bp[:, :, r0 : r0 + n + d - 1].transpose(-1, -2))
        idx = torch.arange(n, device=fa.device)[:, None] - ks[None, :] + kmax  # (n, D)
        out.append(m.gather(3, idx.expand(b, h, n, d)))  # (B, h, n, D)
    return torch.cat(out, 2)  # (B, h, w, D); callers permute (a view) to (B, D, h, w)


def cost_volumes(
    fl: torch.Tensor,
    fr: torch.Tensor,
    kmin: int,
    kmax: int,
    scale: torch.Tensor,
    valid_width: int | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Left- and right-referenced cost volumes ``(B, D, h, w)``, ``D = kmax - kmin + 1``.

    ``fl``, ``fr``: ``(B, C, h, w)`` normalised features. ``valid_width``: feature columns that
    hold real image content (the rest is padding and never matched).
    """
    w = fl.shape[-1]
    vw = w if valid_width is None else valid_width
    ks = torch.arange(kmin, kmax + 1, device=fl.device)
    x = torch.arange(w, device=fl.device)
    cost_l = (_band_correlation(fl, fr, kmin, kmax) * scale).permute(0, 3, 1, 2)  # (B, D, h, w)
    col_r = x[None, :] - ks[:, None]  # (D, w): right column matched by left pixel x at k
    cost_l.masked_fill_(~((col_r >= 0) & (col_r < vw))[None, :, None], float("-inf"))
    # Right reference: c_R(x, k) = <f_R(x), f_L(x + k)>, the band of (fr, fl) at -k, flipped.
    cost_r = (_band_correlation(fr, fl, -kmax, -kmin).flip(-1) * scale).permute(0, 3, 1, 2)
    col_l = x[None, :] + ks[:, None]  # (D, w): left column matched by right pixel x at k
    cost_r.masked_fill_(~((col_l >= 0) & (col_l < vw))[None, :, None], float("-inf"))
    return cost_l, cost_r


@dataclass
class Regression:
    """Per-pixel stage-1 outputs at feature scale: ``disp`` in feature px, ``r`` in [0, 1]."""

    disp: torch.Tensor  # (B, h, w)
    reliability: torch.Tensor  # (B, h, w)
    log_prob: torch.Tensor | None = None  # (B, D, h, w), kept only for training


RELIABILITY_WINDOW = 8  # candidates each side of the argmax (feature px: +-32 input px)


def regress(cost: torch.Tensor, kmin: int, keep_log_prob: bool = False) -> Regression:
    """Argmax, the 3-tap sub-pixel term and the reliability over a ``(B, D, h, w)`` cost volume.

    Reliability is the softmax mass of the three taps, the softmax taken over the candidates
    within ``RELIABILITY_WINDOW`` of the argmax rather than over the whole range (method.md's
    ``r`` when the range is that narrow): candidates far from the peak each carry little mass but
    add up with the range width, so a wider ``--range`` would lower every pixel's confidence and
    shrink the semi-dense map (Cones, 0..70 -> -192..192: mean r 0.75 -> 0.48 over the whole
    range, 0.76 -> 0.72 windowed). ``log_prob`` (training) stays over the whole range."""
    n_cand = cost.shape[1]
    best, idx = cost.max(dim=1, keepdim=True)  # (B, 1, h, w)
    none_valid = torch.isinf(best)  # no candidate inside the image
    log_p = None
    if keep_log_prob:  # training: columns without candidates read 0 so that no NaN reaches a gradient
        cost, best = cost.masked_fill(none_valid, 0.0), best.masked_fill(none_valid, 0.0)
        log_p = F.log_softmax(cost, dim=1)
    # exp(cost - best) over the window's candidates only (gathered: a third of the range's at
    # -100..100, half the time): 1 at the argmax, 0 for out-of-image candidates and those beyond
    # the range ends (inference: NaN in columns without candidates, masked below).
    wr = RELIABILITY_WINDOW
    k = idx + torch.arange(-wr, wr + 1, device=cost.device).view(1, 2 * wr + 1, 1, 1)  # (B, 2wr+1, h, w)
    e = torch.exp(cost.gather(1, k.clamp(0, n_cand - 1)) - best) * ((k >= 0) & (k < n_cand))
    total = e.sum(dim=1, keepdim=True)  # >= 1
    # The argmax and its two neighbours (window positions wr - 1, wr, wr + 1).
    p_0 = 1.0 / total
    p_m = e[:, wr - 1 : wr] / total
    p_p = e[:, wr + 1 : wr + 2] / total
    s = p_m + p_0 + p_p
    offset = (p_p - p_m) / s.clamp_min(1e-8)
    disp = torch.where(none_valid, 0.0, idx.to(cost.dtype) + kmin + offset).squeeze(1)
    r = torch.where(none_valid, 0.0, s).squeeze(1)
    return Regression(disp, r, log_p)


class SemiDenseNet(nn.Module):
    """Shared feature extractor + correlation + regression, for both reference views."""

    mean: torch.Tensor
    std: torch.Tensor
    _fast: nn.Module  # the folded inference copy (freeze_for_inference)
    _fast_dtype: torch.dtype

    def __init__(
        self, features: str = "s2d_unet_v1", feature_kwargs: dict | None = None, init_scale: float = 14.0
    ) -> None:
        super().__init__()
        if features not in FEATURE_NETS:
            raise ValueError(f"unknown feature net {features!r}; known: {sorted(FEATURE_NETS)}")
        self.config = {
            "features": features,
            "feature_kwargs": dict(feature_kwargs or {}),
            "init_scale": init_scale,
        }
        self.features = FEATURE_NETS[features](**(feature_kwargs or {}))
        self.log_scale = nn.Parameter(torch.tensor(math.log(init_scale)))
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    @property
    def divisor(self) -> int:
        return int(self.features.divisor)  # type: ignore[arg-type]

    def extract(self, img: torch.Tensor) -> torch.Tensor:
        """``(B, 3, H, W)`` RGB in [0, 1] (H, W multiples of ``divisor``) -> ``(B, C, H/4, W/4)``."""
        return self.features((img - self.mean).div_(self.std))

    def forward(
        self, left: torch.Tensor, right: torch.Tensor, kmin: int, kmax: int, valid_width: int | None = None
    ) -> tuple[Regression, Regression]:
        """Training/full-volume path: left- and right-referenced regressions with log-probs."""
        f = self.extract(torch.cat([left, right], 0))
        fl, fr = f.float().chunk(2, 0)
        with torch.autocast(f.device.type, enabled=False):  # correlation stays float32
            cl, cr = cost_volumes(fl, fr, kmin, kmax, self.log_scale.exp(), valid_width)
        return regress(cl, kmin, keep_log_prob=True), regress(cr, kmin, keep_log_prob=True)

    def freeze_for_inference(self, dtype: torch.dtype = torch.bfloat16) -> None:
        """Build a ``dtype``, channels-last copy of the extractor with batch norm folded into the
        convs (:func:`.features.fused_copy`).

        Used by :meth:`infer` with ``fused=True``; call again after changing the weights.
        """
        # Held outside the module tree: not in state_dict().
        object.__setattr__(self, "_fast", fused_copy(self.features, dtype))
        self._fast_dtype = dtype

    def _extract_fused(self, img: torch.Tensor) -> torch.Tensor:
        x = (img - self.mean).div_(self.std).to(self._fast_dtype)
        x = x.contiguous(memory_format=torch.channels_last)
        # float32, channels-last: the correlation's (B, h, w, C) view of it is then free.
        return self._fast(x)

    @torch.inference_mode()
    def infer(
        self,
        left: torch.Tensor,
        right: torch.Tensor,
        kmin: int,
        kmax: int,
        valid_width: int | None = None,
        max_chunk_bytes: int = 64 << 20,
        bf16: bool = True,
        fused: bool = False,
    ) -> tuple[Regression, Regression]:
        """Inference path: features in bf16 when asked (autocast, or with ``fused=True`` the
        folded copy from :meth:`freeze_for_inference`, in bf16 or float32 by ``bf16`` when it is
        built here), float32 cost in row chunks."""
        if fused:
            if getattr(self, "_fast", None) is None:
                self.freeze_for_inference(inference_dtype(bf16))
            fl, fr = self._extract_fused(left), self._extract_fused(right)
        else:
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
                fl = self.extract(left)
                fr = self.extract(right)
        return self.regress_features(fl.float(), fr.float(), kmin, kmax, valid_width, max_chunk_bytes)

    @torch.inference_mode()
    def regress_features(
        self,
        fl: torch.Tensor,
        fr: torch.Tensor,
        kmin: int,
        kmax: int,
        valid_width: int | None = None,
        max_chunk_bytes: int = 64 << 20,
        engine: str = "auto",
    ) -> tuple[Regression, Regression]:
        """Left- and right-referenced regressions from float32 features ``(B, C, h, w)``.

        On the CPU (``engine="auto"``) the compiled kernel (:mod:`.regress_kernel`) computes each
        pixel's costs and regression without a cost volume, the two views side by side; the torch
        path (``engine="torch"``, and elsewhere) builds and drops the cost volume in row chunks of
        at most ``max_chunk_bytes``. Both give the same values to float32 rounding."""
        if engine not in ("auto", "torch"):
            raise ValueError(f"engine must be 'auto' or 'torch', got {engine!r}")
        if engine == "auto" and fl.device.type == "cpu":
            return _regress_compiled(fl, fr, kmin, kmax, float(self.log_scale.exp()), valid_width)
        b, _, h, w = fl.shape
        d = kmax - kmin + 1
        rows = max(1, int(max_chunk_bytes // (b * w * d * 4 * 6)))  # ~6 live (B, D, rows, w) buffers
        scale = self.log_scale.exp()
        outs_l, outs_r = [], []
        for y in range(0, h, rows):
            cl, cr = cost_volumes(
                fl[:, :, y : y + rows], fr[:, :, y : y + rows], kmin, kmax, scale, valid_width
            )
            outs_l.append(regress(cl, kmin))
            outs_r.append(regress(cr, kmin))

        def cat(outs: list[Regression]) -> Regression:
            return Regression(
                torch.cat([o.disp for o in outs], 1), torch.cat([o.reliability for o in outs], 1)
            )

        return cat(outs_l), cat(outs_r)


def _regress_compiled(
    fl: torch.Tensor, fr: torch.Tensor, kmin: int, kmax: int, scale: float, valid_width: int | None
) -> tuple[Regression, Regression]:
    """:meth:`SemiDenseNet.regress_features` by :func:`.regress_kernel.regress_kernel`, the left
    and right reference views on two threads (one where torch is limited to one)."""
    from .regress_kernel import regress_kernel  # numba: compiled (or loaded from its cache) on first use

    b, _, h, w = fl.shape
    vw = w if valid_width is None else valid_width
    # (B, h, w, C) views: free for the fused copy's channels-last features, one copy otherwise.
    a_l, a_r = (t.float().permute(0, 2, 3, 1).contiguous().numpy() for t in (fl, fr))
    disp = np.empty((2, b, h, w), np.float32)
    rel = np.empty((2, b, h, w), np.float32)

    def run(view: int, i: int) -> None:
        ref, oth, step = (a_l, a_r, -1) if view == 0 else (a_r, a_l, 1)
        out = disp[view, i], rel[view, i]
        regress_kernel(ref[i], oth[i], kmin, kmax, step, scale, vw, RELIABILITY_WINDOW, *out)

    jobs = [(v, i) for i in range(b) for v in (0, 1)]
    if len(jobs) == 1 or torch.get_num_threads() < 2:
        for job in jobs:
            run(*job)
    else:
        in_parallel(*(lambda job=job: run(*job) for job in jobs))
    d_t, r_t = torch.from_numpy(disp), torch.from_numpy(rel)
    return Regression(d_t[0], r_t[0]), Regression(d_t[1], r_t[1])


def upsample_to_input(reg: Regression, height: int, width: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Feature-scale regression -> ``(B, H, W)`` disparity in input px and reliability.

    Bilinear, ``align_corners=False``: feature pixel ``j`` sits at input ``4j + 1.5``.
    """
    d = F.interpolate(
        reg.disp.unsqueeze(1) * SCALE, scale_factor=SCALE, mode="bilinear", align_corners=False
    )[:, 0, :height, :width]
    r = F.interpolate(reg.reliability.unsqueeze(1), scale_factor=SCALE, mode="bilinear", align_corners=False)[
        :, 0, :height, :width
    ]
    return d, r


def lr_consistent(d_ref: torch.Tensor, d_other: torch.Tensor, sign: int, tol: float) -> torch.Tensor:
    """``(B, H, W)`` bool: the match of each reference pixel agrees within ``tol`` px.

    Left reference: the match of ``x`` is ``x - d`` (``sign=-1``); right reference: ``x + d``.
    Out-of-image matches are inconsistent.
    """
    w = d_ref.shape[-1]
    x = torch.arange(w, device=d_ref.device, dtype=d_ref.dtype)
    xm = torch.round(x + sign * d_ref)
    inside = (xm >= 0) & (xm <= w - 1)
    other = d_other.gather(-1, xm.clamp(0, w - 1).long())
    return inside & ((other - d_ref).abs() <= tol)

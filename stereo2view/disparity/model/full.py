"""The whole learned model: semi-dense stage (features, correlation, reliability), then completion
and refinement (paper Sec. 2.1 + 2.2), for both reference views.

Convention: ``d = x_L - x_R``; left- and right-referenced maps share the sign. The right view's
completion runs on the mirrored problem (``flip`` of the right-view inputs), which is a
left-referenced problem with the same sign, so one completion network serves both views.
Stage-1 inputs to the completion are detached: its gradients never reach stage 1.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from .completion import CompletionInputs, CompletionNet, CompletionOutputs
from .semidense import Regression, SemiDenseNet, cost_volumes, regress

LR_TOL_FEAT = 0.375  # left-right tolerance for the semi-dense mask, feature px (1.5 input px)
_MIRROR_ROWS = 64  # rows a band when a tensor is mirrored in place


def mirror_(t: torch.Tensor) -> torch.Tensor:
    """``t`` (``(..., H, W)``) mirrored along its last axis in place, a band of rows at a time
    (no full-size copy); returns ``t``."""
    for y0 in range(0, t.shape[-2], _MIRROR_ROWS):
        band = t[..., y0 : y0 + _MIRROR_ROWS, :]
        band.copy_(band.flip(-1))
    return t


def semi_dense_masks(
    reg_l: Regression, reg_r: Regression, tau: float, tol: float = LR_TOL_FEAT
) -> tuple[torch.Tensor, torch.Tensor]:
    """Feature-scale semi-dense masks ``(B, h, w)`` of both views: ``r > tau`` and a left-right
    check within ``tol`` feature px (a left pixel ``x`` matches right ``x - d``)."""
    dl, dr = reg_l.disp, reg_r.disp
    w = dl.shape[-1]
    x = torch.arange(w, device=dl.device, dtype=dl.dtype)

    def check(d_ref: torch.Tensor, d_other: torch.Tensor, sign: int) -> torch.Tensor:
        xm = torch.round(x + sign * d_ref)
        inside = (xm >= 0) & (xm <= w - 1)
        other = d_other.gather(-1, xm.clamp(0, w - 1).long())
        return inside & ((other - d_ref).abs() <= tol)

    return ((reg_l.reliability > tau) & check(dl, dr, -1), (reg_r.reliability > tau) & check(dr, dl, +1))


@dataclass
class FullOutputs:
    """Training/inference outputs: stage-1 regressions (feature scale) and the completed maps of
    the left view and the *mirrored* right view (input px, see :class:`CompletionOutputs`)."""

    reg_left: Regression
    reg_right: Regression
    mask_left: torch.Tensor
    mask_right: torch.Tensor
    left: CompletionOutputs
    right_mirrored: CompletionOutputs


class FullNet(nn.Module):
    """``SemiDenseNet`` + ``CompletionNet``; ``tau`` is the stage-1 reliability threshold."""

    def __init__(self, stage1: dict | None = None, completion: dict | None = None, tau: float = 0.3) -> None:
        super().__init__()
        self.stage1 = SemiDenseNet(**(stage1 or {}))
        feat_dim = self.stage1.features.head.out_channels  # type: ignore[union-attr]
        comp = dict(completion or {})
        comp.setdefault("feat_dim", feat_dim)
        self.completion = CompletionNet(**comp)
        self.tau = tau
        self.config = {"stage1": self.stage1.config, "completion": self.completion.config, "tau": tau}

    @property
    def divisor(self) -> int:
        return max(self.stage1.divisor, self.completion.divisor)

    def complete(
        self,
        left: torch.Tensor,
        right: torch.Tensor,
        fl: torch.Tensor,
        fr: torch.Tensor,
        reg_l: Regression,
        reg_r: Regression,
        with_scales: bool,
        fused: bool = False,
        masks: tuple[torch.Tensor, torch.Tensor] | None = None,
        consume: bool = False,
    ) -> FullOutputs:
        """Completion of both views from stage-1 features and regressions (feature scale);
        ``fused`` runs the completion's bf16 inference copy. ``masks``: semi-dense masks of another
        source (e.g. sgbm's left-right check) instead of stage 1's ``r > tau`` and check.
        ``consume`` (inference only): ``left``, ``right`` and ``fr`` are mirrored in place for
        the right view's pass instead of copied (1080p: 67 MB less); the caller must not use
        them afterwards."""
        ml, mr = masks if masks is not None else semi_dense_masks(reg_l, reg_r, self.tau)
        b = left.shape[0]
        training = with_scales or torch.is_grad_enabled()
        in_place = consume and not training
        # The right view as the mirrored left-referenced problem (same sign); in place, made only
        # once the left view's pass no longer reads the tensors.

        def mirrored() -> tuple[torch.Tensor, ...]:
            big = (
                (mirror_(fr), mirror_(right), mirror_(left))
                if in_place
                else (fr.flip(-1), right.flip(-1), left.flip(-1))
            )
            return (reg_r.disp.flip(-1), mr.flip(-1), reg_r.reliability.flip(-1), *big)

        view_l = (reg_l.disp, ml, reg_l.reliability, fl, left, right)

        def inputs(*parts: tuple[torch.Tensor, ...]) -> CompletionInputs:
            d, m, r, f, img, other = (torch.cat(x) if len(x) > 1 else x[0] for x in zip(*parts, strict=True))
            return CompletionInputs(
                d_init=d.detach(), mask=m, reliability=r.detach(), features=f.detach(), image=img, other=other
            )

        if training:  # both views in one batch
            out = self.completion(inputs(view_l, mirrored()), with_scales=with_scales, fused=fused)
            split = CompletionOutputs(out.full[:b], [s[:b] for s in out.scales])
            split_r = CompletionOutputs(out.full[b:], [s[b:] for s in out.scales])
        else:  # inference: one view at a time, half the activation memory (1080p: -0.4 GB), same time
            split = self.completion(inputs(view_l), with_scales=False, fused=fused)
            split_r = self.completion(inputs(mirrored()), with_scales=False, fused=fused)
        return FullOutputs(reg_l, reg_r, ml, mr, split, split_r)

    def forward(self, left: torch.Tensor, right: torch.Tensor, kmin: int, kmax: int) -> FullOutputs:
        """Training path: ``(B, 3, H, W)`` RGB in [0, 1]; stage-1 log-probs kept for its loss."""
        s1 = self.stage1
        f = s1.extract(torch.cat([left, right], 0))
        fl, fr = f.float().chunk(2, 0)
        with torch.autocast(f.device.type, enabled=False):
            cl, cr = cost_volumes(fl, fr, kmin, kmax, s1.log_scale.exp())
            reg_l, reg_r = regress(cl, kmin, keep_log_prob=True), regress(cr, kmin, keep_log_prob=True)
        return self.complete(left, right, fl, fr, reg_l, reg_r, with_scales=True)

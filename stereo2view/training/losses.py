"""Stage-1 losses of the paper (Sec. 2.1): l_dvr + l_ur + l_trr, at feature scale.

Ground truth ``d_gt`` is ``(B, H, W)`` in input px (``d = x_L - x_R``), ``occ`` ``(B, H, W)`` bool
(True = not visible in the other view). It is brought to feature scale (1/4) by averaging the
2x2 input pixels at the centre of each 4x4 block (the feature pixel's centre is at input
``4j + 1.5``) and dividing by 4.

* ``l_dvr`` over the double-visible region V: ``-mean_V sum_{t-1,t,t+1} w log p`` with
  ``t = round(d_gt)`` and ``w(c) = max(0, 1 - |c - d_gt|)`` normalised over the three taps (the two
  integer candidates bracketing ``d_gt`` share the weight linearly; documented choice, the paper's
  exact ``w`` is in a supplement we do not have).
* ``l_ur`` over U = occluded or ``|d_init - d_gt| >= ur_threshold``: ``-mean_U log(1 - r)``. The
  paper's threshold is 1 px; we use 0.5 feature px (= 2 input px) so that ``r > tau`` selects the
  pixels that pass the bad-2 test we are judged on (documented deviation).
* ``l_trr`` over T = V and ``|d_init - d_gt| <= 1``: ``mean_T |d_init - d_gt|``.
"""

from __future__ import annotations

import torch

from ..disparity.model.semidense import SCALE, Regression


def to_feature_scale(d_gt: torch.Tensor, occ: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(B, H, W)`` input-scale GT and occlusion -> ``(B, H/4, W/4)`` feature-scale GT (feature px)."""
    taps = [(1, 1), (1, 2), (2, 1), (2, 2)]
    d = torch.stack([d_gt[:, y::SCALE, x::SCALE] for y, x in taps]).sum(0) / (4 * SCALE)
    o = occ[:, 1::SCALE, 1::SCALE].clone()
    for y, x in taps[1:]:
        o |= occ[:, y::SCALE, x::SCALE]
    return d, o


def stage1_loss(
    reg: Regression, dq: torch.Tensor, occq: torch.Tensor, kmin: int, ur_threshold: float = 0.5
) -> dict[str, torch.Tensor]:
    """The three stage-1 terms for one reference view; ``dq``/``occq`` at feature scale."""
    assert reg.log_prob is not None, "training needs log-probabilities"
    log_p = reg.log_prob.clamp_min(-30.0)  # -inf candidates carry zero weight anyway
    n_cand = log_p.shape[1]
    t = torch.round(dq)
    in_range = (t >= kmin) & (t < kmin + n_cand)
    vis = ~occq & in_range
    dvr = torch.zeros_like(dq)
    wsum = torch.zeros_like(dq)
    for delta in (-1, 0, 1):
        cand = t + delta
        w = (1 - (cand - dq).abs()).clamp_min(0)
        idx = (cand - kmin).long()
        ok = (idx >= 0) & (idx < n_cand)
        w = w * ok
        lp = log_p.gather(1, idx.clamp(0, n_cand - 1).unsqueeze(1)).squeeze(1)
        dvr = dvr + w * lp
        wsum = wsum + w
    dvr = -(dvr / wsum.clamp_min(1e-6))
    err = (reg.disp - dq).abs()
    unrel = occq | (err >= ur_threshold)
    trust = vis & (err <= 1.0)
    zero = dq.new_zeros(())
    l_dvr = dvr[vis].mean() if vis.any() else zero
    l_ur = -torch.log((1 - reg.reliability[unrel]).clamp_min(1e-6)).mean() if unrel.any() else zero
    l_trr = err[trust].mean() if trust.any() else zero
    return {"dvr": l_dvr, "ur": l_ur, "trr": l_trr, "total": l_dvr + l_ur + l_trr}

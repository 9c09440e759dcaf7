"""Learned disparity backends built on the semi-dense stage (paper Sec. 2.1).

``semidense``: features -> correlation over the run-time signed range -> softmax regression ->
reliability ``r`` -> left-right check and ``r > tau``. The dense maps returned in
:class:`~stereo2view.types.Disparity` are the semi-dense values with the rest filled from the
background side; ``valid`` is the semi-dense mask and ``confidence`` is ``r``.
"""

from __future__ import annotations

import logging
import math

import numpy as np
import torch
import torch.nn.functional as F

from ..types import Disparity, DisparityRange, StereoPair
from .base import register_backend
from .model.semidense import SemiDenseNet, candidate_range, lr_consistent, upsample_to_input
from .postprocess import fill_from_background
from .weights import load_weights

log = logging.getLogger(__name__)


def _to_tensor(img: np.ndarray, divisor: int) -> torch.Tensor:
    """``(H, W, 3)`` float32 -> ``(1, 3, Hp, Wp)`` clipped to [0, 1], padded right/bottom by replication."""
    t = torch.from_numpy(np.ascontiguousarray(np.clip(img, 0.0, 1.0))).permute(2, 0, 1)[None]
    h, w = t.shape[-2:]
    ph, pw = (-h) % divisor, (-w) % divisor
    return F.pad(t, (0, pw, 0, ph), mode="replicate") if ph or pw else t


@register_backend("semidense", "learned semi-dense stage: features + correlation, LR-checked, "
                               "filled from the background side")
class SemiDenseBackend:
    """Stage-1 model over any signed range ``[dmin, dmax]`` given at run time.

    ``tau``: reliability threshold (paper: 0.3 with the left-right check). ``lr_tol``: left-right
    tolerance in input px. ``bf16``: bfloat16 feature extraction on the CPU (float32 correlation).
    """

    name = "semidense"

    def __init__(self, weights: str = "semidense_v1", tau: float = 0.3, lr_tol: float = 1.0,
                 bf16: bool = True) -> None:
        if not 0.0 <= tau < 1.0:
            raise ValueError(f"tau must be in [0, 1), got {tau}")
        state, card = load_weights(weights)
        self.net = SemiDenseNet(**card["config"])
        self.net.load_state_dict(state)
        self.net.eval()
        if bf16:
            self.net.freeze_for_inference()
        self.tau, self.lr_tol, self.bf16 = tau, lr_tol, bf16
        self.version = f"{weights}@{card['sha256'][:12]}"

    def estimate_raw(self, pair: StereoPair, drange: DisparityRange) -> dict[str, np.ndarray]:
        """Input-scale ``(H, W)`` maps: ``d_left``, ``d_right`` (px), ``r_left``, ``r_right``,
        ``valid_left``, ``valid_right`` (semi-dense masks) before any filling."""
        drange.check_fits(pair.width)
        h, w = pair.height, pair.width
        div = self.net.divisor
        left, right = _to_tensor(pair.left, div), _to_tensor(pair.right, div)
        kmin, kmax = candidate_range(drange.dmin, drange.dmax)
        reg_l, reg_r = self.net.infer(left, right, kmin, kmax, valid_width=math.ceil(w / 4),
                                      bf16=self.bf16, fused=self.bf16)
        with torch.inference_mode():
            dl, rl = upsample_to_input(reg_l, h, w)
            dr, rr = upsample_to_input(reg_r, h, w)
            dl = dl.clamp(drange.dmin, drange.dmax)
            dr = dr.clamp(drange.dmin, drange.dmax)
            vl = (rl > self.tau) & lr_consistent(dl, dr, -1, self.lr_tol)
            vr = (rr > self.tau) & lr_consistent(dr, dl, +1, self.lr_tol)
        out = {"d_left": dl, "d_right": dr, "r_left": rl, "r_right": rr, "valid_left": vl, "valid_right": vr}
        return {k: v[0].numpy() for k, v in out.items()}

    def estimate(self, pair: StereoPair, drange: DisparityRange) -> Disparity:
        raw = self.estimate_raw(pair, drange)
        return Disparity(
            left=fill_from_background(raw["d_left"], raw["valid_left"]).astype(np.float32),
            right=fill_from_background(raw["d_right"], raw["valid_right"]).astype(np.float32),
            confidence=raw["r_left"].astype(np.float32),
            valid=raw["valid_left"],
            confidence_right=raw["r_right"].astype(np.float32),
            valid_right=raw["valid_right"],
            range=drange,
            backend=self.name,
            version=self.version,
        )

"""``sgbm-complete``: sgbm's left-right-checked map as the completion network's semi-dense input
(the network's contract is "any semi-dense map + mask + confidence + image"), then the learned
chain (:class:`~.learned.LearnedBackend`'s propagation, fill, medians and polish).

Disparity ``d = x_L - x_R`` px at input resolution, both views, any signed range.
"""

from __future__ import annotations

import numpy as np
import torch

from ..types import DisparityRange, StereoPair
from .base import register_backend
from .learned import LearnedBackend
from .model.semidense import Regression
from .sgbm import SGBMBackend

__all__ = ["SgbmCompletedBackend"]


@register_backend("sgbm-complete")
class SgbmCompletedBackend(LearnedBackend):
    """The completion network's input contract is "any semi-dense map + mask + confidence +
    image": here the semi-dense map, mask and confidence come from sgbm, sampled at the feature
    pixels' centres (input ``4j + 2``), and the stage-1 features only serve as image context.

    ``keep_checked`` (default): the pixels that passed sgbm's left-right check keep sgbm's
    full-resolution value, and the completed map only fills the others (occlusions, textureless
    areas, mismatches); then propagation (sgbm's dense maps as the seeds) and the occlusion fill
    as in ``learned``. ``False``:
    the completion may overrule them (the network only sees sgbm's map at 1/4 scale, so depth
    edges blur: dev bad-2 worse on 4 of 5 sets).
    """

    name = "sgbm-complete"

    def __init__(
        self, weights: str = "learned_v1", device: str = "auto", keep_checked: bool = True, **kwargs
    ) -> None:
        super().__init__(weights, device, **kwargs)
        self.keep_checked = keep_checked
        self.sgbm = SGBMBackend()
        self.version = f"{self.version}+{self.sgbm.version}"

    @torch.inference_mode()
    def _run(self, left: np.ndarray, right: np.ndarray, drange: DisparityRange) -> dict[str, torch.Tensor]:
        h, w = left.shape[:2]
        fused = self.fused
        clock = self._clock
        with clock.stage("features"):
            lt, rt, fl, fr = self._encode(left, right)
        with clock.stage("sgbm"):
            sg = self.sgbm.estimate(StereoPair(left, right), drange)
        hp, wp = lt.shape[-2:]

        def at_features(m: np.ndarray, fill) -> torch.Tensor:  # (h, w) -> (1, Hp/4, Wp/4) at 4j + 2
            pad = np.pad(m, ((0, hp - h), (0, wp - w)), mode="constant", constant_values=fill)
            return torch.from_numpy(np.ascontiguousarray(pad[2::4, 2::4]))[None].to(self.device)

        reg_l = Regression(at_features(sg.left / 4, 0.0), at_features(sg.confidence, 0.0))
        reg_r = Regression(at_features(sg.right / 4, 0.0), at_features(sg.confidence_right, 0.0))
        masks = (at_features(sg.valid, False), at_features(sg.valid_right, False))
        with (
            clock.stage("completion"),
            torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.bf16 and not fused),
        ):
            out = self.net.complete(
                lt, rt, fl, fr, reg_l, reg_r, with_scales=False, fused=fused, masks=masks, consume=True
            )
            del lt, rt, fl, fr  # consumed (mirrored in place)
        d_l = out.left.full.float()[0, :h, :w]
        d_r = out.right_mirrored.full.float()[0].flip(-1)[:h, :w]
        if self.keep_checked:  # sgbm's checked full-resolution values stand

            def keep(d: torch.Tensor, valid: np.ndarray, sgbm_map: np.ndarray) -> torch.Tensor:
                return torch.where(torch.from_numpy(valid).to(d.device), torch.from_numpy(sgbm_map).to(d), d)

            d_l, d_r = keep(d_l, sg.valid, sg.left), keep(d_r, sg.valid_right, sg.right)
        return {
            "d_left": d_l,
            "d_right": d_r,
            "r_left": torch.from_numpy(sg.confidence),
            "r_right": torch.from_numpy(sg.confidence_right),
            "valid_left": torch.from_numpy(sg.valid),
            "valid_right": torch.from_numpy(sg.valid_right),
            "seed_left": torch.from_numpy(sg.left),
            "seed_right": torch.from_numpy(sg.right),
        }

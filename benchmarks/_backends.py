"""Backend specs of the benchmarks' command lines (``NAME[:KEY=VALUE,...]``), and the learned
backend's stage-1 outputs that the speed benchmarks time its completion network on."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from stereo2view.disparity.base import DisparityBackend, create_backend
from stereo2view.settings import parse_options
from stereo2view.types import DisparityRange, StereoPair

if TYPE_CHECKING:  # torch only for the learned backend's benchmarks, imported when they call
    import torch

    from stereo2view.disparity.model.semidense import Regression


def backend_from_spec(spec: str) -> DisparityBackend:
    """``NAME[:KEY=VALUE,...]`` -> the registered backend ``NAME`` made with those options (parsed
    as ``--model-option`` values are)."""
    name, _, opts = spec.partition(":")
    return create_backend(name, **parse_options([o for o in opts.split(",") if o]))


def stage1_outputs(
    net, pair: StereoPair, drange: DisparityRange
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, Regression, Regression]:
    """``(left, right, features_l, features_r, regression_l, regression_r)`` of ``pair`` as the
    learned backend's ``net`` (``FullNet``) hands them to its completion: the padded image
    tensors, the fused copy's float32 features and both views' regressions over ``drange``. Call
    it under ``torch.inference_mode()``; ``net.complete(*outputs, with_scales=False, fused=True)``
    then runs the completion alone."""
    from stereo2view.disparity.learned import _to_tensor
    from stereo2view.disparity.model.semidense import candidate_range

    lt, rt = _to_tensor(pair.left, net.divisor), _to_tensor(pair.right, net.divisor)
    kmin, kmax = candidate_range(drange.dmin, drange.dmax)
    fl, fr = (net.stage1._extract_fused(t).float() for t in (lt, rt))
    reg_l, reg_r = net.stage1.regress_features(fl, fr, kmin, kmax, math.ceil(pair.width / 4))
    return lt, rt, fl, fr, reg_l, reg_r

"""Learned disparity backends built on the semi-dense stage (paper Sec. 2.1).

``semidense``: features -> correlation over the run-time signed range -> softmax regression ->
reliability ``r`` -> left-right check and ``r > tau``. The dense maps returned in
:class:`~stereo2view.types.Disparity` are the semi-dense values with the rest filled from the
background side; ``valid`` is the semi-dense mask and ``confidence`` is ``r``.

``learned`` (and ``sgbm-complete``, :mod:`.sgbm_complete`): the same stage, then completion,
refinement, propagation, occlusion fill and medians (:class:`LearnedBackend`; the steps that check
the two views' maps against each other in :mod:`.lr_maps`); ``valid`` is the semi-dense mask and
``confidence`` is ``r`` times the left-right agreement of the final maps
(:func:`~.lr_maps.confidence_from_lr_torch`), so a filled or inconsistent pixel is not trusted (the temporal
filter then leans on its history there, as with sgbm's confidence).
"""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from ..errors import S2VError
from ..temporal_prior import TemporalPrior
from ..threads import split_rows
from ..types import Disparity, DisparityRange, StereoPair
from .base import register_backend
from .borders import flat_margin
from .clock import StageClock
from .edge_median import edge_weighted_median_views
from .lr_maps import confidence_from_lr_torch, fill_inconsistent, median_torch
from .model.completion import kernel_array
from .model.full import semi_dense_masks
from .model.precision import inference_dtype, resolve_bf16
from .model.semidense import (
    SCALE,
    Regression,
    SemiDenseNet,
    candidate_range,
    lr_consistent,
    upsample_to_input,
)
from .postprocess import check_median_ksize, fill_from_background
from .propagation import channel_mean, propagate_views
from .sgbm import SPECKLE_RANGE, SPECKLE_WINDOW
from .subpixel import SMOOTH_SIGMA, polish_views
from .vertical import RowAlignment, RowOffset, align_right_view, move_rows, right_maps_back
from .weights import load_weights
from .work_scale import (
    downscale_pair,
    downscale_prior,
    downscale_range,
    upscale_map,
    work_scale_for,
    work_size,
)

log = logging.getLogger(__name__)

# Median over the final maps (px): a standard last step of stereo matchers (SGM's 3x3); on the dev
# scenes it lowered bad-2 on all five sets (M2006 9.77 -> 9.54 %) and the flicker of correct
# pixels on the panning clip (0.33 -> 0.27 px).
FINAL_MEDIAN = 5
# Window radius of the colour-guided weighted median at depth edges after it (``edge_median.py``):
# on the dev scenes 3 lowered bad-2 on the four Middlebury sets (M2006 8.25 -> 7.92 %), left
# KITTI as it was and raised the views a little; wider windows round off thin structures.
EDGE_MEDIAN = 3
# The step (px) a window of the map must span for the edge median to work there (``min_step``).
EDGE_STEP = 2.0


def _to_tensor(img: np.ndarray, divisor: int) -> torch.Tensor:
    """``(H, W, 3)`` float32 -> ``(1, 3, Hp, Wp)`` clipped to [0, 1] (NaN as 0, as sgbm reads it),
    padded right/bottom by replication."""
    # fmax/fmin, not clip + nan_to_num: NaN -> 0 and +-inf -> 1/0 in two passes (1080p: 26 -> 10 ms)
    clipped = np.fmax(img, np.float32(0.0))
    np.fmin(clipped, np.float32(1.0), out=clipped)
    t = torch.from_numpy(clipped).permute(2, 0, 1)[None]
    h, w = t.shape[-2:]
    ph, pw = (-h) % divisor, (-w) % divisor
    return F.pad(t, (0, pw, 0, ph), mode="replicate") if ph or pw else t


def _network_inputs(
    img: np.ndarray, divisor: int, mean: torch.Tensor, std: torch.Tensor, dtype: torch.dtype
) -> tuple[torch.Tensor, torch.Tensor]:
    """``(_to_tensor(img, divisor), ((that - mean) / std)`` in ``dtype``, channels-last``)`` in one
    compiled pass (:mod:`.model.input_kernel`; the same values bit for bit): the padded ``[0, 1]``
    image the completion reads and the feature stem's input. ``dtype``: float32 or bfloat16."""
    from .model.input_kernel import input_kernel  # numba: compiled (or loaded from its cache) on first use

    h, w = img.shape[:2]
    hp, wp = h + (-h) % divisor, w + (-w) % divisor
    src = np.ascontiguousarray(img, dtype=np.float32)
    planes = torch.empty(1, 3, hp, wp, dtype=torch.float32)
    normed = torch.empty(1, hp, wp, 3, dtype=dtype)
    bf16 = dtype == torch.bfloat16
    out = kernel_array(normed)
    m, s = (t.detach().float().reshape(3).numpy() for t in (mean, std))

    def rows(y0: int, y1: int) -> None:
        input_kernel(src, m, s, bf16, y0, y1, planes[0].numpy(), out[0])

    split_rows(rows, hp, torch.get_num_threads())
    return planes, normed.permute(0, 3, 1, 2)


@register_backend("semidense")
class SemiDenseBackend:
    """Stage-1 model over any signed range ``[dmin, dmax]`` given at run time.

    ``tau``: reliability threshold (paper: 0.3 with the left-right check). ``lr_tol``: left-right
    tolerance in input px. ``bf16``: bfloat16 feature extraction (float32 correlation): ``True``,
    ``False`` or ``"auto"`` (where the CPU computes bf16: :mod:`.model.precision`); the folded
    inference copy runs in either.
    """

    name = "semidense"

    def __init__(
        self, weights: str = "semidense_v1", tau: float = 0.3, lr_tol: float = 1.0, bf16: bool | str = "auto"
    ) -> None:
        if not 0.0 <= tau < 1.0:
            raise ValueError(f"tau must be in [0, 1), got {tau}")
        state, card = load_weights(weights)
        self.net = SemiDenseNet(**card["config"])
        self.net.load_state_dict(state)
        self.net.eval()
        self.bf16 = resolve_bf16(bf16, torch.device("cpu"))
        self.net.freeze_for_inference(inference_dtype(self.bf16))
        self.tau, self.lr_tol = tau, lr_tol
        self.version = f"{weights}@{card['sha256'][:12]}"

    def estimate_raw(self, pair: StereoPair, drange: DisparityRange) -> dict[str, np.ndarray]:
        """Input-scale ``(H, W)`` maps: ``d_left``, ``d_right`` (px), ``r_left``, ``r_right``,
        ``valid_left``, ``valid_right`` (semi-dense masks) before any filling."""
        drange.check_fits(pair.width)
        h, w = pair.height, pair.width
        div = self.net.divisor
        left, right = _to_tensor(pair.left, div), _to_tensor(pair.right, div)
        kmin, kmax = candidate_range(drange.dmin, drange.dmax)
        reg_l, reg_r = self.net.infer(
            left, right, kmin, kmax, valid_width=math.ceil(w / 4), bf16=self.bf16, fused=True
        )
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


def resolve_device(device: str) -> torch.device:
    """``cpu``, ``cuda`` or ``auto`` (cuda when available) -> a torch device; clear error otherwise."""
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if device == "cuda" and not torch.cuda.is_available():
        raise S2VError("--device cuda was asked for but this torch build sees no CUDA GPU; use --device cpu")
    if device not in ("cpu", "cuda"):
        raise S2VError(f"device must be cpu, cuda or auto, got {device!r}")
    return torch.device(device)


# Range narrowing (LearnedBackend ``narrow_range``): the candidates a second correlation pass keeps.
SUPPORT_MIN_COUNT = 4  # semi-dense values a candidate needs to count as part of the scene ...
SUPPORT_MIN_SHARE = 1e-3  # ... or this share of them, whichever is larger (0.05 % let Cones'
# clusters of wrong but left-right consistent matches at -150 px count at -192..192)
SUPPORT_MARGIN = 3  # candidates kept beyond the supported ones (feature px: 12 input px)
SUPPORT_QUANTUM = 4  # the narrowed ends are multiples of this (the same ends for nearby supports)
SUPPORT_MIN_VALUES = 64  # fewer semi-dense values than this: no evidence, the range stays


def support_range(
    values: torch.Tensor, kmin: int, kmax: int, margin: int = SUPPORT_MARGIN, quantum: int = SUPPORT_QUANTUM
) -> tuple[int, int]:
    """Feature-scale candidates ``[lo, hi]`` within ``[kmin, kmax]`` that the scene uses: from the
    lowest to the highest candidate holding at least ``max(SUPPORT_MIN_COUNT, SUPPORT_MIN_SHARE *
    n)`` of the ``n`` semi-dense ``values`` (feature px, left-right checked), widened by
    ``margin`` and rounded outwards to multiples of ``quantum``. Scattered wrong matches of a
    wide search range (a few at each far candidate) do not count; a small near object (tens of
    values at one depth) does. Too few values: ``(kmin, kmax)``."""
    v = values.flatten()
    v = v[torch.isfinite(v)]
    if v.numel() < SUPPORT_MIN_VALUES:
        return kmin, kmax
    counts = torch.bincount((v.round().clamp(kmin, kmax) - kmin).long(), minlength=kmax - kmin + 1)
    held = torch.nonzero(counts >= max(SUPPORT_MIN_COUNT, SUPPORT_MIN_SHARE * v.numel()))
    if held.numel() == 0:
        return kmin, kmax
    lo = int(held.min()) + kmin - margin
    hi = int(held.max()) + kmin + margin
    return max(kmin, math.floor(lo / quantum) * quantum), min(kmax, math.ceil(hi / quantum) * quantum)


def row_strips(height: int, max_rows: int, overlap: int) -> list[tuple[int, int]]:
    """Row ranges ``[y0, y1)`` of at most ``max_rows`` covering ``height`` with ``overlap`` rows
    shared by neighbours (full-width strips: a horizontal search never crosses a strip)."""
    if height <= max_rows:
        return [(0, height)]
    overlap = min(overlap, max_rows // 2)
    step = max_rows - overlap
    n = math.ceil((height - overlap) / step)
    starts = [round(i * (height - max_rows) / (n - 1)) for i in range(n)]
    return [(y, y + max_rows) for y in starts]


@register_backend("learned")
class LearnedBackend:
    """Semi-dense stage + completion/refinement (``FullNet``) over any signed range at run time.

    ``device``: ``cpu``, ``cuda`` or ``auto``. ``bf16``: the networks in bfloat16, ``True``,
    ``False`` or ``"auto"`` (where the hardware computes it, :mod:`.model.precision`; on the CPU
    the batch-norm-folded channels-last copies run in either). ``upsampling``: ``convex``
    (learned, the default), ``bilinear`` (to measure what the learned refinement is worth) or
    ``fill`` (no completion: the background-filled stage-1 map, to measure what stage 2 is worth).
    ``keep_semidense``: the pixels of the semi-dense map keep their stage-1 value and stage 2 only
    fills the holes (the paper lets it overrule them). ``refinement=False`` skips the local-cost
    refinement (evaluation). After the network, census hypothesis propagation (:mod:`.propagation`;
    ``propagation`` = rounds at half and at full resolution, ``(0, 0)`` = off) lets each pixel
    take stage 1's own value (thin near structures the completion smoothed away), then a
    neighbour's value, where its match fits better (fattened edges), then
    ``occlusion_fill``: pixels where the maps of the two views disagree by more than ``lr_tol``
    px, and speckles (connected regions under ``speckle_window`` px whose values differ from
    their surroundings by more than ``speckle_range`` px: isolated wrong matches), take the
    background fill of the others, as sgbm's do (the same speckle defaults). Last, a
    ``final_median`` median over both whole maps (0 or 1: none): it removes the isolated
    one-pixel choices of the propagation that flicker from frame to frame. Then, with
    ``edge_median`` = a window radius (0: off), the colour-guided weighted median at the maps'
    depth edges (:mod:`.edge_median`): the fattened or ragged rim of a near object moves onto
    its colour edge (dev bad-2 8.25 -> 7.92 % on Middlebury 2006), where a window spans more
    than ``edge_step`` px. Then the sub-pixel polish
    (:mod:`.subpixel`): ``subpixel`` a parabola fit of each value on its textured window,
    ``smooth`` the disparity sigma (px; 0: off) of a range-bilateral smoothing (dev bad-2 7.92 ->
    7.80 %, KITTI D1 2.18 -> 1.86, view3 35.50 -> 35.77 dB). The confidence is
    :func:`confidence_from_lr_torch` of the final maps. ``narrow_range``: after the
    correlation over the asked range, a second pass over the candidates the scene uses
    (:func:`support_range` of the left-right checked values), so that a search range far wider
    than the scene gives the maps of a tight one (dev, -192..192 against the datasets' ranges,
    mean per-sample |delta bad-2|: 0.50 / 0.12 / 0.11 / 0.07 / 0.19 pp on Middlebury 2006 /
    Cones / motorcycle / MiddEval3 / KITTI, against 0.33 / 0.65 / 0.01 / 0.15 / 0.43 for the
    chain before). ``block_matching``: the propagation first offers each pixel the value of a
    census block matching at half resolution over the scene's support, in steps of one
    full-resolution px (:func:`.propagation.block_match`, left-right checked, textured areas
    only): structures a few px wide that the 1/4-scale network never held (dev bad-2 8.84 ->
    8.25 % on Middlebury 2006). ``full_block_matching`` (opt-in, ``--model-option
    full_block_matching=true``): the same block matching at full resolution first (dev bad-2
    lower on all five sets, Middlebury 2006 8.25 -> 8.07 %, KITTI D1 2.19 -> 2.21; about 1.5 s
    more a 1080p frame). Frames above
    ``max_pixels`` run in full-width row strips with ``overlap`` shared rows (linear blend), so
    memory stays bounded at 4K. ``work_scale`` (0 < s <= 1) and ``work_pixels`` (a cap on the
    working frame's pixels, 0 = none; the ``fast`` preset: 960 x 540): the chain up to the medians
    runs on the frame resized to the smaller of the two (:mod:`.work_scale`), the edge median
    included, its maps come back to input px by nearest neighbour, then the sub-pixel polish runs
    at full resolution (a 1080p frame at 0.5: 0.73 s instead of 2.65 s; dev bad-2 of scenes halved
    13.0 % against 7.8 % on Middlebury 2006, sgbm halved 14.0 %). ``align_rows`` (default on):
    first, the right view's vertical misalignment is fitted and undone (:mod:`.vertical`; the
    right maps come back on its own pixels), per call or, after :meth:`fix_row_offset`, once for
    all (dev: MiddEval3 bad-2 7.68 -> 7.28 %, KITTI D1 1.86 -> 1.68; a right view 1 px down no
    longer doubles the error).
    """

    name = "learned"
    temporal_prior = True  # estimate_with_carry(): the previous frame's maps in, this frame's out

    def __init__(
        self,
        weights: str = "learned_v1",
        device: str = "auto",
        max_pixels: int = 2_400_000,
        overlap: int = 96,
        bf16: bool | str = "auto",
        upsampling: str = "convex",
        keep_semidense: bool = False,
        refinement: bool = True,
        occlusion_fill: bool = True,
        lr_tol: float = 1.0,
        propagation: tuple[int, int] = (3, 2),
        speckle_window: int = SPECKLE_WINDOW,
        speckle_range: float = SPECKLE_RANGE,
        final_median: int = FINAL_MEDIAN,
        narrow_range: bool = True,
        block_matching: bool = True,
        full_block_matching: bool = False,
        edge_median: int = EDGE_MEDIAN,
        edge_step: float = EDGE_STEP,
        subpixel: bool = True,
        smooth: float = SMOOTH_SIGMA,
        work_scale: float = 1.0,
        work_pixels: int = 0,
        align_rows: bool = True,
    ) -> None:
        self.rows = RowAlignment(align_rows)
        self._clock = StageClock()  # the last estimate's seconds per stage (``stage_seconds``)
        work_scale_for(64, 64, work_scale, work_pixels)  # checks both
        self.work_scale, self.work_pixels = float(work_scale), int(work_pixels)
        self.narrow_range, self.block_matching = narrow_range, block_matching
        if smooth < 0:
            raise ValueError(f"smooth must be a disparity sigma in px >= 0 (0: off), got {smooth}")
        self.subpixel, self.smooth = bool(subpixel), float(smooth)
        self.full_block_matching = full_block_matching
        if edge_median < 0:
            raise ValueError(f"edge_median must be a window radius >= 0, got {edge_median}")
        self.edge_median = int(edge_median)
        if edge_step < 0:
            raise ValueError(f"edge_step must be a step in px >= 0, got {edge_step}")
        self.edge_step = float(edge_step)
        if weights.endswith(".pt"):  # a training checkpoint (evaluation during training)
            ck = torch.load(weights, map_location="cpu", weights_only=False)
            state, card = (
                ck.get("ema", ck["model"]),  # the weight average where the run keeps one
                {"arch": ck.get("arch"), "config": ck["config"], "sha256": f"step{ck['step']:07d}"},
            )
        else:
            state, card = load_weights(weights)
        if card.get("arch") != "FullNet":
            raise S2VError(f"weights {weights!r} hold a {card.get('arch')} model, not the full model")
        from .model.full import FullNet

        self.device = resolve_device(device)
        self.net = FullNet(**card["config"])
        self.net.load_state_dict(state)
        self.net.eval().to(self.device)
        self.bf16 = resolve_bf16(bf16, self.device)
        log.debug("%s on %s in %s", weights, self.device, "bfloat16" if self.bf16 else "float32")
        if self.device.type == "cpu":  # the folded channels-last copies, in bf16 where it is native
            dtype = inference_dtype(self.bf16)
            self.net.stage1.freeze_for_inference(dtype)
            self.net.completion.freeze_for_inference(dtype)
        self.max_pixels, self.overlap = max_pixels, overlap
        if upsampling not in ("convex", "bilinear", "fill"):
            raise ValueError(f"upsampling must be 'convex', 'bilinear' or 'fill', got {upsampling!r}")
        self.net.completion.upsampling = upsampling
        self.net.completion.keep_semidense = keep_semidense
        self.net.completion.use_refine = refinement  # evaluation: the model without its refinement
        if lr_tol <= 0:
            raise ValueError(f"lr_tol must be > 0, got {lr_tol}")
        if len(propagation) != 2 or min(propagation) < 0:
            raise ValueError(
                f"propagation must be (half-resolution rounds, full-resolution rounds), got {propagation}"
            )
        self.occlusion_fill, self.lr_tol, self.propagation = occlusion_fill, lr_tol, propagation
        if speckle_window < 0 or speckle_range <= 0:
            raise ValueError(
                f"speckle_window must be >= 0 and speckle_range > 0, got {speckle_window}, {speckle_range}"
            )
        self.speckles = (int(speckle_window), float(speckle_range))
        check_median_ksize(final_median, "final_median")
        self.final_median = final_median
        self.version = f"{Path(weights).stem}@{card['sha256'][:12]}"

    def fix_row_offset(self, offset: RowOffset | None) -> None:
        """Undo ``offset`` (:mod:`.vertical`) on every later pair instead of fitting each (video:
        the pipeline fits the sampled frames once); ``None``: rows as they are."""
        self.rows.fix(offset)

    def _encode(
        self, left: np.ndarray, right: np.ndarray
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Both ``(h, W, 3)`` views as tensors padded to the net's divisor and their stage-1
        float32 features: ``(lt, rt, fl, fr)``; on the CPU the folded copy runs (``self.fused``)."""
        div = self.net.divisor
        s1 = self.net.stage1
        fused = self.fused
        if fused and s1._fast_dtype in (torch.float32, torch.bfloat16):  # the folded copy, on the CPU
            # both tensors of each view in one pass (the same values)
            (lt, xl), (rt, xr) = (
                _network_inputs(v, div, s1.mean, s1.std, s1._fast_dtype) for v in (left, right)
            )
            return lt, rt, s1._fast(xl).float(), s1._fast(xr).float()
        lt = _to_tensor(left, div).to(self.device)
        rt = _to_tensor(right, div).to(self.device)
        with torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.bf16 and not fused):
            fl = s1._extract_fused(lt) if fused else s1.extract(lt)
            fr = s1._extract_fused(rt) if fused else s1.extract(rt)
        return lt, rt, fl.float(), fr.float()

    @property
    def fused(self) -> bool:
        """Whether the inference copies (folded batch norm, channels-last; bf16 where it is
        native, else float32) run: on the CPU."""
        return self.device.type == "cpu"

    @torch.inference_mode()
    def _run(self, left: np.ndarray, right: np.ndarray, drange: DisparityRange) -> dict[str, torch.Tensor]:
        """One strip: ``(h, W, 3)`` images -> input-scale ``(h, W)`` tensors of both views."""
        h, w = left.shape[:2]
        fused = self.fused
        clock = self._clock
        with clock.stage("features"):
            lt, rt, fl, fr = self._encode(left, right)
        with clock.stage("correlation"):
            reg_l, reg_r, search = self._correlate(fl, fr, w, drange)
        with (
            clock.stage("completion"),
            torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.bf16 and not fused),
        ):
            out = self.net.complete(
                lt, rt, fl, fr, reg_l, reg_r, with_scales=False, fused=fused, consume=True
            )
            del lt, rt, fl, fr  # consumed (mirrored in place)
        with clock.stage("stage1_maps"):
            d_l = out.left.full.float()[0, :h, :w]
            # Mirrored back; the padding then sits on the right again, so the real columns come first.
            d_r = out.right_mirrored.full.float()[0].flip(-1)[:h, :w]
            up = {}
            for name, reg, m in (("left", reg_l, out.mask_left), ("right", reg_r, out.mask_right)):
                d, r = upsample_to_input(reg, h, w)
                up[f"r_{name}"] = r[0]
                up[f"seed_{name}"] = d[0].float()  # stage 1's own map: a propagation candidate
                m_up = F.interpolate(m[:, None].float(), scale_factor=4, mode="nearest")[0, 0, :h, :w]
                up[f"valid_{name}"] = m_up > 0.5
        up["search"] = torch.tensor(search)
        return {"d_left": d_l, "d_right": d_r, **up}

    def _correlate(
        self, fl: torch.Tensor, fr: torch.Tensor, w: int, drange: DisparityRange
    ) -> tuple[Regression, Regression, tuple[float, float]]:
        """Both views' stage-1 regressions over ``drange`` (narrowed to the scene's support,
        ``narrow_range``) and the input-px range the block-matching seeds search."""
        s1 = self.net.stage1
        kmin, kmax = candidate_range(drange.dmin, drange.dmax)
        valid_width = math.ceil(w / 4)  # feature columns of the real image (the rest is padding)
        reg_l, reg_r = s1.regress_features(fl, fr, kmin, kmax, valid_width)
        search = (drange.dmin, drange.dmax)  # input px: what the block-matching seeds search
        if self.narrow_range:  # a second pass over the candidates the scene uses
            ml, mr = semi_dense_masks(reg_l, reg_r, self.net.tau)
            values = torch.cat([reg_l.disp[ml], reg_r.disp[mr]])
            lo, hi = support_range(values, kmin, kmax)
            if (lo, hi) != (kmin, kmax):
                log.debug("candidates %d..%d narrowed to %d..%d (feature px)", kmin, kmax, lo, hi)
                reg_l, reg_r = s1.regress_features(fl, fr, lo, hi, valid_width)
            # The block matching searches the scene's own support (one candidate of margin, not
            # rounded), so that a tight and a wide search range give it the same candidates.
            lo, hi = support_range(values, kmin, kmax, margin=1, quantum=1)
            search = (max(drange.dmin, SCALE * lo), min(drange.dmax, SCALE * hi))
        return reg_l, reg_r, search

    def _strip(
        self,
        pair: StereoPair,
        y0: int,
        y1: int,
        drange: DisparityRange,
        margins: tuple[int, int],
        prior: TemporalPrior | None,
        polish: bool = True,
    ) -> dict[str, np.ndarray]:
        """Final input-scale maps of rows ``[y0, y1)``: network, propagation (with the ``prior``'s
        hysteresis; ``carry_*``: its maps), occlusion fill, median and confidence (the numpy arrays
        ``estimate`` blends)."""
        clock = self._clock
        run = self._run(pair.left[y0:y1], pair.right[y0:y1], drange)
        # The views' greys (5 ms a view at 1080p): the propagation's census and the sub-pixel fit
        # compare them.
        g_l, g_r = (channel_mean(v[y0:y1]) for v in (pair.left, pair.right))
        if any(self.propagation):  # local: a strip (96 shared rows) behaves as the whole frame
            with clock.stage("propagation"):
                strip_prior = None if prior is None else prior.rows(y0, y1)
                run["d_left"], run["d_right"] = self._propagate(run, g_l, g_r, margins, strip_prior)
        # What the next frame's prior is made of: the maps before the fill and the median, so
        # those run once on every frame's maps instead of again and again on held values.
        run["carry_left"], run["carry_right"] = run["d_left"], run["d_right"]
        if self.occlusion_fill:  # row-wise but for speckles, which the 96 shared rows cover
            with clock.stage("occlusion_fill"):
                run["d_left"], run["d_right"] = fill_inconsistent(
                    run["d_left"], run["d_right"], self.lr_tol, *self.speckles, margins=margins
                )
        if self.final_median > 1:  # local: the strips' shared rows cover it
            with clock.stage("median"):
                run["d_left"], run["d_right"] = (
                    median_torch(run[k], self.final_median) for k in ("d_left", "d_right")
                )
        if self.edge_median:  # local: the strips' shared rows cover its window
            with clock.stage("edge_median"):
                maps = edge_weighted_median_views(
                    run["d_left"].cpu().numpy(),
                    run["d_right"].cpu().numpy(),
                    pair.left[y0:y1],
                    pair.right[y0:y1],
                    self.edge_median,
                    min_step=self.edge_step,
                )
                run["d_left"], run["d_right"] = (torch.from_numpy(v).to(self.device) for v in maps)
        if polish and (self.subpixel or self.smooth):  # local (windows <= 9 px): shared rows cover them
            with clock.stage("polish"):
                run["d_left"], run["d_right"] = self._polish(
                    run["d_left"].cpu().numpy(), run["d_right"].cpu().numpy(), g_l, g_r
                )
        # The confidence describes the final maps: r times their left-right agreement.
        with clock.stage("confidence"):
            run["r_left"], run["r_right"] = confidence_from_lr_torch(
                run["d_left"], run["d_right"], run["r_left"], run["r_right"], self.lr_tol, margins
            )
        return {k: v.cpu().numpy() for k, v in run.items() if not k.startswith("seed_") and k != "search"}

    def _propagate(
        self,
        run: dict[str, torch.Tensor],
        g_l: np.ndarray,
        g_r: np.ndarray,
        margins: tuple[int, int],
        prior: TemporalPrior | None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Both maps of a strip's ``run`` after :func:`.propagation.propagate_views` (stage 1's
        maps as seeds, block matching over ``run["search"]``, the strip's ``prior``)."""
        d_l, d_r = (run[k].cpu().numpy() for k in ("d_left", "d_right"))
        seeds = None
        if "seed_left" in run:
            seeds = (run["seed_left"].cpu().numpy(), run["seed_right"].cpu().numpy())
        search = run.get("search") if self.block_matching else None
        d_l, d_r = propagate_views(
            g_l,
            g_r,
            d_l,
            d_r,
            *self.propagation,
            margins=margins,
            seeds=seeds,
            match_range=None if search is None else (float(search[0]), float(search[1])),
            prior=None if prior is None else prior.maps,
            full_match=self.full_block_matching and search is not None,
        )
        return torch.from_numpy(d_l).to(self.device), torch.from_numpy(d_r).to(self.device)

    def _polish(
        self, d_l: np.ndarray, d_r: np.ndarray, g_l: np.ndarray, g_r: np.ndarray
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Both ``(h, W)`` maps after the sub-pixel polish (:func:`.subpixel.polish_views`; the
        views' greys ``g_l``/``g_r``), as tensors on the backend's device."""
        d_l, d_r = polish_views(d_l, d_r, g_l, g_r, self.subpixel, self.smooth)
        return torch.from_numpy(d_l).to(self.device), torch.from_numpy(d_r).to(self.device)

    def estimate(
        self, pair: StereoPair, drange: DisparityRange, prior: TemporalPrior | None = None
    ) -> Disparity:
        """Both maps of ``pair`` over ``drange``. ``prior``: the previous frame's maps on this
        frame's pixels (:class:`~stereo2view.temporal_prior.PriorChain`, video only): each pixel
        keeps the prior's value unless its new one matches clearly better (needs propagation)."""
        return self.estimate_with_carry(pair, drange, prior)[0]

    def estimate_with_carry(
        self, pair: StereoPair, drange: DisparityRange, prior: TemporalPrior | None = None
    ) -> tuple[Disparity, TemporalPrior]:
        """:meth:`estimate`, and the maps the next frame's prior is made of (``PriorChain.update``):
        both maps after the propagation, before the occlusion fill and the median, on ``pair``'s
        pixels. :attr:`stage_seconds` then holds its seconds per stage."""
        drange.check_fits(pair.width)
        h, w = pair.height, pair.width
        if prior is not None and prior.shape != (h, w):
            raise ValueError(f"prior {prior.shape} does not match the pair {h}x{w}")
        self._clock.reset()
        with self._clock.stage("total"):
            result = self._estimate_aligned(pair, drange, prior)
        if log.isEnabledFor(logging.DEBUG):
            stages = ", ".join(f"{k} {v:.3f}" for k, v in self.stage_seconds.items())
            log.debug("%s stages (s): %s", self.name, stages)
        return result

    @property
    def stage_seconds(self) -> dict[str, float]:
        """Wall seconds per stage of the last :meth:`estimate` (summed over its row strips), and
        its ``total``: ``row_fit``, ``features``, ``correlation``, ``completion`` (refinement
        included), ``stage1_maps``, ``propagation``, ``occlusion_fill``, ``median``,
        ``edge_median``, ``polish``, ``confidence`` as they ran (the stages that did; ``sgbm-complete``:
        ``sgbm`` in place of ``correlation`` and ``stage1_maps``)."""
        return self._clock.seconds

    def _estimate_aligned(
        self, pair: StereoPair, drange: DisparityRange, prior: TemporalPrior | None
    ) -> tuple[Disparity, TemporalPrior]:
        """:meth:`estimate_with_carry` after the checks: the rows aligned (fitted here unless
        fixed), then the maps at the working size, back on ``pair``'s rows."""
        with self._clock.stage("row_fit"):
            offset = self.rows.offset_for(pair)
        if offset is not None:
            if prior is not None:
                prior = TemporalPrior(prior.left, move_rows([prior.right], offset, to_aligned=True)[0])
            disp, carry = self._estimate_scaled(align_right_view(pair, offset), drange, prior)
            carry_r = move_rows([carry.right], offset, to_aligned=False)[0]
            return right_maps_back(disp, offset), TemporalPrior(carry.left, carry_r)
        return self._estimate_scaled(pair, drange, prior)

    def _estimate_scaled(
        self, pair: StereoPair, drange: DisparityRange, prior: TemporalPrior | None
    ) -> tuple[Disparity, TemporalPrior]:
        """:meth:`estimate_with_carry` of a pair whose rows match: at the working size."""
        h, w = pair.height, pair.width
        hs, ws = work_size(h, w, work_scale_for(h, w, self.work_scale, self.work_pixels))
        if (hs, ws) == (h, w):
            return self._estimate_native(pair, drange, prior)
        # The chain to the edge median at the working size, the sub-pixel polish at full resolution.
        # Dev bad-2 of the scenes halved, against the edge median at full resolution too: lower on
        # 4 of 5 sets (Middlebury 2006 12.97 against 13.20 %; KITTI D1 2.71 against 2.65), the
        # same views (34.80 against 34.83 dB), a quarter of its time; with the polish at the
        # working size too, worse on all five (13.58 %).
        sx = ws / w
        small_prior = None if prior is None else downscale_prior(prior, hs, ws, sx)
        disp, carry = self._estimate_native(
            downscale_pair(pair, hs, ws), downscale_range(drange, sx), small_prior, polish=False
        )
        d_l, d_r = (upscale_map(m, h, w, sx) for m in (disp.left, disp.right))
        if self.subpixel or self.smooth:  # sub-pixel values of the full-resolution views
            with self._clock.stage("polish"):
                d_l, d_r = polish_views(
                    d_l, d_r, channel_mean(pair.left), channel_mean(pair.right), self.subpixel, self.smooth
                )
        up = Disparity(
            left=np.clip(d_l, drange.dmin, drange.dmax).astype(np.float32, copy=False),
            right=np.clip(d_r, drange.dmin, drange.dmax).astype(np.float32, copy=False),
            confidence=upscale_map(disp.confidence, h, w),
            valid=upscale_map(disp.valid, h, w),
            confidence_right=upscale_map(disp.confidence_right, h, w),
            valid_right=upscale_map(disp.valid_right, h, w),
            range=drange,
            backend=self.name,
            version=self.version,
        )
        return up, TemporalPrior(upscale_map(carry.left, h, w, sx), upscale_map(carry.right, h, w, sx))

    def _estimate_native(
        self, pair: StereoPair, drange: DisparityRange, prior: TemporalPrior | None, polish: bool = True
    ) -> tuple[Disparity, TemporalPrior]:
        """:meth:`estimate_with_carry` at ``pair``'s own resolution (in row strips above
        ``max_pixels``); ``polish=False``: without the sub-pixel polish."""
        h, w = pair.height, pair.width
        rows = max(64, self.max_pixels // max(w, 1))
        strips = row_strips(h, rows, self.overlap)
        # Flat margins of the whole frame (not per strip): matches there count as outside the view.
        margins = (flat_margin(pair.left, "right"), flat_margin(pair.right, "left"))
        out: dict[str, np.ndarray]
        if len(strips) == 1:  # the whole frame: its maps as they are, no blend buffers
            out = {
                k: v.astype(np.float32, copy=False)
                for k, v in self._strip(pair, 0, h, drange, margins, prior, polish).items()
            }
        else:
            acc: dict[str, np.ndarray] = {}
            weight = np.zeros((h, 1), np.float32)
            for y0, y1 in strips:
                wy = _strip_weights(y0, y1, h, min(self.overlap, rows // 2))[:, None]
                for k, v in self._strip(pair, y0, y1, drange, margins, prior, polish).items():
                    if k not in acc:
                        acc[k] = np.zeros((h, w), np.float32)
                    acc[k][y0:y1] += wy * v.astype(np.float32)
                weight[y0:y1] += wy
            out = {k: v / weight for k, v in acc.items()}
        lo, hi = drange.dmin, drange.dmax
        carry = TemporalPrior(out["carry_left"], out["carry_right"])
        disp = Disparity(
            left=np.clip(out["d_left"], lo, hi).astype(np.float32, copy=False),
            right=np.clip(out["d_right"], lo, hi).astype(np.float32, copy=False),
            confidence=out["r_left"].astype(np.float32, copy=False),
            valid=out["valid_left"] > 0.5,
            confidence_right=out["r_right"].astype(np.float32, copy=False),
            valid_right=out["valid_right"] > 0.5,
            range=drange,
            backend=self.name,
            version=self.version,
        )
        return disp, carry


def _strip_weights(y0: int, y1: int, height: int, overlap: int) -> np.ndarray:
    """Linear ramps over the ``overlap`` rows a strip shares with a neighbour, 1 elsewhere."""
    n = y1 - y0
    wgt = np.ones(n, np.float32)
    if overlap <= 0:
        return wgt
    ramp = (np.arange(overlap, dtype=np.float32) + 0.5) / overlap
    if y0 > 0:
        wgt[:overlap] = np.minimum(wgt[:overlap], ramp)
    if y1 < height:
        wgt[-overlap:] = np.minimum(wgt[-overlap:], ramp[::-1])
    return wgt

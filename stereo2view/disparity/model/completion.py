"""Stage 2 of the method: completion and refinement of the semi-dense map (paper Sec. 2.2).

Conventions: every map here is left-referenced, ``d = x_L - x_R``. A right-referenced problem
is handed in mirrored (``flip(right) / flip(left)``): the mirrored right view then plays the
left view and its disparities keep their sign. Stage-1 maps arrive at feature scale (1/4, in
feature px); outputs are in **input px** at 1/16, 1/8, 1/4, 1/2 and full resolution.

Range freedom: disparities enter the network normalised, ``x = (d - c) / s``, with ``c`` the
median and ``s`` a robust spread of the *semi-dense* values of that image (never the search
range). Shifting the right view by ``t`` px shifts ``c`` by ``t`` and leaves ``x`` unchanged, so
the output shifts by ``t``; widening the search range changes neither. Every output is the
background-filled semi-dense map plus a learned residual ``s * r``, so an untrained (zero)
residual head reproduces the filled map exactly.

Optional local-cost refinement (``refine > 0``): at full resolution the other view is sampled at
``x - d - o`` for offsets ``o`` of -R..R px around the current map; the luma errors and
the image, brought to 1/2, feed a small network whose residual (zero-initialised) corrects the
1/2-scale map before the convex upsampling. This brings in matching evidence finer than stage
1's 1/4-scale cost volume (the error-map refinement of iResNet / StereoDRNet). Only *relative*
quantities enter (the current map is a detached sampling position), so shift and range freedom
hold.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from ...threads import split_rows
from ..postprocess import bordering_valid, row_fill
from .features import ResBlock, conv_bn, fused_copy

SCALE = 4  # input px per feature px (stage 1)
MIN_SPREAD = 2.0  # feature px: the normalising spread of a near-flat scene
CLAMP = 6.0  # normalised inputs are clipped to +-CLAMP (outliers of stage 1)
UPWEIGHT_BANDS = 4  # row bands the convex weights are made in (memory: :meth:`CompletionNet._upweights`)
CONVEX_ROWS = 32  # 1/2-scale rows per band of the inference upsampling (cache: _upsample_banded)
REFINE_BANDS = 4  # row bands of the refinement's full-resolution input (memory: CompletionNet._refine)
REFINE_RADIUS = 2  # input px either side of the current match the refinement compares


def fill_background_torch(d: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Row-wise background fill of ``(B, h, w)`` maps: each invalid run takes the smaller (farther)
    of its two bordering valid values, one neighbour at the frame border; rows with no valid pixel
    take the image's median valid value (0 if none). Valid pixels are unchanged."""
    b, h, w = d.shape
    if d.device.type == "cpu" and d.dtype == torch.float32 and not d.requires_grad:
        # compiled, one pass each way along a row (same values; 1080p both views 76 -> 6 ms)
        filled = torch.from_numpy(
            row_fill(np.ascontiguousarray(d.detach().numpy()), np.ascontiguousarray(valid.numpy()))
        )
    else:
        left_idx, right_idx = _bordering_valid(valid)
        left_val = d.gather(-1, left_idx.clamp(0, w - 1))
        right_val = d.gather(-1, right_idx.clamp(max=w - 1))
        inf = torch.full_like(d, float("inf"))
        left_val = torch.where(left_idx >= 0, left_val, inf)
        right_val = torch.where(right_idx < w, right_val, inf)
        filled = torch.minimum(left_val, right_val)
    empty = torch.isinf(filled)
    if empty.any():  # rows without a valid pixel (rare: the median costs more than the fill)
        centre, _ = robust_stats(d, valid)
        filled = torch.where(empty, centre.view(b, 1, 1).expand_as(d), filled)
    return torch.where(valid, d, filled)


def _bordering_valid(valid: torch.Tensor, via_numpy: bool | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Per pixel of ``(B, h, w)`` masks, the column of the nearest valid pixel at or left of it
    (-1 if none) and at or right of it (``w`` if none), int64. ``via_numpy`` (default: on the
    CPU): numpy's running max/min, several times faster than torch's ``cummax``, same result."""
    w = valid.shape[-1]
    if via_numpy if via_numpy is not None else valid.device.type == "cpu":
        left, right = bordering_valid(valid.numpy())  # int64; the right one a reversed view
        return torch.from_numpy(left), torch.from_numpy(np.ascontiguousarray(right))
    cols_t = torch.arange(w, device=valid.device).expand(valid.shape)
    left_t = torch.where(valid, cols_t, -1).cummax(-1).values
    right_t = torch.where(valid, cols_t, w).flip(-1).cummin(-1).values.flip(-1)
    return left_t, right_t


def robust_stats(d: torch.Tensor, valid: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-image ``(centre, spread)``, each ``(B,)``: median and (q90 - q10) of the valid values of
    ``(B, h, w)`` maps (feature px), the spread at least :data:`MIN_SPREAD`. No valid pixel: 0 and
    the minimum spread."""
    b = d.shape[0]
    centres, spreads = [], []
    for i in range(b):
        v = d[i][valid[i]]
        if v.numel() < 8:
            centres.append(d.new_zeros(()))
            spreads.append(d.new_tensor(MIN_SPREAD))
            continue
        if v.numel() > 65536:  # a strided subsample is plenty for three quantiles
            v = v[:: v.numel() // 65536]
        q = quantiles(v.float(), v.new_tensor([0.1, 0.5, 0.9]).float())
        centres.append(q[1].to(d.dtype))
        spreads.append((q[2] - q[0]).clamp_min(MIN_SPREAD).to(d.dtype))
    return torch.stack(centres), torch.stack(spreads)


def quantiles(v: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
    """``torch.quantile(v, q)`` (linear interpolation) of a 1-D float tensor without NaN, bit for
    bit, by selection instead of a sort: torch's own steps (ranks ``q (n - 1)`` in ``q``'s dtype,
    the samples below and above each, ``lerp``), the samples found by ``kthvalue`` (65,536
    values, three quantiles: 9 -> 4 ms)."""
    if v.dim() != 1 or v.numel() == 0:
        raise ValueError(f"need a non-empty 1-D tensor, got shape {tuple(v.shape)}")
    ranks = q * torch.tensor(v.numel() - 1, dtype=torch.long, device=v.device)
    below = ranks.to(torch.long)
    weights = ranks - below
    above = ranks.ceil().to(torch.long)
    picked = {i: torch.kthvalue(v, i + 1).values for i in {*below.tolist(), *above.tolist()}}
    low = torch.stack([picked[i] for i in below.tolist()])
    high = torch.stack([picked[i] for i in above.tolist()])
    return low.lerp_(high, weights)


@dataclass
class CompletionInputs:
    """Stage-1 outputs for one (left-referenced) view, all at feature scale ``(B, h, w)``.

    ``d_init`` and ``semi`` in feature px; ``mask`` bool (the semi-dense mask); ``reliability`` in
    [0, 1]; ``features`` ``(B, C, h, w)`` the stage-1 left features; ``image`` ``(B, 3, H, W)`` RGB in
    [0, 1] at input resolution, ``H = 4h``, ``W = 4w``.
    """

    d_init: torch.Tensor
    mask: torch.Tensor
    reliability: torch.Tensor
    features: torch.Tensor
    image: torch.Tensor
    other: torch.Tensor | None = None  # (B, 3, H, W) the other view, same frame as ``image``


@dataclass
class CompletionOutputs:
    """Disparities in input px, left-referenced: ``full`` ``(B, H, W)`` and the coarser training
    outputs ``scales`` (1/16, 1/8, 1/4, 1/2 resolution, coarse to fine, each ``(B, h_s, w_s)``)."""

    full: torch.Tensor
    scales: list[torch.Tensor]


def _row_bands(h: int, count: int, multiple: int = 1) -> list[tuple[int, int]]:
    """``[y0, y1)`` bands covering ``h`` rows, at most ``count``, each starting at a multiple of
    ``multiple``."""
    step = multiple * -(-h // (multiple * count))
    return [(y0, min(h, y0 + step)) for y0 in range(0, h, step)]


def _up2(x: torch.Tensor) -> torch.Tensor:
    return F.interpolate(x, scale_factor=2, mode="bilinear", align_corners=False)


def _copy_to_nchw(dst: torch.Tensor, src: torch.Tensor, block: int = 4096) -> None:
    """``dst[...] = src`` for an NCHW ``dst`` (rows of a contiguous tensor); a channels-last
    ``src`` is moved as 2-D transposes of ``block`` pixels at a time, which stay in cache (3x
    faster than torch's one whole-band layout change, 36 channels at 1080p)."""
    if src.is_contiguous() or not src.is_contiguous(memory_format=torch.channels_last):
        dst.copy_(src)
        return
    c = src.shape[1]
    for i in range(src.shape[0]):
        pixels = src[i].permute(1, 2, 0).reshape(-1, c)  # (rows * W, C): a view, no copy
        planes = dst[i].view(c, -1)
        for j in range(0, pixels.shape[0], block):
            planes[:, j : j + block].copy_(pixels[j : j + block].t())


class _Decoder(nn.Module):
    engine = "auto"  # set by CompletionNet.engine

    def __init__(self, cin: int, cskip: int, cout: int, res: bool = True) -> None:
        super().__init__()
        self.reduce = conv_bn(cin, cout, k=1)
        self.fuse = nn.Sequential(conv_bn(cout + cskip, cout), *([ResBlock(cout)] if res else []))
        self.head = nn.Conv2d(cout, 1, 3, 1, 1)
        nn.init.zeros_(self.head.weight)
        nn.init.zeros_(self.head.bias)  # type: ignore[arg-type]

    def forward(self, x: torch.Tensor, skip: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        r = self.reduce(x)
        if self.engine == "auto" and _up2_cat_applies(r, skip):  # one pass, no upsampled tensor
            x = _up2_cat_compiled(r, skip)
        else:
            up = F.interpolate(r, size=skip.shape[-2:], mode="bilinear", align_corners=False)
            x = torch.cat([up, skip], 1)
            del up  # freed before the fusion runs (1/2 scale, 1080p: 33 MB)
        del r
        x = self.fuse(x)
        return x, self.head(x)


UP2_CAT_MIN_PIXELS = 1 << 16  # smaller decoder steps: torch's is as fast (1080p: 1/2 and 1/4 compile)


def _up2_cat_applies(r: torch.Tensor, skip: torch.Tensor) -> bool:
    """Whether :func:`_up2_cat_compiled` computes this decoder step: inference on the CPU, both
    channels-last in float32 or bf16 (the inference copy), the skip twice the size and at least
    ``UP2_CAT_MIN_PIXELS`` (1080p, bf16, one view: 15 -> 8.4 ms at 1/2 scale, 5.3 -> 3.7 at 1/4;
    at 1/16 the kernel's fixed cost loses, 0.44 -> 0.76)."""
    cl = torch.channels_last
    return (
        skip.shape[-2] * skip.shape[-1] >= UP2_CAT_MIN_PIXELS
        and not torch.is_grad_enabled()
        and r.device.type == "cpu"
        and r.dtype == skip.dtype
        and r.dtype in (torch.float32, torch.bfloat16)
        and r.is_contiguous(memory_format=cl)
        and skip.is_contiguous(memory_format=cl)
        and tuple(skip.shape[-2:]) == (2 * r.shape[-2], 2 * r.shape[-1])
    )


def kernel_array(t: torch.Tensor) -> np.ndarray:
    """A CPU tensor as the array a compiled kernel reads or writes in place: bf16 as its bit
    patterns (uint16), other dtypes as they are."""
    return t.view(torch.int16).numpy().view(np.uint16) if t.dtype == torch.bfloat16 else t.numpy()


def _up2_cat_compiled(r: torch.Tensor, skip: torch.Tensor) -> torch.Tensor:
    """``cat([interpolate(r, scale_factor=2, bilinear), skip], 1)`` by
    :func:`.completion_kernel.up2_cat_kernel`, channels-last in ``r``'s dtype."""
    from .completion_kernel import up2_cat_kernel  # numba: compiled or cached on first use

    b, c, h, w = r.shape
    bf16 = r.dtype == torch.bfloat16
    out = torch.empty(b, 2 * h, 2 * w, c + skip.shape[1], dtype=r.dtype)
    src, sk, dst = (kernel_array(t) for t in (r.permute(0, 2, 3, 1), skip.permute(0, 2, 3, 1), out))
    for i in range(b):

        def rows(y0: int, y1: int, i: int = i) -> None:
            up2_cat_kernel(src[i], sk[i], bf16, y0, y1, dst[i])

        split_rows(rows, 2 * h, torch.get_num_threads())
    return out.permute(0, 3, 1, 2)


class CompletionNet(nn.Module):
    """Encoder-decoder from 1/4 down to 1/32 and back up to 1/2, then learned convex upsampling
    to full resolution (the refinement step; RAFT-style 3x3 convex combination weights predicted
    at 1/2 scale from image-guided features).

    Inputs per pixel at 1/4: normalised ``d_init``, filled semi-dense map, semi-dense map x mask,
    mask, reliability, the stage-1 features (detached) and the left image averaged to 1/4; the
    1/2 decoder also sees the left image at 1/2.

    ``refine`` > 0 adds the local-cost refinement at 1/2 (that many channels); the inputs then
    need ``other``, the other view (for a left-referenced problem the right image).
    """

    mean: torch.Tensor
    std: torch.Tensor
    _fast: CompletionNet
    channels_last = False  # True on the folded inference copy (:func:`.features.fused_copy`)

    def __init__(
        self,
        feat_dim: int = 32,
        c4: int = 32,
        c8: int = 48,
        c16: int = 64,
        c32: int = 96,
        c2: int = 16,
        refine: int = 0,
    ) -> None:
        super().__init__()
        self.upsampling = "convex"  # or "bilinear" / "fill" (evaluation only)
        self.keep_semidense = False  # True: semi-dense pixels keep their stage-1 value
        self.use_refine = True  # False: skip the refinement (evaluation: what it is worth)
        self._engine = "auto"  # on the inference copy (_fast): "torch" runs it without the compiled kernels
        self.refine = refine
        self.config = {"feat_dim": feat_dim, "c4": c4, "c8": c8, "c16": c16, "c32": c32, "c2": c2}
        self.enc4 = nn.Sequential(conv_bn(feat_dim + 8, c4), ResBlock(c4))
        self.enc8 = nn.Sequential(conv_bn(c4, c8, stride=2), ResBlock(c8))
        self.enc16 = nn.Sequential(conv_bn(c8, c16, stride=2), ResBlock(c16))
        self.enc32 = nn.Sequential(conv_bn(c16, c32, stride=2), ResBlock(c32), ResBlock(c32))
        self.head32 = nn.Conv2d(c32, 1, 3, 1, 1)
        self.dec16 = _Decoder(c32, c16, c16)
        self.dec8 = _Decoder(c16, c8, c8)
        self.dec4 = _Decoder(c8, c4, c4, res=False)  # the fine levels stay light: 1080p on a CPU
        self.img2 = nn.Sequential(nn.PixelUnshuffle(2), conv_bn(12, 16))
        self.dec2 = _Decoder(c4, 16, c2, res=False)
        self.upmask = nn.Conv2d(c2, 9 * 4, 3, 1, 1)  # convex weights for the 2x2 children
        for m in (self.head32, self.upmask):
            nn.init.zeros_(m.weight)
            nn.init.zeros_(m.bias)  # type: ignore[arg-type]
        with torch.no_grad():  # start as a nearest-neighbour upsample (centre parent dominates)
            self.upmask.bias.view(9, 4)[4] = 8.0  # type: ignore[union-attr]
        if refine:  # registered last: checkpoints without it load with only these keys missing
            self.config["refine"] = refine
            n_in = 4 * (2 * REFINE_RADIUS + 1 + 3)  # error planes + image, unshuffled to 1/2
            self.ref_feat = nn.Sequential(nn.PixelUnshuffle(2), conv_bn(n_in, refine, k=1))
            self.ref_net = nn.Sequential(conv_bn(refine + c2, refine), conv_bn(refine, refine))
            self.ref_head = nn.Conv2d(refine, 1, 3, 1, 1)
            nn.init.zeros_(self.ref_head.weight)
            nn.init.zeros_(self.ref_head.bias)  # type: ignore[arg-type]
        self.register_buffer("mean", torch.tensor((0.485, 0.456, 0.406)).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor((0.229, 0.224, 0.225)).view(1, 3, 1, 1), persistent=False)

    @property
    def divisor(self) -> int:
        return 32  # the coarsest level is 1/32 of the input

    @property
    def engine(self) -> str:
        """``"auto"``: the inference copy runs the compiled kernels on the CPU
        (:mod:`.completion_kernel`); ``"torch"``: their torch references (set it on ``_fast``)."""
        return self._engine

    @engine.setter
    def engine(self, value: str) -> None:
        if value not in ("auto", "torch"):
            raise ValueError(f"engine must be 'auto' or 'torch', got {value!r}")
        self._engine = value
        for dec in (self.dec16, self.dec8, self.dec4, self.dec2):
            dec.engine = value

    def refine_parameters(self) -> list[nn.Parameter]:
        """The refinement's parameters (empty without it): trainers give them their own group."""
        if not self.refine:
            return []
        return [*self.ref_feat.parameters(), *self.ref_net.parameters(), *self.ref_head.parameters()]

    def freeze_for_inference(self, dtype: torch.dtype = torch.bfloat16) -> None:
        """Build the ``dtype``, channels-last, batch-norm-folded copy that ``forward(fused=True)``
        runs (:func:`.features.fused_copy`); call again after changing the weights."""
        self.__dict__.pop("_fast", None)  # not copied into the new copy
        # Held outside the module tree: not in state_dict(), not copied by a later freeze.
        # The refinement's first layer is read as (conv, bn, act) by ``_refine``: not fused.
        object.__setattr__(self, "_fast", fused_copy(self, dtype, keep=("ref_feat",)))

    def _body(self, stack: list[torch.Tensor], img: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """The learned layers: residuals at 1/32 .. 1/2 (float32) and the 1/2-scale features (the
        body's dtype). ``stack``: a one-item list with the 1/4-scale input stack, emptied here so
        that the stack (and its channels-last copy) is freed once the first layer has read it."""
        dt = self.head32.weight.dtype

        def layout(t: torch.Tensor) -> torch.Tensor:  # the fused copy: its dtype, channels-last in
            return t.to(dt).contiguous(memory_format=torch.channels_last) if self.channels_last else t

        e4 = self.enc4(layout(stack.pop()))
        e8 = self.enc8(e4)
        e16 = self.enc16(e8)
        e32 = self.enc32(e16)
        r32 = self.head32(e32)
        x16, r16 = self.dec16(e32, e16)
        x8, r8 = self.dec8(x16, e8)
        x4, r4 = self.dec4(x8, e4)
        del e4, e8, e16, e32, x8, x16  # not held through the 1/2-scale decoder
        x2, r2 = self.dec2(x4, self.img2(layout(img)))  # img's channels-last copy: only for img2
        outs = tuple(
            t.to(torch.float32, memory_format=torch.contiguous_format) for t in (r32, r16, r8, r4, r2)
        )
        return (*outs, x2)  # the 1/2-scale features stay as they are (the refinement, the weights)

    def _upweights(self, x2: torch.Tensor) -> torch.Tensor:
        """The convex upsampling's weights from the 1/2-scale features, as float32 NCHW (the
        upsampling is twice as fast on that layout); made after the refinement, so that they and
        its full-resolution temporaries are not held at once (1080p: 75 MB). Made in bands of rows
        (each with the rows its 3x3 window reads), each band converted into the output, so that
        the layout change needs no second full-size copy."""
        conv = self.upmask
        b, _, h, w = x2.shape
        out = torch.empty(b, conv.out_channels, h, w, dtype=torch.float32, device=x2.device)
        halo = conv.kernel_size[0] // 2  # rows a window reads beyond its own (padding 1: "same")
        for y0, y1 in _row_bands(h, UPWEIGHT_BANDS):
            a = max(0, y0 - halo)
            band = conv(x2[:, :, a : min(h, y1 + halo)])  # its own border rows read zeros: dropped
            _copy_to_nchw(out[:, :, y0:y1], band[:, :, y0 - a : y1 - a])
        return out

    def _refine(
        self, img: torch.Tensor, other: torch.Tensor, d_half: torch.Tensor, x2: torch.Tensor
    ) -> torch.Tensor:
        """Residual (half-res px, ``(B, 1, h2, w2)``) of ``d_half`` (the current map in half-res
        px) from full-resolution warp errors of the other view; ``img``/``other`` normalised RGB."""
        dt = self.ref_head.weight.dtype
        with torch.no_grad():  # inputs only: the sampling position is detached, the images are data
            d_full = F.interpolate(d_half.float(), scale_factor=2, mode="bilinear", align_corners=False) * 2
        block: nn.Sequential = self.ref_feat[1]  # type: ignore[assignment]  # conv, bn, act
        conv: nn.Conv2d = block[0]  # type: ignore[assignment]
        if self._compiled(d_full):  # the same next-layer input in one pass, no full-resolution temporaries
            act: nn.LeakyReLU = block[2]  # type: ignore[assignment]
            x = _refine_input_compiled(img, other, d_full, conv, float(act.negative_slope), x2.to(dt))
            return self._refine_rest(x)
        # PixelUnshuffle(2) + 1x1 conv == one stride-2 2x2 conv (channel c*4 + 2i + j of the
        # unshuffled input is pixel (i, j) of channel c): run it per input, in float32, so that no
        # full-resolution concatenation or layout change is made; in bands of rows (an even
        # number each: the 2x2 windows do not cross them), so that the warp errors and the
        # convolution's own copies of its full-resolution input exist a band at a time.
        wgt = conv.weight.float().view(conv.out_channels, -1, 2, 2)
        n_err = 2 * REFINE_RADIUS + 1
        b, _, h, w = d_full.shape
        luma = img.float().mean(1, keepdim=True), other.float().mean(1, keepdim=True)
        # Each band goes into the layer's input in its dtype and layout at once (one copy, not
        # three: the same values, the bias added to each band as it was to the whole).
        fmt = torch.channels_last if self.channels_last else torch.contiguous_format
        shape = (b, conv.out_channels, h // 2, w // 2)
        y = torch.empty(shape, dtype=dt, device=d_full.device).contiguous(memory_format=fmt)
        bias = None if conv.bias is None else conv.bias.float().view(1, -1, 1, 1)  # the fused copy's
        for y0, y1 in _row_bands(h, REFINE_BANDS, multiple=2):
            with torch.no_grad():
                ref, oth, d = luma[0][..., y0:y1, :], luma[1][..., y0:y1, :], d_full[..., y0:y1, :]
                err = warp_errors(ref, oth, d, REFINE_RADIUS)
            band = F.conv2d(err, wgt[:, :n_err], stride=2)
            del err, ref, oth, d  # views of the full-resolution maps: freed with them below
            band += F.conv2d(img[..., y0:y1, :].float(), wgt[:, n_err:], stride=2)
            if bias is not None:  # batch norm folded into the conv
                band += bias
            y[:, :, y0 // 2 : y1 // 2] = band
        del luma, d_full, band
        x = torch.cat([block[1:](y), x2.to(dt)], 1)
        del y
        return self._refine_rest(x)

    def _refine_rest(self, x: torch.Tensor) -> torch.Tensor:
        """The refinement's layers after the first, on ``x``: its activated output and the
        1/2-scale features, concatenated."""
        for layer in self.ref_net:  # each layer's input freed once it has run (1080p: 33-67 MB)
            x = layer(x)
        return self.ref_head(x).float()

    def _compiled(self, t: torch.Tensor) -> bool:
        """Whether the compiled kernels (:mod:`.completion_kernel`) serve this call: the inference
        copy (``freeze_for_inference``) on the CPU without gradients, unless ``engine`` is
        ``"torch"``."""
        inference = self.channels_last and t.device.type == "cpu" and not torch.is_grad_enabled()
        return inference and self._engine == "auto"

    def _upsample_banded(self, x: torch.Tensor, x2: torch.Tensor) -> torch.Tensor:
        """Inference: ``convex_upsample2(x, self._upweights(x2))`` a band of ``CONVEX_ROWS`` rows
        at a time: each band's weights are made, laid out and used while they are in cache (the
        same values; 1080p: about half the time) and the 36-channel weights never exist whole."""
        conv = self.upmask
        b, _, h, w = x2.shape
        out = torch.empty(b, 1, 2 * h, 2 * w, dtype=torch.float32, device=x.device)
        padded = F.pad(x.float(), (1, 1, 1, 1), mode="replicate")
        halo = conv.kernel_size[0] // 2
        for y0 in range(0, h, CONVEX_ROWS):
            y1 = min(h, y0 + CONVEX_ROWS)
            a = max(0, y0 - halo)
            band = conv(x2[:, :, a : min(h, y1 + halo)])  # its own border rows read zeros: dropped
            wts = torch.empty(b, conv.out_channels, y1 - y0, w, dtype=torch.float32, device=x.device)
            _copy_to_nchw(wts, band[:, :, y0 - a : y1 - a])
            out[:, :, 2 * y0 : 2 * y1] = _convex_softmax(padded[:, :, y0 : y1 + 2], wts)
        return out

    def forward(
        self, inp: CompletionInputs, with_scales: bool = False, fused: bool = False
    ) -> CompletionOutputs:
        """Completed maps of ``inp``; ``fused`` runs the copy from :meth:`freeze_for_inference`."""
        d_init, mask = inp.d_init, inp.mask
        b, h, w = d_init.shape
        if inp.image.shape[-2:] != (SCALE * h, SCALE * w):
            raise ValueError(f"image {tuple(inp.image.shape)} does not match the 1/4-scale maps {h}x{w}")
        centre, spread = robust_stats(d_init, mask)
        c, s = centre.view(b, 1, 1), spread.view(b, 1, 1)
        filled = fill_background_torch(d_init, mask)

        def norm(x: torch.Tensor) -> torch.Tensor:
            return ((x - c) / s).clamp(-CLAMP, CLAMP)

        img = (inp.image - self.mean).div_(self.std)
        # The filled map the outputs start from is not clipped (a near object far from the centre
        # must keep its value); only the network's inputs are.
        base4 = ((filled - c) / s).unsqueeze(1)  # (B, 1, h, w), normalised
        x = torch.cat(
            [
                base4.clamp(-CLAMP, CLAMP),
                norm(d_init).unsqueeze(1),
                (norm(d_init) * mask).unsqueeze(1),
                mask.unsqueeze(1).to(d_init.dtype),
                inp.reliability.unsqueeze(1),
                inp.features.detach(),
                F.avg_pool2d(img, SCALE),
            ],
            1,
        )  # (B, feat_dim + 8, h, w)
        body = self._fast if fused else self
        stack = [x]
        del x  # the body frees it after its first layer
        r32, r16, r8, r4, r2, x2 = body._body(stack, img)
        base2 = _up2(base4)
        out2 = base2 + r2  # (B, 1, 2h, 2w), normalised
        if self.refine and self.use_refine and self.upsampling != "fill":
            if inp.other is None or inp.other.shape != inp.image.shape:
                raise ValueError("the refinement needs the other view, shaped like the image")
            c4, s4 = c.unsqueeze(1), s.unsqueeze(1)
            d_half = (out2 * s4 + c4) * (SCALE / 2)  # half-res px
            r_half = body._refine(img, (inp.other - self.mean).div_(self.std), d_half, x2)
            out2 = out2 + r_half * (2 / SCALE) / s4
        if self.upsampling == "convex" and not torch.is_grad_enabled():
            full = body._upsample_banded(out2, x2)
        elif self.upsampling == "convex":
            full = convex_upsample2(out2, body._upweights(x2))  # (B, 1, 4h, 4w), normalised
        elif self.upsampling == "bilinear":  # the plain alternative: what the learned upsampling is worth
            full = _up2(out2)
        else:  # "fill": no learned residual at all, the filled stage-1 map (what stage 2 is worth)
            full = _up2(base2)
        if self.keep_semidense:  # stage 2 only fills the holes of the semi-dense map
            keep = F.interpolate(mask[:, None].float(), scale_factor=SCALE, mode="nearest") > 0.5
            full = torch.where(keep, _up2(base2), full)

        def to_px(xn: torch.Tensor) -> torch.Tensor:  # (B, 1, h_s, w_s) normalised -> (B, h_s, w_s) px
            return (xn[:, 0] * s + c) * SCALE

        outs = []
        if with_scales:
            for r, k in ((r32, 8), (r16, 4), (r8, 2)):
                outs.append(to_px(F.avg_pool2d(base4, k, ceil_mode=True) + r))
            outs.append(to_px(base4 + r4))
            outs.append(to_px(out2))
        return CompletionOutputs(full=to_px(full), scales=outs)


def _refine_input_compiled(
    img: torch.Tensor,
    other: torch.Tensor,
    d_full: torch.Tensor,
    conv: nn.Conv2d,
    slope: float,
    x2: torch.Tensor,
) -> torch.Tensor:
    """The input of the refinement's second layer, ``cat([leaky_relu(conv(errors, image)), x2])``,
    by :func:`.completion_kernel.refine_input_kernel` (``conv``: the stride-2 2x2 convolution over
    the warp errors and the image, bias included; ``slope``: its activation's): ``(B, C + S, H/2,
    W/2)`` in ``x2``'s dtype (float32 or bf16), channels-last. ``img``/``other`` ``(B, 3, H, W)``
    normalised, ``d_full`` ``(B, 1, H, W)`` px, ``x2`` ``(B, S, H/2, W/2)``."""
    from .completion_kernel import refine_input_kernel  # numba: compiled or cached on first use

    b, _, h, w = img.shape
    c_out = conv.out_channels
    if x2.dtype not in (torch.float32, torch.bfloat16) or x2.shape[-2:] != (h // 2, w // 2):
        raise ValueError(f"x2 {tuple(x2.shape)} {x2.dtype} does not fit the refinement at {h}x{w}")
    wt = conv.weight.float().view(c_out, -1, 2, 2).permute(1, 2, 3, 0).reshape(-1, c_out).contiguous().numpy()
    bias = np.zeros(c_out, np.float32) if conv.bias is None else conv.bias.float().contiguous().numpy()
    im, ot = (t.float().contiguous().numpy() for t in (img, other))
    dd = d_full[:, 0].float().contiguous().numpy()
    bf16 = x2.dtype == torch.bfloat16
    # (B, h2, w2, S) views of x2 and of the output (channels-last); bf16 as its bit patterns
    skip = x2.permute(0, 2, 3, 1).contiguous()
    out = torch.empty(b, h // 2, w // 2, c_out + x2.shape[1], dtype=x2.dtype)
    skip_np, out_np = kernel_array(skip), kernel_array(out)
    for i in range(b):

        def rows(y0: int, y1: int, i: int = i) -> None:
            refine_input_kernel(
                im[i], ot[i], dd[i], wt, bias, REFINE_RADIUS, slope, skip_np[i], bf16, y0, y1, out_np[i]
            )

        split_rows(rows, h // 2, torch.get_num_threads())
    return out.permute(0, 3, 1, 2)


def warp_errors(ref: torch.Tensor, other: torch.Tensor, d: torch.Tensor, radius: int) -> torch.Tensor:
    """Photometric errors ``(B, 2R+1, H, W)`` of the reference image against the other view around
    the match ``x - d``: ``other`` is warped once to the reference (linear in x), then plane
    ``o + R`` is the channel-mean ``|ref(x) - warped(x - o)|`` (``= other(x - d - o)`` where ``d``
    is locally constant). ``ref``/``other`` ``(B, C, H, W)``, ``d`` ``(B, 1, H, W)`` in px of this
    grid, ``d = x_ref - x_other``; a match outside the frame reads zero."""
    b, c, h, w = ref.shape
    # Full-resolution temporaries are dropped as soon as they are used (1080p: 8-16 MB each).
    pos = torch.arange(w, device=ref.device, dtype=d.dtype).view(1, 1, 1, w) - d + 1  # +1: zero pad
    x0 = pos.floor()
    frac = (pos - x0).to(ref.dtype)
    del pos
    i0 = x0.clamp_(0, w).long().expand(b, c, h, w)
    del x0
    padded_other = F.pad(other, (1, 1))
    left_of, right_of = padded_other.gather(-1, i0), padded_other.gather(-1, i0 + 1)
    del i0, padded_other
    warped = torch.lerp(left_of, right_of, frac)
    del left_of, right_of, frac
    padded = F.pad(warped, (radius, radius))  # warped(x - o) = padded[..., x - o + R]
    del warped
    out = ref.new_empty(b, 2 * radius + 1, h, w)
    for o in range(-radius, radius + 1):
        diff = (ref - padded[..., radius - o : radius - o + w]).abs_()
        out[:, o + radius] = diff[:, 0] if c == 1 else diff.mean(1)
    return out


def convex_upsample2(x: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """Learned 2x upsampling: each child pixel is a softmax-weighted combination of the 3x3
    parents around it (RAFT's convex upsampling). ``x`` ``(B, 1, h, w)``, ``weights``
    ``(B, 36, h, w)`` -> ``(B, 1, 2h, 2w)``. Zero weights give a 3x3 box-blurred nearest upsample;
    the network is initialised near nearest-neighbour (centre bias)."""
    b, _, h, w = x.shape
    if torch.is_grad_enabled() and (x.requires_grad or weights.requires_grad):
        m = torch.softmax(weights.view(b, 9, 4, h, w), dim=1)  # (B, 9, 4, h, w)
        patches = F.unfold(F.pad(x, (1, 1, 1, 1), mode="replicate"), 3).view(b, 9, 1, h, w)
        out = (m * patches).sum(1)  # (B, 4, h, w): children (dy, dx) in row-major order
    else:  # inference: the same softmax accumulated in place, parent by parent (2x faster)
        return _convex_softmax(F.pad(x, (1, 1, 1, 1), mode="replicate"), weights)
    return F.pixel_shuffle(out, 2)  # (B, 1, 2h, 2w)


def _convex_softmax(padded: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """:func:`convex_upsample2` without gradients, from the map with its 1-px replicate border
    ``padded`` ``(B, 1, h + 2, w + 2)``: the softmax accumulated in place, parent by parent."""
    b, _, h, w = weights.shape
    m = weights.view(b, 9, 4, h, w)
    top = m.amax(1)
    den = (m[:, 0] - top).exp_()
    num = den * padded[:, :, :h, :w]
    for k in range(1, 9):
        dy, dx = divmod(k, 3)
        e = (m[:, k] - top).exp_()
        num.addcmul_(e, padded[:, :, dy : dy + h, dx : dx + w])
        den.add_(e)
    return F.pixel_shuffle(num.div_(den), 2)  # (B, 1, 2h, 2w)

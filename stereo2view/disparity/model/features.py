"""Feature extractors for the semi-dense stage (paper Sec. 2.1), sized for a CPU.

Every extractor maps an ImageNet-normalised ``(B, 3, H, W)`` image (``H, W`` multiples of
``divisor``) to L2-normalised features ``(B, C, H/4, W/4)``. Registered by name so checkpoints
record which one they hold.
"""

from __future__ import annotations

import functools

import torch
import torch.nn.functional as F
from torch import nn

FEATURE_NETS: dict[str, type[nn.Module]] = {}


def register_features(name: str):
    def deco(cls):
        FEATURE_NETS[name] = cls
        cls.arch_name = name
        return cls

    return deco


def conv_bn(cin: int, cout: int, k: int = 3, stride: int = 1, act: bool = True) -> nn.Sequential:
    layers: list[nn.Module] = [nn.Conv2d(cin, cout, k, stride, k // 2, bias=False), nn.BatchNorm2d(cout)]
    if act:
        layers.append(nn.LeakyReLU(0.1, inplace=True))
    return nn.Sequential(*layers)


def fused_copy(
    module: nn.Module, dtype: torch.dtype = torch.bfloat16, keep: tuple[str, ...] = ()
) -> nn.Module:
    """An eval-mode copy of ``module`` with every ``Sequential(Conv2d, BatchNorm2d, ...)`` folded
    into one convolution, channels-last, in ``dtype``: bfloat16 on CPUs that compute it
    (AMX/AVX512-BF16), float32 elsewhere (:mod:`.precision`). The folded weights pass through
    bfloat16 in either, so the float32 copy holds the bf16 copy's weights exactly and the two
    differ only in the rounding of activations (the nets trained under bf16 autocast; with
    unrounded float32 weights the dev views scored 35.72 dB against 35.85). Where oneDNN runs
    the convolutions, each convolution followed by its activation, and each residual block's
    second convolution with its sum, run as one primitive, and a ``PixelUnshuffle`` before a
    convolution becomes part of it (:func:`fuse_pointwise`; submodules named in ``keep`` stay as
    they are). The copy's ``channels_last`` attribute is ``True``."""
    import copy

    from torch.nn.utils.fusion import fuse_conv_bn_eval

    fast = copy.deepcopy(module).eval()
    for mod in fast.modules():
        if (
            isinstance(mod, nn.Sequential)
            and len(mod) >= 2
            and isinstance(mod[0], nn.Conv2d)
            and isinstance(mod[1], nn.BatchNorm2d)
        ):
            mod[0] = fuse_conv_bn_eval(mod[0], mod[1])
            mod[1] = nn.Identity()
    fast = fast.to(dtype=torch.bfloat16)  # type: ignore[call-overload]
    setattr(fast, "channels_last", True)  # noqa: B010 - a plain attribute, not a module
    fast = fast.to(dtype=dtype, memory_format=torch.channels_last)  # type: ignore[call-overload]
    if _onednn_fusion_available():
        fuse_pointwise(fast, keep)
    return fast


@functools.cache
def _onednn_fusion_available() -> bool:
    """Whether oneDNN's fused convolutions (a private op that torch's compiler uses) are here and
    compute what the plain layers do: probed once on a tiny input, so that another torch
    version's op runs unfused rather than wrong."""
    ops = getattr(torch.ops, "mkldnn", None)
    if not (torch.backends.mkldnn.is_available() and hasattr(ops, "_convolution_pointwise")):
        return False
    try:
        with torch.inference_mode():
            g = torch.Generator().manual_seed(0)
            x = torch.randn(1, 4, 6, 6, generator=g).contiguous(memory_format=torch.channels_last)
            conv = nn.Conv2d(4, 4, 3, padding=1).to(memory_format=torch.channels_last)  # type: ignore[call-overload]
            ref = F.leaky_relu(conv(x), 0.1)
            act = ConvLeaky(conv, 0.1)(x)
            block = ResBlock(4).eval()
            for layer in block.body:  # as folded: no batch norm left
                layer[1] = nn.Identity()  # type: ignore[index,operator]
            block = block.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
            fused = FusedResBlock(block)(x)
            want = block(x)
        return bool(torch.allclose(act, ref, atol=1e-4) and torch.allclose(fused, want, atol=1e-4))
    except (RuntimeError, TypeError, ValueError):
        return False


def _conv_args(conv: nn.Conv2d) -> tuple[list[int], list[int], list[int], int]:
    if not isinstance(conv.padding, tuple):
        raise ValueError(f"padding {conv.padding!r}: only explicit padding is fused")
    return list(conv.padding), list(conv.stride), list(conv.dilation), conv.groups


class ConvLeaky(nn.Module):
    """A (folded) convolution and its leaky ReLU as one oneDNN primitive: the activation is
    applied before the output is written (and, in bf16, before it is rounded)."""

    def __init__(self, conv: nn.Conv2d, slope: float) -> None:
        super().__init__()
        self.conv = conv
        self.slope = slope
        self.args = _conv_args(conv)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        pad, stride, dil, groups = self.args
        return torch.ops.mkldnn._convolution_pointwise(
            x, self.conv.weight, self.conv.bias, pad, stride, dil, groups, "leaky_relu", [self.slope], ""
        )


class FusedResBlock(nn.Module):
    """:class:`ResBlock` with its first convolution fused with the activation and its second
    with the residual sum (one primitive each); the last activation runs in place."""

    def __init__(self, block: ResBlock) -> None:
        super().__init__()
        first: nn.Sequential = block.body[0]  # type: ignore[assignment]  # conv, identity, act
        second: nn.Sequential = block.body[1]  # type: ignore[assignment]  # conv, identity
        self.first = ConvLeaky(first[0], float(first[2].negative_slope))  # type: ignore[arg-type]
        self.second: nn.Conv2d = second[0]  # type: ignore[assignment]
        self.args = _conv_args(self.second)
        self.slope = float(block.act.negative_slope)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        pad, stride, dil, groups = self.args
        conv = self.second
        y = torch.ops.mkldnn._convolution_pointwise.binary(
            self.first(x), x, conv.weight, conv.bias, pad, stride, dil, groups, "add", None, None, [], None
        )
        return F.leaky_relu_(y, self.slope)


def _is_conv_act(m: nn.Module) -> bool:
    return (
        isinstance(m, nn.Sequential)
        and len(m) == 3
        and isinstance(m[0], nn.Conv2d)
        and isinstance(m[1], nn.Identity)
        and isinstance(m[2], nn.LeakyReLU)
    )


def _is_folded_res_block(m: nn.Module) -> bool:
    if not isinstance(m, ResBlock) or not isinstance(m.act, nn.LeakyReLU):
        return False
    first, second = m.body[0], m.body[1]
    return (
        _is_conv_act(first)
        and isinstance(second, nn.Sequential)
        and len(second) == 2
        and isinstance(second[0], nn.Conv2d)
        and isinstance(second[1], nn.Identity)
    )


def unshuffled_conv(conv: nn.Conv2d, r: int) -> nn.Conv2d:
    """The convolution on the full-resolution input that equals ``conv`` after
    ``PixelUnshuffle(r)``: kernel ``k r``, stride ``r``, padding ``p r`` (``conv``: stride 1,
    padding ``p``, no dilation or groups). Unshuffled channel ``c r^2 + i r + j`` is pixel
    ``(i, j)`` of each ``r x r`` block of channel ``c``, so its tap ``(dy, dx)`` is the full
    kernel's tap ``(dy r + i, dx r + j)``. The zero padding of the unshuffled input is the zero
    padding of ``p r`` rows and columns of the full one, so the two agree everywhere."""
    k, p = conv.kernel_size[0], conv.padding
    if conv.kernel_size != (k, k) or conv.stride != (1, 1) or conv.dilation != (1, 1) or conv.groups != 1:
        raise ValueError("only square stride-1 convolutions fold into the unshuffle")
    if not isinstance(p, tuple) or p != (k // 2, k // 2) or conv.in_channels % (r * r):
        raise ValueError("only 'same'-padded convolutions of unshuffled channels fold")
    cin, cout = conv.in_channels // (r * r), conv.out_channels
    w = conv.weight.detach().float().view(cout, cin, r, r, k, k).permute(0, 1, 4, 2, 5, 3)
    out = nn.Conv2d(cin, cout, k * r, stride=r, padding=p[0] * r, bias=conv.bias is not None)
    out = out.to(dtype=conv.weight.dtype)
    with torch.no_grad():
        out.weight.copy_(w.reshape(cout, cin, k * r, k * r))
        if conv.bias is not None:
            out.bias.copy_(conv.bias)  # type: ignore[union-attr]
    return out.to(memory_format=torch.channels_last)  # type: ignore[call-overload]


def _fold_unshuffle(seq: nn.Module) -> None:
    """``Sequential(PixelUnshuffle(r), ConvLeaky, ...)`` -> ``(Identity, ConvLeaky on the full
    resolution, ...)``, in place: the layout change is never made (1080p, the feature stem: 8.8
    -> 4.2 ms a view in bf16)."""
    if not (isinstance(seq, nn.Sequential) and len(seq) >= 2):
        return
    first, second = seq[0], seq[1]
    if isinstance(first, nn.PixelUnshuffle) and isinstance(second, ConvLeaky):
        seq[1] = ConvLeaky(unshuffled_conv(second.conv, int(first.downscale_factor)), second.slope)
        seq[0] = nn.Identity()


def fuse_pointwise(module: nn.Module, keep: tuple[str, ...] = (), prefix: str = "") -> None:
    """In place, on a folded inference copy (:func:`fused_copy`): every ``Sequential(Conv2d,
    Identity, LeakyReLU)`` becomes a :class:`ConvLeaky`, every :class:`ResBlock` a
    :class:`FusedResBlock` and a ``PixelUnshuffle`` before a :class:`ConvLeaky` part of its
    convolution (:func:`unshuffled_conv`), except under the submodules named in ``keep`` (dotted
    names)."""
    for name, child in list(module.named_children()):
        full = prefix + name
        if full in keep:
            continue
        if _is_folded_res_block(child):
            setattr(module, name, FusedResBlock(child))  # type: ignore[arg-type]
        elif _is_conv_act(child):
            setattr(module, name, ConvLeaky(child[0], float(child[2].negative_slope)))  # type: ignore[index,arg-type]
        else:
            fuse_pointwise(child, keep, full + ".")
            _fold_unshuffle(child)


class ResBlock(nn.Module):
    def __init__(self, c: int) -> None:
        super().__init__()
        self.body = nn.Sequential(conv_bn(c, c), conv_bn(c, c, act=False))
        self.act = nn.LeakyReLU(0.1, inplace=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(x + self.body(x))


@register_features("s2d_unet_v1")
class S2DUNet(nn.Module):
    """Space-to-depth stem straight to 1/4 scale, a small U-Net over 1/4, 1/8 and 1/16.

    All the work happens at 1/4 scale or coarser (no full-resolution convolutions), which keeps a
    1080p frame affordable on two CPU cores; the 1/16 level gives context for textureless areas.
    """

    divisor = 16

    def __init__(
        self,
        c4: int = 32,
        c8: int = 64,
        c16: int = 96,
        out_dim: int = 32,
        blocks4: int = 1,
        blocks8: int = 2,
        blocks16: int = 2,
    ) -> None:
        super().__init__()
        self.stem = nn.Sequential(
            nn.PixelUnshuffle(4), conv_bn(48, c4), *[ResBlock(c4) for _ in range(blocks4)]
        )
        self.down8 = nn.Sequential(conv_bn(c4, c8, stride=2), *[ResBlock(c8) for _ in range(blocks8)])
        self.down16 = nn.Sequential(conv_bn(c8, c16, stride=2), *[ResBlock(c16) for _ in range(blocks16)])
        self.lat16 = conv_bn(c16, c8, k=1)
        self.fuse8 = conv_bn(c8, c8)
        self.lat8 = conv_bn(c8, c4, k=1)
        self.fuse4 = conv_bn(c4, c4)
        self.head = nn.Conv2d(c4, out_dim, 3, 1, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x4 = self.stem(x)  # (B, c4, H/4, W/4)
        x8 = self.down8(x4)  # (B, c8, H/8, W/8)
        x16 = self.down16(x8)  # (B, c16, H/16, W/16)
        up = F.interpolate(self.lat16(x16), size=x8.shape[-2:], mode="bilinear", align_corners=False)
        x8 = self.fuse8(x8 + up)
        up = F.interpolate(self.lat8(x8), size=x4.shape[-2:], mode="bilinear", align_corners=False)
        x4 = self.fuse4(x4 + up)
        f = self.head(x4)  # (B, out_dim, H/4, W/4)
        return F.normalize(f.float(), dim=1)

"""Feature extractors for the semi-dense stage (paper Sec. 2.1), sized for a CPU.

Every extractor maps an ImageNet-normalised ``(B, 3, H, W)`` image (``H, W`` multiples of
``divisor``) to L2-normalised features ``(B, C, H/4, W/4)``. Registered by name so checkpoints
record which one they hold.
"""

from __future__ import annotations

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


def fused_copy(module: nn.Module, dtype: torch.dtype = torch.bfloat16) -> nn.Module:
    """An eval-mode copy of ``module`` with every ``Sequential(Conv2d, BatchNorm2d, ...)`` folded
    into one convolution, channels-last, in ``dtype``: bfloat16 on CPUs that compute it
    (AMX/AVX512-BF16), float32 elsewhere (:mod:`.precision`). The folded weights pass through
    bfloat16 in either, so the float32 copy holds the bf16 copy's weights exactly and the two
    differ only in the rounding of activations (the nets trained under bf16 autocast; with
    unrounded float32 weights the dev views scored 35.72 dB against 35.85). The copy's
    ``channels_last`` attribute is ``True``."""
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
    return fast.to(dtype=dtype, memory_format=torch.channels_last)  # type: ignore[call-overload]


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

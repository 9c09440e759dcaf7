"""Whether the networks run in bfloat16: only where the hardware computes it.

bfloat16 halves the feature nets' memory traffic, and on CPUs with bf16 instructions
(AVX512-BF16, AMX) it is faster. Elsewhere oneDNN emulates it through float32 conversions, and
it is slower than float32: on a 2-core Skylake-SP (AVX-512 without BF16) the 1080p ``learned``
backend at ``work_pixels=518400`` took 3.34 s with bf16 copies against 2.18 s with float32 ones
(the feature net alone 0.29 against 0.13 s), and a training step about 7 s against 3.5 s.
``"auto"`` picks bf16 only where it is native.
"""

from __future__ import annotations

import functools
import logging
from pathlib import Path

import torch

log = logging.getLogger(__name__)

__all__ = ["cpu_has_native_bf16", "inference_dtype", "resolve_bf16"]

_NATIVE_FLAGS = ("avx512_bf16", "amx_bf16")


@functools.cache
def cpu_has_native_bf16() -> bool:
    """Whether this CPU has bfloat16 instructions (AVX512-BF16 or AMX-BF16)."""
    probes = ("_is_avx512_bf16_supported", "_is_amx_tile_supported")
    try:
        return any(bool(getattr(torch.cpu, p)()) for p in probes)
    except (AttributeError, RuntimeError):  # an older torch: the kernel's flags
        try:
            flags = Path("/proc/cpuinfo").read_text().split()
        except OSError:
            return False
        return any(f in flags for f in _NATIVE_FLAGS)


def resolve_bf16(value: bool | str, device: torch.device) -> bool:
    """``True``/``"on"``, ``False``/``"off"`` or ``"auto"`` -> whether to run in bfloat16 on
    ``device``. ``auto``: on the CPU where :func:`cpu_has_native_bf16`, on CUDA where the GPU
    supports bf16."""
    if isinstance(value, bool):
        return value
    choice = str(value).lower()
    if choice in ("on", "true"):
        return True
    if choice in ("off", "false"):
        return False
    if choice != "auto":
        raise ValueError(f"bf16 must be true, false or 'auto', got {value!r}")
    if device.type == "cuda":
        return bool(torch.cuda.is_bf16_supported())
    native = cpu_has_native_bf16()
    log.debug("bf16 auto on %s: %s", device, "native, on" if native else "not native, float32")
    return native


def inference_dtype(bf16: bool) -> torch.dtype:
    """The folded inference copies' dtype for a :func:`resolve_bf16` choice."""
    return torch.bfloat16 if bf16 else torch.float32

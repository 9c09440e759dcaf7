"""bf16 only where the hardware computes it (stereo2view.disparity.model.precision)."""

import pytest
import torch

from stereo2view.disparity.model.precision import cpu_has_native_bf16, resolve_bf16

CPU = torch.device("cpu")


@pytest.mark.parametrize(("value", "expected"), [(True, True), (False, False), ("on", True), ("off", False)])
def test_explicit_choices_stand(value, expected):
    assert resolve_bf16(value, CPU) is expected


def test_auto_follows_the_cpu():
    assert resolve_bf16("auto", CPU) is cpu_has_native_bf16()
    assert resolve_bf16("AUTO", CPU) is cpu_has_native_bf16()


def test_cpu_probe_agrees_with_the_kernel_flags():
    try:
        flags = open("/proc/cpuinfo").read().split()
    except OSError:
        pytest.skip("no /proc/cpuinfo")
    native = "avx512_bf16" in flags or "amx_bf16" in flags
    assert cpu_has_native_bf16() is native


def test_other_values_are_refused():
    with pytest.raises(ValueError, match="bf16 must be"):
        resolve_bf16("fast", CPU)

"""The semi-dense stage: correlation indexing, regression formulas, losses, registered nets."""

import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from stereo2view.disparity.model.features import FEATURE_NETS
from stereo2view.disparity.model.semidense import (
    SemiDenseNet,
    candidate_range,
    cost_volumes,
    lr_consistent,
    regress,
    upsample_to_input,
)
from stereo2view.training.losses import stage1_loss, to_feature_scale


def _shifted_features(k: int, c: int = 64, h: int = 3, w: int = 24, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    fr = F.normalize(torch.randn(1, c, h, w + 40, generator=g), dim=1)
    fl = torch.roll(fr, k, dims=-1)  # left(x) = right(x - k): d = k everywhere
    return fl[..., 20 : 20 + w], fr[..., 20 : 20 + w]


@pytest.mark.parametrize("k", [-5, 0, 3])
def test_cost_volume_peaks_at_the_true_signed_disparity(k):
    fl, fr = _shifted_features(k)
    kmin, kmax = -8, 8
    cl, cr = cost_volumes(fl, fr, kmin, kmax, torch.tensor(30.0))
    assert cl.shape == (1, kmax - kmin + 1, 3, 24)
    reg_l, reg_r = regress(cl, kmin), regress(cr, kmin)
    # Where the match is inside the image both references find d = k (same sign).
    xs = torch.arange(24)
    inside_l = (xs - k >= 0) & (xs - k < 24)
    inside_r = (xs + k >= 0) & (xs + k < 24)
    assert ((reg_l.disp[0][:, inside_l] - k).abs() < 0.05).all()
    assert ((reg_r.disp[0][:, inside_r] - k).abs() < 0.05).all()
    assert (reg_l.reliability[0][:, inside_l] > 0.99).all()


def test_out_of_image_candidates_are_excluded():
    fl, fr = _shifted_features(0, w=10)
    cl, _ = cost_volumes(fl, fr, 0, 12, torch.tensor(10.0))
    # Left pixel 0 can only match right column 0 (k = 0); k > x is -inf.
    assert torch.isinf(cl[0, 1:, :, 0]).all() and torch.isfinite(cl[0, 0, :, 0]).all()
    # A pixel with no candidate at all gets reliability 0 and no NaN.
    cl2, _ = cost_volumes(fl, fr, 11, 12, torch.tensor(10.0))
    reg = regress(cl2, 11)
    assert torch.isfinite(reg.disp).all() and (reg.reliability[..., :11] == 0).all()


def test_subpixel_term_and_reliability_formula():
    # Probabilities 0.2, 0.6, 0.2 around index 2 plus mass elsewhere.
    p = torch.tensor([0.05, 0.1, 0.5, 0.3, 0.05])
    cost = p.log().view(1, 5, 1, 1)
    reg = regress(cost, kmin=-2)
    offset = (0.3 - 0.1) / (0.1 + 0.5 + 0.3)
    assert math.isclose(float(reg.disp), 0 + offset, abs_tol=1e-5)
    assert math.isclose(float(reg.reliability), 0.9, abs_tol=1e-5)


def test_candidate_range_covers_signed_range():
    assert candidate_range(-100, 100) == (-25, 25)
    assert candidate_range(-3, 5) == (-1, 2)


def test_lr_consistency_sign_convention():
    d = torch.full((1, 1, 10), 2.0)
    ok_l = lr_consistent(d, d, -1, 1.0)
    assert not ok_l[0, 0, :2].any() and ok_l[0, 0, 2:].all()  # left x matches x - 2
    ok_r = lr_consistent(d, d, +1, 1.0)
    assert ok_r[0, 0, :8].all() and not ok_r[0, 0, 8:].any()  # right x matches x + 2


def test_losses_prefer_the_truth():
    dq = torch.full((1, 2, 4), 1.3)
    occ = torch.zeros((1, 2, 4), dtype=torch.bool)
    kmin = -2
    good = torch.full((1, 5, 2, 4), -10.0)
    good[:, 3] = 2.0  # k = 1
    good[:, 4] = 1.2  # k = 2
    bad = torch.roll(good, 2, dims=1)
    lg = stage1_loss(regress(good, kmin, True), dq, occ, kmin)
    lb = stage1_loss(regress(bad, kmin, True), dq, occ, kmin)
    assert lg["total"] < lb["total"] and lg["dvr"] < lb["dvr"]
    for v in lg.values():
        assert torch.isfinite(v)


def test_feature_scale_ground_truth():
    d = torch.arange(8, dtype=torch.float32).repeat(8, 1)[None] * 4  # d = 4x at column x
    occ = torch.zeros_like(d, dtype=torch.bool)
    dq, oq = to_feature_scale(d, occ)
    assert dq.shape == (1, 2, 2)
    assert torch.allclose(dq[0, 0], torch.tensor([1.5, 5.5]))


@pytest.mark.parametrize("name", sorted(FEATURE_NETS))
def test_registered_feature_nets_forward_and_backward(name):
    torch.manual_seed(0)
    net = SemiDenseNet(features=name)
    left, right = torch.rand(2, 3, 32, 64), torch.rand(2, 3, 32, 64)
    reg_l, reg_r = net(left, right, -3, 3)
    assert reg_l.disp.shape == (2, 8, 16) and reg_l.log_prob.shape == (2, 7, 8, 16)
    loss = reg_l.disp.mean() + reg_r.reliability.mean() + reg_l.log_prob.clamp_min(-30).mean()
    loss.backward()
    grads = [p.grad for p in net.parameters() if p.grad is not None]
    assert grads and all(torch.isfinite(g).all() for g in grads)
    net.eval()
    inf_l, _ = net.infer(left, right, -3, 3, max_chunk_bytes=1, bf16=False)  # one row per chunk
    with torch.no_grad():
        full_l, _ = net(left, right, -3, 3)
    assert torch.allclose(inf_l.disp, full_l.disp, atol=1e-4)
    d, r = upsample_to_input(inf_l, 30, 60)
    assert d.shape == (2, 30, 60) and float(r.max()) <= 1.0 + 1e-6


def test_infer_is_flat_in_range_memory_layout():
    net = SemiDenseNet().eval()
    x = torch.rand(1, 3, 32, 64)
    reg_l, _ = net.infer(x, x, -8, 8)
    assert np.isfinite(reg_l.disp.numpy()).all()


def _folding_case() -> tuple[SemiDenseNet, torch.Tensor, torch.Tensor]:
    """A net with non-trivial batch-norm statistics (so folding them matters) and a pair."""
    torch.manual_seed(1)
    net = SemiDenseNet()
    net.train()
    with torch.no_grad():
        for _ in range(3):
            net.extract(torch.rand(2, 3, 64, 128))
    net.eval()
    left = torch.rand(1, 3, 64, 128)
    return net, left, torch.roll(left, -8, dims=-1)


def test_fused_bf16_inference_matches_float32():
    net, left, right = _folding_case()
    ref, _ = net.infer(left, right, -4, 4, bf16=False)
    fast, _ = net.infer(left, right, -4, 4, fused=True)
    agree = ((ref.disp - fast.disp).abs() < 0.25).float().mean()
    assert agree > 0.9


def test_fused_float32_inference_matches_the_modules():
    net, left, right = _folding_case()
    ref, _ = net.infer(left, right, -4, 4, bf16=False)
    fast, _ = net.infer(left, right, -4, 4, bf16=False, fused=True)  # builds the float32 copy
    assert net._fast_dtype == torch.float32
    assert ((ref.disp - fast.disp).abs() < 0.05).float().mean() > 0.99  # bf16-rounded weights only
    assert (ref.reliability - fast.reliability).abs().mean() < 0.01


def test_reliability_ignores_candidates_far_from_the_peak():
    """A wider range adds far candidates; the peak's reliability and sub-pixel value stay put."""
    near = torch.tensor([0.0, 1.0, 3.0, 2.0, 0.0]).view(1, 5, 1, 1)
    # Many middling candidates beyond the window (10 poor ones between them and the peak).
    far = torch.cat([torch.full((1, 30, 1, 1), 1.5), torch.full((1, 10, 1, 1), -30.0)], dim=1)
    wide = torch.cat([far, near, far.flip(1)], dim=1)
    a, b = regress(near, kmin=-2), regress(wide, kmin=-42)
    assert math.isclose(float(a.reliability), float(b.reliability), rel_tol=1e-6)
    assert math.isclose(float(a.disp), float(b.disp), abs_tol=1e-5)
    # Training: the same reliability, finite gradients, a log-probability over every candidate.
    wide.requires_grad_(True)
    t = regress(wide, kmin=-42, keep_log_prob=True)
    assert math.isclose(float(t.reliability.detach()), float(a.reliability), rel_tol=1e-6)
    assert t.log_prob is not None and t.log_prob.shape == wide.shape
    (t.reliability.sum() + t.disp.sum()).backward()
    assert wide.grad is not None and torch.isfinite(wide.grad).all()


@pytest.mark.parametrize(("kmin", "kmax", "valid_width"), [(-6, 5, None), (2, 9, 30), (-9, -3, 26)])
def test_the_compiled_regression_equals_the_cost_volume_path(kmin, kmax, valid_width):
    """The CPU kernel (no cost volume) against the torch path, both views, a batch of two, ranges
    of either sign, padding columns and pixels with no candidate inside the image."""
    g = torch.Generator().manual_seed(3)
    fl = F.normalize(torch.randn(2, 16, 5, 32, generator=g), dim=1)
    fr = F.normalize(torch.randn(2, 16, 5, 32, generator=g), dim=1)
    fl = fl.contiguous(memory_format=torch.channels_last)  # as the fused copy hands them over
    net = SemiDenseNet()
    with torch.inference_mode():
        ref = net.regress_features(fl, fr, kmin, kmax, valid_width, engine="torch")
        out = net.regress_features(fl, fr, kmin, kmax, valid_width)
    for a, b in zip(ref, out, strict=True):
        assert b.disp.shape == a.disp.shape == (2, 5, 32)
        assert torch.allclose(b.disp, a.disp, atol=1e-4)
        assert torch.allclose(b.reliability, a.reliability, atol=1e-5)
    if kmin == -9:  # right-reference columns whose every match is past the valid width: 0 and 0
        assert (out[1].reliability == 0).any()
    with pytest.raises(ValueError, match="engine"):
        net.regress_features(fl, fr, kmin, kmax, engine="numba")


@pytest.mark.parametrize(("r", "k"), [(2, 3), (4, 3), (2, 1)])
def test_a_convolution_after_pixel_unshuffle_folds_into_one_on_the_full_image(r, k):
    from stereo2view.disparity.model.features import unshuffled_conv

    torch.manual_seed(0)
    conv = torch.nn.Conv2d(3 * r * r, 8, k, padding=k // 2)
    x = torch.randn(1, 3, 8 * r, 12 * r)  # odd content at the borders: the padding must agree
    with torch.no_grad():
        ref = conv(F.pixel_unshuffle(x, r))
        out = unshuffled_conv(conv, r)(x.contiguous(memory_format=torch.channels_last))
    assert out.shape == ref.shape
    assert torch.allclose(out, ref, atol=1e-5)
    with pytest.raises(ValueError):
        unshuffled_conv(torch.nn.Conv2d(3 * r * r, 8, 3, stride=2, padding=1), r)


def test_the_fused_feature_stem_reads_the_image_without_unshuffling_it():
    net, left, _ = _folding_case()
    net.freeze_for_inference(torch.float32)
    stem = net._fast.stem
    assert isinstance(stem[0], torch.nn.Identity) and stem[1].conv.stride == (4, 4)
    with torch.no_grad():
        fast = net._extract_fused(left)
        ref = net.extract(left)
    assert torch.allclose(fast, ref, atol=2e-2)  # bf16-rounded weights only

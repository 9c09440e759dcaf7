"""Stage 2 (completion + refinement) and the full model: fill, normalisation, range freedom,
mirroring, gradients, strips."""

import numpy as np
import pytest
import torch

from stereo2view.disparity.learned import _strip_weights, row_strips
from stereo2view.disparity.model.completion import (
    MIN_SPREAD,
    CompletionInputs,
    CompletionNet,
    convex_upsample2,
    fill_background_torch,
    robust_stats,
    warp_errors,
)
from stereo2view.disparity.model.full import FullNet, semi_dense_masks
from stereo2view.disparity.model.semidense import Regression
from stereo2view.disparity.postprocess import fill_from_background


def test_torch_fill_matches_the_numpy_background_fill():
    rng = np.random.default_rng(0)
    d = rng.uniform(-20, 20, (3, 17, 29)).astype(np.float32)
    valid = rng.random((3, 17, 29)) > 0.6
    out = fill_background_torch(torch.from_numpy(d), torch.from_numpy(valid)).numpy()
    for i in range(3):
        ref = fill_from_background(d[i], valid[i], median_ksize=0)
        np.testing.assert_allclose(out[i], ref, atol=1e-6)


def test_bordering_columns_agree_on_both_paths():
    from stereo2view.disparity.model.completion import _bordering_valid

    valid = torch.from_numpy(np.random.default_rng(1).random((2, 9, 31)) > 0.7)
    valid[0, 3] = False  # a row with nothing valid
    fast, slow = _bordering_valid(valid, via_numpy=True), _bordering_valid(valid, via_numpy=False)
    for a, b in zip(fast, slow, strict=True):
        assert a.dtype == b.dtype == torch.int64 and torch.equal(a, b)
    assert (fast[0][0, 3] == -1).all() and (fast[1][0, 3] == 31).all()


def test_compiled_fill_equals_the_torch_one():
    rng = np.random.default_rng(2)
    d = torch.from_numpy(rng.normal(0, 10, (2, 13, 40)).astype(np.float32))
    valid = torch.from_numpy(rng.random((2, 13, 40)) > 0.6)
    valid[1, 4] = False
    fast = fill_background_torch(d, valid)  # the compiled row pass (CPU, float32, no grad)
    slow = fill_background_torch(d.clone().requires_grad_(True), valid).detach()  # the torch one
    assert torch.equal(fast, slow)


def test_fill_hand_case_and_empty_rows():
    d = torch.tensor([[[5.0, 0, 0, 2.0, 0, 9.0], [0, 0, 0, 0, 0, 0]]])
    valid = torch.tensor([[[True, False, False, True, False, True], [False] * 6]])
    out = fill_background_torch(d, valid)[0]
    assert out[0].tolist() == [5.0, 2.0, 2.0, 2.0, 2.0, 9.0]  # the farther (smaller) neighbour
    med = robust_stats(d, valid)[0]
    assert torch.allclose(out[1], med.expand(6))  # a row with nothing valid takes the median


def test_robust_stats_spread_floor():
    d = torch.full((1, 8, 8), 3.0)
    c, s = robust_stats(d, torch.ones(1, 8, 8, dtype=torch.bool))
    assert float(c) == 3.0 and float(s) == MIN_SPREAD


def test_convex_upsampling_keeps_constants_and_shapes():
    x = torch.full((2, 1, 5, 7), 4.5)
    w = torch.randn(2, 36, 5, 7)
    y = convex_upsample2(x, w)
    assert y.shape == (2, 1, 10, 14)
    assert torch.allclose(y, torch.full_like(y, 4.5), atol=1e-5)


def test_convex_upsampling_inference_path_matches_the_autograd_one():
    g = torch.Generator().manual_seed(3)
    x = torch.randn(2, 1, 6, 9, generator=g) * 5
    w = torch.randn(2, 36, 6, 9, generator=g) * 4
    with torch.no_grad():
        fast = convex_upsample2(x, w)
    slow = convex_upsample2(x.requires_grad_(), w)  # the softmax + unfold path (training)
    assert slow.requires_grad
    assert torch.allclose(fast, slow.detach(), atol=1e-5)
    # each child is a convex combination of its 3x3 parents: never outside their range
    lo, hi = float(x.detach().min()), float(x.detach().max())
    assert float(fast.min()) >= lo - 1e-5 and float(fast.max()) <= hi + 1e-5


def _perturb(net: torch.nn.Module, batch_norm: bool = False) -> None:
    """Weights as after training (non-zero residual heads) and, with ``batch_norm``, non-trivial
    batch-norm statistics to fold; call under ``torch.no_grad()``."""
    for p in net.parameters():
        p.add_(0.02 * torch.randn_like(p))
    if batch_norm:
        for m in net.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.uniform_(-0.2, 0.2)
                m.running_var.uniform_(0.5, 2.0)


def _inputs(b=2, h=16, w=24, shift=0.0, seed=0):
    g = torch.Generator().manual_seed(seed)
    d = torch.rand(b, h, w, generator=g) * 10 - 3
    return CompletionInputs(
        d_init=d + shift,
        mask=torch.rand(b, h, w, generator=g) > 0.3,
        reliability=torch.rand(b, h, w, generator=g),
        features=torch.randn(b, 32, h, w, generator=g),
        image=torch.rand(b, 3, 4 * h, 4 * w, generator=g),
    )


@pytest.mark.parametrize("dtype", [torch.float32, torch.bfloat16])
def test_the_blocked_layout_change_copies_exactly(dtype):
    """Channels-last bands (and plain ones) into the rows of an NCHW float32 tensor, blocks that
    do not divide the pixel count."""
    from stereo2view.disparity.model.completion import _copy_to_nchw

    src = torch.randn(2, 36, 9, 13).to(dtype)
    for band in (src.contiguous(memory_format=torch.channels_last), src):
        out = torch.zeros(2, 36, 12, 13)
        _copy_to_nchw(out[:, :, 2:11], band, block=7)
        torch.testing.assert_close(out[:, :, 2:11], src.float(), rtol=0, atol=0)
        assert not out[:, :, :2].any() and not out[:, :, 11:].any()


def test_untrained_completion_reproduces_the_filled_map():
    net = CompletionNet().eval()
    inp = _inputs()
    with torch.no_grad():
        out = net(inp, with_scales=True)
    fill = fill_background_torch(inp.d_init, inp.mask) * 4  # input px at 1/4
    assert out.full.shape == (2, 64, 96)
    assert [tuple(s.shape[-2:]) for s in out.scales] == [(2, 3), (4, 6), (8, 12), (16, 24), (32, 48)]
    torch.testing.assert_close(out.scales[3], fill, atol=1e-4, rtol=0)
    # A smooth map comes through to full resolution nearly unchanged (the upsampling starts near
    # nearest-neighbour of the bilinear 1/2 map).
    ramp = torch.linspace(-3, 7, 24).expand(2, 16, 24).contiguous()
    smooth = CompletionInputs(
        ramp, torch.ones(2, 16, 24, dtype=torch.bool), inp.reliability, inp.features, inp.image
    )
    with torch.no_grad():
        full = net(smooth).full
    expected = torch.nn.functional.interpolate(ramp[:, None] * 4, scale_factor=4, mode="bilinear")[:, 0]
    assert (full - expected)[..., 4:-4].abs().max() < 1.0  # px, within a half step of the 1/2 grid


def test_completion_is_shift_equivariant_with_nonzero_residuals():
    torch.manual_seed(0)
    net = CompletionNet().eval()
    with torch.no_grad():  # random non-zero residual heads, as after training
        _perturb(net)
        a = net(_inputs(seed=2)).full
        b = net(_inputs(seed=2, shift=5.0)).full  # +5 feature px = +20 input px
    torch.testing.assert_close(b, a + 20.0, atol=1e-3, rtol=0)
    inp = _inputs(seed=2)
    fill = fill_background_torch(inp.d_init, inp.mask).repeat_interleave(4, 1).repeat_interleave(4, 2) * 4
    assert (a - fill).abs().max() > 1e-2  # the residual does something


def test_semi_dense_masks_left_right_check():
    d = torch.full((1, 4, 10), 2.0)
    reg = Regression(d, torch.full((1, 4, 10), 0.9))
    ml, mr = semi_dense_masks(reg, reg, tau=0.3)
    assert not ml[..., :2].any() and ml[..., 2:].all()  # left x < d matches outside the right view
    assert mr[..., :8].all() and not mr[..., 8:].any()
    low = Regression(d, torch.full((1, 4, 10), 0.2))
    assert not semi_dense_masks(low, low, tau=0.3)[0].any()


def test_full_net_training_path_and_detached_stage1():
    torch.manual_seed(0)
    net = FullNet()
    left, right = torch.rand(1, 3, 64, 128), torch.rand(1, 3, 64, 128)
    out = net(left, right, -4, 4)
    assert out.left.full.shape == (1, 64, 128) and out.right_mirrored.full.shape == (1, 64, 128)
    out.left.full.mean().backward()
    assert all(p.grad is None for p in net.stage1.parameters())  # completion never trains stage 1
    assert any(p.grad is not None for p in net.completion.parameters())


@pytest.mark.parametrize("h,rows,overlap", [(100, 200, 16), (1080, 400, 64), (2160, 700, 96)])
def test_row_strips_cover_with_overlap(h, rows, overlap):
    strips = row_strips(h, rows, overlap)
    assert strips[0][0] == 0 and strips[-1][1] == h
    wsum = np.zeros(h)
    for y0, y1 in strips:
        assert y1 - y0 <= rows
        wsum[y0:y1] += _strip_weights(y0, y1, h, overlap if len(strips) > 1 else 0)
    assert (wsum > 0.4).all()
    for (_, a1), (b0, _) in zip(strips, strips[1:], strict=False):
        assert a1 - b0 >= overlap


def test_fused_bf16_inference_copy_matches_float():
    torch.manual_seed(0)
    net = CompletionNet().eval()
    with torch.no_grad():
        _perturb(net, batch_norm=True)  # non-trivial batch-norm statistics to fold
        net.freeze_for_inference()
        ref = net(_inputs(seed=4)).full
        fast = net(_inputs(seed=4), fused=True).full
    assert fast.dtype == torch.float32
    assert (fast - ref).abs().mean() < 0.05 * ref.abs().mean()


def test_fused_float32_copy_holds_the_bf16_weights():
    # Where bf16 is emulated the folded copy runs in float32: the same maps up to rounding.
    torch.manual_seed(0)
    net = CompletionNet().eval()
    with torch.no_grad():
        _perturb(net, batch_norm=True)
        net.freeze_for_inference(torch.float32)
        ref = net(_inputs(seed=4)).full
        fast = net(_inputs(seed=4), fused=True).full
    assert net._fast.channels_last and not net.channels_last
    assert fast.dtype == torch.float32
    assert (fast - ref).abs().mean() < 0.01 * ref.abs().mean()  # bf16-rounded weights only
    weights32 = [p.detach() for p in net._fast.parameters()]
    net.freeze_for_inference(torch.bfloat16)
    for w32, w16 in zip(weights32, net._fast.parameters(), strict=True):
        assert torch.equal(w32, w16.detach().float())  # the bf16 copy's weights, exactly


def test_outliers_of_the_filled_map_are_not_clipped():
    # A near object far outside the robust spread of a flat background keeps its disparity.
    d = torch.zeros(1, 16, 24)
    d[:, 4:8, 4:8] = 40.0  # feature px: 160 input px, ~20 spreads from the centre
    inp = CompletionInputs(
        d,
        torch.ones(1, 16, 24, dtype=torch.bool),
        torch.ones(1, 16, 24),
        torch.zeros(1, 32, 16, 24),
        torch.rand(1, 3, 64, 96),
    )
    with torch.no_grad():
        out = CompletionNet().eval()(inp, with_scales=True)
    assert float(out.scales[3][0, 5, 5]) == pytest.approx(160.0, abs=1e-3)


def _with_other(inp: CompletionInputs, shift_px: float = 0.0, seed: int = 7) -> CompletionInputs:
    """``inp`` plus an ``other`` view: the image moved left by the map's own disparity is not
    needed for these properties, only a fixed second image (moved with ``shift_px``)."""
    g = torch.Generator().manual_seed(seed)
    other = torch.rand(inp.image.shape, generator=g)
    if shift_px:
        other = torch.roll(other, -int(shift_px), -1)
    return CompletionInputs(inp.d_init, inp.mask, inp.reliability, inp.features, inp.image, other)


def test_warp_errors_are_smallest_at_the_true_match():
    g = torch.Generator().manual_seed(0)
    ref = torch.rand(1, 1, 8, 40, generator=g)
    other = torch.zeros_like(ref)
    other[..., :-3] = ref[..., 3:]  # other(x - 3) = ref(x): true disparity 3
    err = warp_errors(ref, other, torch.full((1, 1, 8, 40), 1.0), radius=2)  # current map 1 px
    assert err.shape == (1, 5, 8, 40)
    assert int(err[0, :, :, 8:32].mean((1, 2)).argmin()) == 4  # offset +2: 1 + 2 = 3
    assert float(err[0, 4, :, 8:32].max()) < 1e-5


def test_zero_initialised_refinement_changes_nothing_and_loads_old_weights():
    torch.manual_seed(0)
    old, new = FullNet().eval(), FullNet(completion={"refine": 8}).eval()
    missing, unexpected = new.load_state_dict(old.state_dict(), strict=False)
    assert not unexpected and missing and all(k.startswith("completion.ref_") for k in missing)
    left = torch.rand(1, 3, 64, 128)
    right = torch.roll(left, -4, -1)
    with torch.no_grad():
        a, b = old(left, right, -8, 8), new(left, right, -8, 8)
    torch.testing.assert_close(a.left.full, b.left.full)
    torch.testing.assert_close(a.right_mirrored.full, b.right_mirrored.full)
    assert new.config["completion"]["refine"] == 8 and "refine" not in old.config["completion"]


def test_refinement_keeps_shift_equivariance_and_needs_the_other_view():
    torch.manual_seed(0)
    net = CompletionNet(refine=8).eval()
    with torch.no_grad():
        _perturb(net)
        inp = _with_other(_inputs(w=48, seed=3))
        a = net(inp).full
        net.use_refine = False
        plain = net(inp).full
        net.use_refine = True
        # Moving the other view left by 20 px adds 20 px to every true disparity; the stage-1 map
        # moves with it (+5 feature px), so the refined output moves by exactly 20 px.
        b = net(_with_other(_inputs(w=48, seed=3, shift=5.0), shift_px=20)).full
    assert (a - plain).abs().max() > 1e-3  # the refinement does something
    # Where both runs read the other view inside the frame (maps -12..28 px, +20, a roll wraps).
    interior = (slice(None), slice(None), slice(64, -32))
    torch.testing.assert_close(b[interior], (a + 20.0)[interior], atol=2e-3, rtol=0)
    with pytest.raises(ValueError, match="other view"):
        net(_inputs(w=48, seed=3))


def test_refinement_fused_copy_and_its_strided_conv_match_the_modules():
    torch.manual_seed(0)
    net = CompletionNet(refine=8).eval()
    with torch.no_grad():
        _perturb(net, batch_norm=True)
        # The stride-2 2x2 conv the refinement runs equals the module's PixelUnshuffle + 1x1 conv.
        err, img = torch.rand(1, 5, 16, 24), torch.rand(1, 3, 16, 24)
        conv = net.ref_feat[1][0]
        wgt = conv.weight.view(conv.out_channels, -1, 2, 2)
        strided = torch.nn.functional.conv2d(torch.cat([err, img], 1), wgt, stride=2)
        torch.testing.assert_close(
            strided, conv(torch.nn.functional.pixel_unshuffle(torch.cat([err, img], 1), 2))
        )
        net.freeze_for_inference()
        inp = _with_other(_inputs(seed=5))
        ref = net(inp).full
        fast = net(inp, fused=True).full
    assert (fast - ref).abs().mean() < 0.05 * ref.abs().mean()


@pytest.mark.parametrize("h", [16, 17])  # 1/4-scale rows: bands of unequal height too
def test_inference_in_bands_equals_the_whole_frame(monkeypatch, h):
    """The convex weights and the refinement's full-resolution input, made in bands of rows to
    save memory, are those of one pass over the whole frame."""
    from stereo2view.disparity.model import completion

    torch.manual_seed(0)
    net = CompletionNet(refine=8).eval()
    with torch.no_grad():
        _perturb(net, batch_norm=True)
        net.freeze_for_inference()
        inp = _with_other(_inputs(b=1, h=h, seed=3))
        outs = []
        net._fast.engine = "torch"  # the banded refinement input (the compiled one has no bands)
        for bands in (1, 3):
            monkeypatch.setattr(completion, "UPWEIGHT_BANDS", bands)
            monkeypatch.setattr(completion, "REFINE_BANDS", bands)
            monkeypatch.setattr(completion, "CONVEX_ROWS", 1000 if bands == 1 else 3)
            outs.append([net(inp).full, net(inp, fused=True).full])
    for whole, banded in zip(*outs, strict=True):
        torch.testing.assert_close(banded, whole, rtol=1e-4, atol=1e-4)  # float32 rounding


def test_consumed_inputs_are_mirrored_in_place_with_the_same_maps():
    torch.manual_seed(0)
    net = FullNet().eval()
    with torch.no_grad():
        _perturb(net.completion)
    left, right = torch.rand(1, 3, 64, 96), torch.rand(1, 3, 64, 96)
    with torch.inference_mode():
        fl, fr = net.stage1.extract(torch.cat([left, right])).chunk(2)
        reg = net.stage1.regress_features(fl, fr, -4, 4)
        copied = net.complete(left, right, fl, fr, *reg, with_scales=False)
        lt, rt, fr2 = left.clone(), right.clone(), fr.clone()
        consumed = net.complete(lt, rt, fl, fr2, *reg, with_scales=False, consume=True)
    for a, b in ((copied.left, consumed.left), (copied.right_mirrored, consumed.right_mirrored)):
        torch.testing.assert_close(b.full, a.full, rtol=0, atol=0)
    assert (
        torch.equal(lt, left.flip(-1)) and torch.equal(rt, right.flip(-1)) and torch.equal(fr2, fr.flip(-1))
    )


@pytest.mark.skipif(not torch.backends.mkldnn.is_available(), reason="oneDNN fusion needs mkldnn")
def test_the_fused_copy_runs_convolution_and_activation_as_one_primitive(monkeypatch):
    """The copies' conv + leaky ReLU and residual sums run fused (oneDNN post-ops), the
    refinement's first layer as it is (``_refine`` reads it as conv, bn, act), and the fused
    layers compute what the unfused folded ones do."""
    import stereo2view.disparity.model.features as features

    torch.manual_seed(0)
    net = CompletionNet().eval()
    with torch.no_grad():
        _perturb(net, batch_norm=True)
    fast = features.fused_copy(net, torch.float32, keep=("dec2",))
    kinds = {type(m) for m in fast.modules()}
    assert features.ConvLeaky in kinds and features.FusedResBlock in kinds
    assert not any(isinstance(m, features.ConvLeaky) for m in fast.dec2.modules())  # kept
    monkeypatch.setattr(features, "_onednn_fusion_available", lambda: False)
    plain = features.fused_copy(net, torch.float32)
    assert not any(isinstance(m, features.ConvLeaky) for m in plain.modules())
    x = torch.randn(1, 32, 12, 16).contiguous(memory_format=torch.channels_last)
    with torch.no_grad():
        assert isinstance(fast.enc4[1], features.FusedResBlock)
        assert torch.allclose(fast.enc4[1](x), plain.enc4[1](x), atol=1e-5)  # conv, act, conv + sum, act
        x48 = torch.randn(1, 48, 12, 16).contiguous(memory_format=torch.channels_last)
        assert torch.allclose(fast.dec4.reduce(x48), plain.dec4.reduce(x48), atol=1e-5)  # 1x1 conv + act
        e8 = fast.enc8(x)  # stride 2, then residual blocks
        assert e8.is_contiguous(memory_format=torch.channels_last)
        assert torch.allclose(e8, plain.enc8(x), atol=1e-4)


def test_the_refinement_layer_read_as_conv_bn_act_is_not_fused():
    torch.manual_seed(0)
    net = CompletionNet(refine=8).eval()
    net.freeze_for_inference(torch.float32)
    first = net._fast.ref_feat[1]
    assert isinstance(first, torch.nn.Sequential) and isinstance(first[0], torch.nn.Conv2d)


def test_quantiles_by_selection_equal_torch_quantile_bit_for_bit():
    from stereo2view.disparity.model.completion import quantiles

    g = torch.Generator().manual_seed(0)
    q = torch.tensor([0.1, 0.5, 0.9])
    for n in (1, 2, 9, 10, 11, 101, 4096, 65536):
        for ties in (False, True):
            v = torch.randn(n, generator=g) * 10
            v = torch.round(v) if ties else v
            assert torch.equal(quantiles(v, q), torch.quantile(v, q)), (n, ties)
    with pytest.raises(ValueError):
        quantiles(torch.zeros(0), q)


def test_the_fusion_probe_refuses_an_op_that_computes_otherwise(monkeypatch):
    import stereo2view.disparity.model.features as features

    before = features._onednn_fusion_available()
    features._onednn_fusion_available.cache_clear()
    monkeypatch.setattr(features.ConvLeaky, "forward", lambda self, x: torch.zeros_like(x))
    try:
        assert features._onednn_fusion_available() is False
    finally:
        features._onednn_fusion_available.cache_clear()  # the real op again for later tests
        monkeypatch.undo()
    assert features._onednn_fusion_available() is before


@pytest.mark.parametrize("dtype", [torch.float32, torch.bfloat16])
def test_the_compiled_refinement_input_equals_the_torch_layer(dtype):
    """The refinement's first layer by the compiled kernel (warp errors of the luma, the stride-2
    2x2 conv, its activation and the concatenation with the 1/2-scale features in one pass)
    equals the torch path's, maps that leave the frame included; and the whole inference copy
    gives the same maps with and without it."""
    from stereo2view.disparity.model.completion import REFINE_RADIUS, _refine_input_compiled

    torch.manual_seed(0)
    net = CompletionNet(refine=8).eval()
    g = torch.Generator().manual_seed(4)
    img, other = torch.randn(2, 3, 12, 40, generator=g), torch.randn(2, 3, 12, 40, generator=g)
    d = torch.rand(2, 1, 12, 40, generator=g) * 60 - 15  # -15..45 px: matches off both ends
    x2 = torch.randn(2, 8, 6, 20, generator=g).to(dtype)
    with torch.no_grad():
        _perturb(net, batch_norm=True)
        conv = net.ref_feat[1][0]
        luma = img.mean(1, keepdim=True), other.mean(1, keepdim=True)
        err = warp_errors(*luma, d, REFINE_RADIUS)
        wgt = conv.weight.view(conv.out_channels, -1, 2, 2)
        y = torch.nn.functional.conv2d(torch.cat([err, img], 1), wgt, conv.bias, stride=2)
        ref = torch.cat([torch.nn.functional.leaky_relu(y.to(dtype), 0.1), x2], 1)
        got = _refine_input_compiled(img, other, d, conv, 0.1, x2)
        assert got.dtype == dtype and got.is_contiguous(memory_format=torch.channels_last)
        assert (got[:, :8] < 0).any()  # the activation's negative side is exercised
        tol = {"rtol": 1e-5, "atol": 1e-5} if dtype == torch.float32 else {"rtol": 1 / 128, "atol": 1e-5}
        torch.testing.assert_close(got.float(), ref.float(), **tol)  # bf16: one step of rounding at most
        if dtype == torch.bfloat16:  # rounded alike but where a sum sits on a rounding boundary
            assert (got == ref).float().mean() > 0.99
        torch.testing.assert_close(got[:, 8:], x2, rtol=0, atol=0)

        net.freeze_for_inference(dtype)
        inp = _with_other(_inputs(seed=5))
        outs = {}
        for engine in ("torch", "auto"):
            net._fast.engine = engine
            outs[engine] = net(inp, fused=True).full
    tol = 1e-4 if dtype == torch.float32 else 0.05  # bf16: a rounding that flips moves a map a little
    torch.testing.assert_close(outs["auto"], outs["torch"], rtol=0, atol=tol)
    assert (outs["auto"] - outs["torch"]).abs().mean() < 1e-3


def test_the_banded_convex_upsampling_equals_the_whole_frame(monkeypatch):
    """Inference: the weights made and used a few rows at a time give the maps of one pass."""
    from stereo2view.disparity.model import completion

    torch.manual_seed(0)
    net = CompletionNet().eval()
    g = torch.Generator().manual_seed(2)
    x, x2 = torch.randn(1, 1, 11, 17, generator=g), torch.randn(1, 16, 11, 17, generator=g)
    with torch.no_grad():
        _perturb(net)
        net.upmask.weight.mul_(50)  # weights far from the near-nearest start
        whole = convex_upsample2(x, net._upweights(x2))
        for rows in (3, 4, 11):
            monkeypatch.setattr(completion, "CONVEX_ROWS", rows)
            torch.testing.assert_close(net._upsample_banded(x, x2), whole, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("dtype", [torch.float32, torch.bfloat16])
@pytest.mark.parametrize("size", [(5, 7), (1, 1), (2, 9)])
def test_the_compiled_decoder_upsampling_equals_interpolate_and_cat(dtype, size):
    """A decoder's bilinear 2x upsampling and concatenation in one compiled pass: torch's values
    (bf16: the same bits; the four taps' products are exact), borders and 1-px axes included."""
    from stereo2view.disparity.model.completion import _up2_cat_compiled

    h, w = size
    g = torch.Generator().manual_seed(h * 10 + w)
    cl = torch.channels_last
    r = torch.randn(2, 6, h, w, generator=g).to(dtype).contiguous(memory_format=cl)
    skip = torch.randn(2, 5, 2 * h, 2 * w, generator=g).to(dtype).contiguous(memory_format=cl)
    want = torch.cat([torch.nn.functional.interpolate(r, size=(2 * h, 2 * w), mode="bilinear"), skip], 1)
    got = _up2_cat_compiled(r, skip)
    assert got.dtype == dtype and got.is_contiguous(memory_format=cl) and got.shape == want.shape
    torch.testing.assert_close(got.float(), want.float(), rtol=0, atol=1e-6)


def test_the_decoders_use_the_compiled_upsampling_only_where_it_pays(monkeypatch):
    """The inference copy gives the same maps with the compiled decoder steps as with torch's."""
    from stereo2view.disparity.model import completion

    monkeypatch.setattr(completion, "UP2_CAT_MIN_PIXELS", 1)  # every step of a small input
    calls = []
    kernel = completion._up2_cat_compiled
    monkeypatch.setattr(completion, "_up2_cat_compiled", lambda r, s: calls.append(r.shape) or kernel(r, s))
    torch.manual_seed(0)
    net = CompletionNet(refine=8).eval()
    with torch.no_grad():
        _perturb(net, batch_norm=True)
        net.freeze_for_inference(torch.float32)
        inp = _with_other(_inputs(b=1, seed=2))
        net._fast.engine = "torch"
        ref = net(inp, fused=True).full
        assert not calls
        net._fast.engine = "auto"
        got = net(inp, fused=True).full
    assert len(calls) == 4  # dec16, dec8, dec4, dec2
    torch.testing.assert_close(got, ref, rtol=0, atol=1e-4)
    with pytest.raises(ValueError, match="engine"):
        net.engine = "cuda"

"""The `learned` backend (full model) through its public API: contract, strips, devices, weights."""

import numpy as np
import pytest
import torch

from stereo2view.disparity.base import create_backend, list_backends
from stereo2view.disparity.learned import resolve_device
from stereo2view.disparity.lr_maps import confidence_from_lr_torch
from stereo2view.errors import S2VError
from stereo2view.synthetic import synthetic_pair
from stereo2view.types import DisparityRange


@pytest.fixture(scope="module")
def backend():
    return create_backend("learned", device="cpu")


def test_registered_with_shipped_weights(backend):
    assert "learned" in list_backends()
    assert backend.version.startswith("learned_v1@")


@pytest.mark.parametrize("name", ["learned", "sgbm-complete"])
def test_contract_shapes_range_and_masks(name, backend):
    if name != "learned":
        backend = create_backend(name, device="cpu")
    drange = DisparityRange(-24, 24)
    pair, gt = synthetic_pair(200, 96, drange)  # not a multiple of the divisor: padded and cropped
    d = backend.estimate(pair, drange)
    assert d.left.shape == d.right.shape == (96, 200)
    assert d.left.dtype == np.float32 and np.isfinite(d.left).all() and np.isfinite(d.right).all()
    assert d.left.min() >= -24 and d.left.max() <= 24
    assert d.valid.dtype == np.bool_ and 0 <= d.confidence.min() and d.confidence.max() <= 1
    assert d.backend == name and d.range == drange


def test_confidence_is_reliability_times_the_final_maps_agreement():
    import torch

    d_l = torch.full((4, 40), 5.0)
    d_r = d_l.clone()
    d_r[:, 20:25] = 9.0  # the right view disagrees where left pixels 25..29 match (x - 5)
    r = torch.full((4, 40), 0.8)
    c_l, c_r = confidence_from_lr_torch(d_l, d_r, r, r, tol=1.0)
    assert torch.allclose(c_l[:, 6:25], torch.tensor(0.8)) and torch.allclose(c_l[:, 30:], torch.tensor(0.8))
    assert (c_l[:, 26:29] < 1e-3).all()  # 4 px apart: not trusted
    assert (c_l[:, :5] == 0).all()  # the match leaves the right view
    c_m, _ = confidence_from_lr_torch(d_l, d_l.clone(), r, r, tol=1.0, margins=(0, 12))
    assert (c_m[:, :17] == 0).all() and torch.allclose(c_m[:, 17:], torch.tensor(0.8))  # flat margin


def test_filled_pixels_are_not_trusted(backend):
    drange = DisparityRange(8, 24)  # every left pixel x < 8 matches outside the right view
    pair, gt = synthetic_pair(200, 96, drange, seed=1)
    d = backend.estimate(pair, drange)
    outside = d.left > np.arange(200)[None, :] + 0.5  # x - d < -0.5: the match leaves the right view
    assert outside.any() and float(d.confidence[outside].max()) == 0.0
    assert float(np.median(d.confidence)) > 0.3  # most of the frame is trusted


def test_strips_bound_memory_and_agree(backend):
    drange = DisparityRange(-16, 16)
    pair, _ = synthetic_pair(160, 256, drange, seed=3)
    whole = backend.estimate(pair, drange)
    backend.max_pixels, old = 160 * 96, backend.max_pixels
    try:
        strips = backend.estimate(pair, drange)
    finally:
        backend.max_pixels = old
    assert strips.left.shape == whole.left.shape
    assert np.median(np.abs(strips.left - whole.left)) < 1.0


def test_stage_seconds_time_the_last_call_strips_summed(backend):
    drange = DisparityRange(-16, 16)
    pair, _ = synthetic_pair(160, 256, drange, seed=3)
    backend.max_pixels, old = 160 * 96, backend.max_pixels
    try:
        backend.estimate(pair, drange)
    finally:
        backend.max_pixels = old
    stages = backend.stage_seconds
    ran = ["row_fit", "features", "correlation", "completion", "propagation", "occlusion_fill", "median"]
    ran += ["edge_median", "polish", "confidence"]
    assert set(ran) <= set(stages) and all(v >= 0 for v in stages.values())
    assert sum(v for k, v in stages.items() if k != "total") <= stages["total"]
    backend.estimate(*synthetic_pair(64, 48, drange)[:1], drange)  # a new call starts a new count
    assert backend.stage_seconds["total"] < stages["total"]


def test_device_choice():
    assert resolve_device("cpu").type == "cpu"
    assert resolve_device("auto").type in {"cpu", "cuda"}
    with pytest.raises(S2VError, match="device"):
        resolve_device("tpu")
    import torch

    if not torch.cuda.is_available():
        with pytest.raises(S2VError, match="CUDA"):
            resolve_device("cuda")


def test_bf16_and_float32_copies_give_the_same_maps():
    import torch

    drange = DisparityRange(-16, 16)
    pair, _ = synthetic_pair(192, 96, drange, seed=5)
    maps = {}
    for bf16 in (True, False):
        be = create_backend("learned", device="cpu", bf16=bf16)
        assert be.bf16 is bf16 and be.fused
        assert be.net.completion._fast.head32.weight.dtype == (torch.bfloat16 if bf16 else torch.float32)
        maps[bf16] = be.estimate(pair, drange).left
    assert np.median(np.abs(maps[True] - maps[False])) < 0.25


def test_wrong_architecture_is_refused():
    with pytest.raises(S2VError, match="not the full model"):
        create_backend("learned", weights="semidense_v1")


def test_occlusion_fill_replaces_inconsistent_pixels_from_the_background(backend, monkeypatch):
    import torch

    # Hand-made completed maps: background 2 px, a square at 10 px; the right map lacks the
    # square's left-view fattening (columns 20..23 say 10 in the left map only).
    h, w = 32, 64
    d_l = np.full((h, w), 2.0, np.float32)
    d_l[8:24, 20:40] = 10.0
    d_r = np.full((h, w), 2.0, np.float32)
    d_r[8:24, 14:30] = 10.0  # the square seen from the right: x_R = x_L - 10, from column 24
    ones = np.ones((h, w), np.float32)
    run = {
        "d_left": d_l,
        "d_right": d_r,
        "r_left": ones,
        "r_right": ones,
        "valid_left": ones > 0,
        "valid_right": ones > 0,
    }
    monkeypatch.setattr(backend, "_run", lambda *a: {k: torch.from_numpy(v) for k, v in run.items()})
    monkeypatch.setattr(backend, "propagation", (0, 0))  # the fill alone (propagation: its own tests)
    monkeypatch.setattr(backend, "final_median", 0)  # and without the final median (below)
    monkeypatch.setattr(backend, "edge_median", 0)  # and the steps after it
    monkeypatch.setattr(backend, "subpixel", False)
    monkeypatch.setattr(backend, "smooth", 0.0)
    pair, _ = synthetic_pair(w, h, DisparityRange(-16, 16))
    filled = backend.estimate(pair, DisparityRange(-16, 16))
    assert np.all(filled.left[8:24, 20:24] == 2.0)  # fattening: inconsistent, filled from the background
    assert np.all(filled.left[8:24, 24:40] == 10.0)  # the consistent square stays
    monkeypatch.setattr(backend, "occlusion_fill", False)
    assert np.all(backend.estimate(pair, DisparityRange(-16, 16)).left[8:24, 20:24] == 10.0)


def test_speckles_are_filled_even_when_both_views_agree():
    import torch

    from stereo2view.disparity.lr_maps import fill_inconsistent, speckle_mask

    h, w = 48, 96
    ramp = np.tile(np.linspace(-3.0, 5.0, w, dtype=np.float32), (h, 1))  # smooth: no speckle
    d_l = ramp.copy()
    d_l[10:15, 40:45] += 12.0  # a 25-px blob, the same in both maps (left-right consistent)
    d_l[20:40, 60:80] += 12.0  # a 400-px region: an object, kept
    t_l = torch.from_numpy(d_l)
    mask = speckle_mask(t_l, 100, 2.0).numpy()
    assert mask[10:15, 40:45].all() and mask.sum() == 25
    assert not speckle_mask(t_l, 0, 2.0).any()  # window 0: off
    same_l = speckle_mask(t_l + 1000.0, 100, 2.0).numpy()  # shift-free
    np.testing.assert_array_equal(same_l, mask)
    f_l, _ = fill_inconsistent(t_l, t_l.clone(), tol=1e9, speckle_window=100)  # no left-right failures
    assert (f_l.numpy()[10:15, 40:45] < 6.0).all()  # the blob takes its surroundings' values
    np.testing.assert_array_equal(f_l.numpy()[20:40, 60:80], d_l[20:40, 60:80])


def test_torch_left_right_error_matches_the_numpy_one():
    import torch

    from stereo2view.disparity.lr_maps import lr_error_torch
    from stereo2view.disparity.postprocess import lr_error

    rng = np.random.default_rng(1)
    d_l = rng.uniform(-8, 12, (20, 50)).astype(np.float32)
    d_r = (d_l + rng.normal(0, 1, d_l.shape)).astype(np.float32)
    ref_l, ref_r = lr_error(d_l, d_r)
    got_l = lr_error_torch(torch.from_numpy(d_l), torch.from_numpy(d_r), -1).numpy()
    got_r = lr_error_torch(torch.from_numpy(d_r), torch.from_numpy(d_l), +1).numpy()
    for ref, got in ((ref_l, got_l), (ref_r, got_r)):
        assert (np.isinf(ref) == np.isinf(got)).all()
        fin = np.isfinite(ref)
        np.testing.assert_allclose(got[fin], ref[fin], atol=1e-4)


@pytest.mark.parametrize(("sign", "dead"), [(-1, 0), (1, 0), (-1, 7), (1, 7)])
def test_the_compiled_left_right_error_equals_its_torch_reference(sign, dead):
    """Bit for bit, on maps that leave the image, land in a flat margin and look up between
    samples on both sides of the lerp's half (a contiguous float32 CPU map takes the kernel)."""
    import torch

    from stereo2view.disparity.lr_maps import _lr_error_reference, lr_error_torch

    rng = np.random.default_rng(4)
    d_ref = torch.from_numpy(rng.uniform(-30, 30, (16, 64)).astype(np.float32))
    d_other = torch.from_numpy((d_ref.numpy() + rng.normal(0, 1, (16, 64))).astype(np.float32))
    d_ref[4, 6], d_ref[5, 7] = float("inf"), -float("inf")  # both: inf
    ref = _lr_error_reference(d_ref, d_other, sign, dead)
    got = lr_error_torch(d_ref, d_other, sign, dead)
    assert torch.isinf(ref[4:6, 6:8].diagonal()).all() and torch.isfinite(ref).any()
    assert torch.equal(got, ref)
    strided = lr_error_torch(d_ref.t().contiguous().t(), d_other, sign, dead)  # not contiguous: torch
    assert torch.equal(strided, ref)
    d_ref[3, 5] = float("nan")  # torch's gather cannot take it; the kernel calls it undefined
    assert torch.isinf(lr_error_torch(d_ref, d_other, sign, dead)[3, 5])


def test_sgbm_complete_keeps_sgbm_checked_values():
    from stereo2view.disparity.sgbm import SGBMBackend

    drange = DisparityRange(-16, 16)
    pair, _ = synthetic_pair(192, 96, drange, seed=5)
    sg = SGBMBackend().estimate(pair, drange)
    kw = dict(device="cpu", propagation=(0, 0), occlusion_fill=False, final_median=0, edge_median=0)
    kw |= dict(subpixel=False, smooth=0.0)
    kept = create_backend("sgbm-complete", **kw).estimate(pair, drange)
    assert 0.2 < sg.valid.mean() < 1.0  # holes for the completion to fill
    np.testing.assert_array_equal(kept.left[sg.valid], sg.left[sg.valid])
    np.testing.assert_array_equal(kept.right[sg.valid_right], sg.right[sg.valid_right])
    free = create_backend("sgbm-complete", keep_checked=False, **kw).estimate(pair, drange)
    assert not np.array_equal(free.left[sg.valid], sg.left[sg.valid])  # the network's own values


def test_fill_median_smooths_only_the_filled_pixels():
    import torch

    from stereo2view.disparity.lr_maps import fill_inconsistent

    h, w = 40, 60
    d_l = np.zeros((h, w), np.float32)
    d_r = np.zeros((h, w), np.float32)
    d_r[:, 10:19] = 5.0  # left pixels 10..18 (19 on row 15) look up 5 px: they fail the check
    d_l[15], d_r[15] = 0.5, 0.5  # one row borders its failed run with 0.5: a one-row streak
    d_r[15, 10:19] = 5.0
    t_l, t_r = torch.from_numpy(d_l), torch.from_numpy(d_r)
    raw = fill_inconsistent(t_l, t_r, 1.0, median_ksize=0)[0].numpy()
    med = fill_inconsistent(t_l, t_r, 1.0)[0].numpy()
    assert (raw[15, 10:20] == 0.5).all()  # the row fill streaks
    assert (med[15, 12:18] == 0.0).all()  # the median removes it
    outside = np.ones((h, w), bool)
    outside[:, 10:20] = False
    np.testing.assert_array_equal(med[outside], d_l[outside])  # checked pixels keep their values
    with pytest.raises(ValueError, match="median_ksize"):
        fill_inconsistent(t_l, t_r, 1.0, median_ksize=7)


def _network_gives(backend, monkeypatch, d: np.ndarray) -> None:
    """``backend``'s network answers ``d`` for both views (full reliability), and the propagation,
    the occlusion fill and the sub-pixel polish are off: the steps between are tested on a known
    map."""
    import torch

    ones = np.ones(d.shape, np.float32)
    run = {"d_left": d, "d_right": d.copy(), "r_left": ones, "r_right": ones}
    run |= {"valid_left": ones > 0, "valid_right": ones > 0}
    monkeypatch.setattr(backend, "_run", lambda *a: {k: torch.from_numpy(v.copy()) for k, v in run.items()})
    monkeypatch.setattr(backend, "propagation", (0, 0))
    monkeypatch.setattr(backend, "occlusion_fill", False)
    monkeypatch.setattr(backend, "subpixel", False)
    monkeypatch.setattr(backend, "smooth", 0.0)


def test_final_median_removes_isolated_values_and_keeps_objects(backend, monkeypatch):
    h, w = 32, 64
    d = np.full((h, w), 2.0, np.float32)
    d[8:20, 30:42] = 10.0  # an object
    d[25, 10] = 9.0  # an isolated one-pixel choice
    _network_gives(backend, monkeypatch, d)
    pair, _ = synthetic_pair(w, h, DisparityRange(-16, 16))
    out = backend.estimate(pair, DisparityRange(-16, 16)).left
    assert out[25, 10] == 2.0 and (out[10:18, 32:40] == 10.0).all()
    monkeypatch.setattr(backend, "final_median", 0)
    assert backend.estimate(pair, DisparityRange(-16, 16)).left[25, 10] == 9.0
    with pytest.raises(ValueError, match="final_median"):
        create_backend("learned", device="cpu", final_median=7)


def test_support_range_ignores_scattered_matches_and_keeps_small_objects():
    import torch

    from stereo2view.disparity.learned import SUPPORT_MARGIN, support_range

    rng = np.random.default_rng(0)
    scene = rng.normal(5.0, 1.5, 20_000)  # feature px: the scene spans about 0..10
    near = np.full(30, 30.0)  # a small near object: 30 values at one candidate
    stray = rng.integers(-48, 49, 100)  # wrong matches of a wide search, one or two per candidate
    lo, hi = support_range(torch.tensor(np.concatenate([scene, near, stray]), dtype=torch.float32), -48, 48)
    assert lo % 4 == 0 and hi % 4 == 0
    assert -8 <= lo <= scene.min() - SUPPORT_MARGIN + 4 and 30 + SUPPORT_MARGIN <= hi <= 36
    assert support_range(torch.tensor(scene, dtype=torch.float32), 2, 9) == (2, 9)  # within the asked range
    assert support_range(torch.zeros(10), -48, 48) == (-48, 48)  # no evidence: unchanged


def test_a_wider_search_range_gives_the_same_maps(backend):
    """The second correlation pass runs over the candidates the scene uses, so a search range far
    wider than the scene ends on the same candidates as a tight one (quantised ends)."""
    pair, _ = synthetic_pair(256, 128, DisparityRange(2, 18), seed=4)
    tight = backend.estimate(pair, DisparityRange(-16, 32))  # feature candidates -4..8
    wide = backend.estimate(pair, DisparityRange(-100, 100))
    for a, b in ((tight.left, wide.left), (tight.right, wide.right)):
        assert np.mean(np.abs(a - b) > 0.01) < 0.001
    plain = create_backend("learned", device="cpu", narrow_range=False)
    wide_plain = plain.estimate(pair, DisparityRange(-100, 100))
    changed = np.mean(np.abs(tight.left - wide_plain.left) > 0.01)
    assert changed > np.mean(np.abs(tight.left - wide.left) > 0.01)  # without the second pass


def test_full_block_matching_is_an_option_through_the_cli_settings():
    """``--model-option full_block_matching=true`` reaches the backend; off by default."""
    from stereo2view.config import build_config

    cfg = build_config(["a.png", "b.png"], {"model": "learned", "options": ["full_block_matching=true"]})
    b = create_backend("learned", device="cpu", **cfg.disparity.options)
    assert b.full_block_matching is True
    assert create_backend("learned", device="cpu").full_block_matching is False
    pair, gt = synthetic_pair(192, 96, DisparityRange(-12, 12), seed=5)
    d = b.estimate(pair, DisparityRange(-16, 16))
    assert np.isfinite(d.left).all() and np.abs(d.left - gt).mean() < 1.5


def test_edge_median_moves_a_fattened_rim_onto_the_colour_edge(backend, monkeypatch):
    """The last map step (default radius 3, ``--model-option edge_median=0``: off): an object's
    1 px rim goes back to the background where the image says so."""
    from stereo2view.types import StereoPair

    h, w = 32, 64
    img = np.full((h, w, 3), 0.2, np.float32)
    img[8:20, 30:42] = (0.9, 0.6, 0.3)  # the object's colour
    d = np.full((h, w), 2.0, np.float32)
    d[8:20, 29:43] = 10.0  # its map, one column too wide on each side
    _network_gives(backend, monkeypatch, d)
    pair, r = StereoPair(img, img.copy()), DisparityRange(-16, 16)
    assert backend.edge_median == 3
    out = backend.estimate(pair, r).left
    assert (out[11:17, 30:42] == 10.0).all() and (out[11:17, [29, 42]] == 2.0).all()
    monkeypatch.setattr(backend, "edge_median", 0)
    assert (backend.estimate(pair, r).left[11:17, [29, 42]] == 10.0).all()
    with pytest.raises(ValueError, match="edge_median"):
        create_backend("learned", device="cpu", edge_median=-1)
    monkeypatch.setattr(backend, "edge_median", 3)
    monkeypatch.setattr(backend, "edge_step", 8.5)  # the 8 px step no longer counts as an edge
    assert (backend.estimate(pair, r).left[11:17, [29, 42]] == 10.0).all()
    with pytest.raises(ValueError, match="edge_step"):
        create_backend("learned", device="cpu", edge_step=-1)


def test_the_census_greys_are_numpys_channel_mean_bit_for_bit():
    """The propagation's census compares greys, so its ties must not move: the fast channel mean
    equals ``mean(-1)`` exactly (OpenCV's weighted sum does not, and moved dev bad-2 by 0.1 pp)."""
    from stereo2view.disparity.propagation import channel_mean

    rng = np.random.default_rng(0)
    img = (rng.integers(0, 256, (64, 80, 3)) / 255.0).astype(np.float32)
    np.testing.assert_array_equal(channel_mean(img), img.mean(-1))
    assert channel_mean(img).dtype == np.float32


def test_views_with_nan_give_finite_maps():
    """A library caller's pair with NaN samples (files are cleaned when read): the network reads
    them as 0, as sgbm does, instead of failing in a lookup."""
    from stereo2view.types import StereoPair

    r = DisparityRange(-16, 16)
    pair, _ = synthetic_pair(192, 96, r)
    left = pair.left.copy()
    left[10:20, 30:40] = np.nan
    d = create_backend("learned", device="cpu").estimate(StereoPair(left, pair.right), r)
    assert np.isfinite(d.left).all() and np.isfinite(d.right).all() and np.isfinite(d.confidence).all()


def test_the_sub_pixel_polish_moves_a_known_map_toward_the_pair_and_can_be_switched_off(backend, monkeypatch):
    """The last map steps (:mod:`~stereo2view.disparity.subpixel`): the network's map of a
    textured pair, 0.4 px off everywhere, comes back closer to the truth; ``subpixel=False,
    smooth=0`` leave it as it is."""
    import cv2

    from stereo2view.types import StereoPair

    h, w, true_d = 48, 96, 6.0
    rng = np.random.default_rng(3)
    grey = cv2.GaussianBlur(rng.uniform(0, 1, (h, w)).astype(np.float32), (0, 0), 0.8)
    left = np.repeat(grey[:, :, None], 3, axis=2)
    xs, ys = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    right = cv2.remap(left, xs + true_d, ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    pair, r = StereoPair(left, right), DisparityRange(-16, 16)
    _network_gives(backend, monkeypatch, np.full((h, w), true_d + 0.4, np.float32))
    monkeypatch.setattr(backend, "subpixel", True)
    monkeypatch.setattr(backend, "smooth", 3.0)
    out = backend.estimate(pair, r).left[8:-8, 16:-16]
    assert np.median(np.abs(out - true_d)) < 0.1
    monkeypatch.setattr(backend, "subpixel", False)
    monkeypatch.setattr(backend, "smooth", 0.0)
    np.testing.assert_array_equal(backend.estimate(pair, r).left, np.float32(true_d + 0.4))
    with pytest.raises(ValueError, match="smooth"):
        create_backend("learned", device="cpu", smooth=-1)


@pytest.mark.parametrize("dtype", [torch.float32, torch.bfloat16])
def test_the_compiled_network_inputs_equal_the_torch_steps_bit_for_bit(dtype):
    """One pass gives the padded [0, 1] planes and the feature stem's normalised channels-last
    input that ``_to_tensor`` and the normalisation give: NaN, infinities, values outside [0, 1]
    and the replicated padding included."""
    from stereo2view.disparity.learned import _network_inputs, _to_tensor
    from stereo2view.disparity.model.semidense import SemiDenseNet

    rng = np.random.default_rng(3)
    img = rng.uniform(-0.2, 1.2, (37, 45, 3)).astype(np.float32)
    img[3, 4] = (np.nan, np.inf, -np.inf)
    img[5, 6, 0] = -0.0
    net = SemiDenseNet()
    planes, normed = _network_inputs(img, 16, net.mean, net.std, dtype)
    want = _to_tensor(img, 16)
    assert planes.shape == want.shape == (1, 3, 48, 48)
    torch.testing.assert_close(planes, want, rtol=0, atol=0)
    ref = (want - net.mean).div_(net.std).to(dtype).contiguous(memory_format=torch.channels_last)
    assert normed.dtype == dtype and normed.is_contiguous(memory_format=torch.channels_last)
    assert torch.equal(normed.float(), ref.float())

"""Flat margins (bars, floating windows, edge padding) and how the learned backend uses them."""

import numpy as np
import pytest
import torch

from stereo2view.disparity.borders import flat_margin
from stereo2view.disparity.lr_maps import lr_error_torch


def _textured(h=60, w=120, seed=0):
    return np.random.default_rng(seed).random((h, w, 3), dtype=np.float32)


def test_edge_padding_and_noisy_black_bars_are_found():
    img = _textured()
    padded = np.concatenate([np.repeat(img[:, :1], 17, axis=1), img], axis=1)  # 17 columns of edge
    assert flat_margin(padded, "left") >= 18  # the padding and the column it repeats
    assert flat_margin(padded, "right") == 0
    bars = img.copy()
    bars[:, -10:] = 16 / 255 + np.random.default_rng(1).uniform(-1, 1, (60, 10, 1)).astype(np.float32) / 255
    assert flat_margin(bars, "right") == 10
    assert flat_margin(img, "left") == flat_margin(img, "right") == 0


def test_a_flat_region_in_part_of_the_rows_is_no_margin():
    img = _textured()
    img[:40, :50] = 0.5  # a flat sky over two thirds of the rows
    assert flat_margin(img, "left") == 0
    img[:, :50] = 0.5
    assert flat_margin(img, "left") == 50


def test_wide_margins_and_flat_frames_are_measured_whole():
    img = _textured(40, 500)
    for width in (63, 64, 65, 130, 300):
        barred = img.copy()
        barred[:, -width:] = 0.0  # wider than the first columns looked at
        assert flat_margin(barred, "right") == width
    assert flat_margin(np.full((40, 500, 3), 0.25, np.float32), "left") == 500


def test_bad_arguments():
    with pytest.raises(ValueError, match="side"):
        flat_margin(_textured(), "top")
    with pytest.raises(ValueError, match=r"\(H, W, 3\)"):
        flat_margin(_textured()[..., 0], "left")


def test_matches_in_the_margin_fail_the_left_right_check():
    d = torch.full((4, 40), 5.0)
    err = lr_error_torch(d, d.clone(), -1, dead=12)  # left reference: x matches x - 5
    assert torch.isinf(err[:, :17]).all() and (err[:, 17:] == 0).all()
    err_r = lr_error_torch(d, d.clone(), +1, dead=12)  # right reference: x matches x + 5 < 28
    assert (err_r[:, :23] == 0).all() and torch.isinf(err_r[:, 23:]).all()
    assert (lr_error_torch(d, d.clone(), -1)[:, 5:] == 0).all()

"""Automatic range: sparse matches on generated pairs with known signed disparities."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from stereo2view.config import build_config
from stereo2view.disparity.autorange import (
    default_range,
    estimate_range,
    match_disparities,
    matched_points,
    range_with_margin,
)
from stereo2view.synthetic import layered_scene
from stereo2view.types import DisparityRange, StereoPair

D_BACK, D_FRONT = -20, 12


@pytest.fixture(scope="module")
def pair() -> StereoPair:
    left, right, _ = layered_scene(240, 160, D_BACK, D_FRONT, rect=(80, 50, 80, 60), seed=3)
    return StereoPair(left, right)


def test_matches_have_the_signed_shifts(pair):
    d = match_disparities(pair)
    assert d.size > 100
    # nearly every match sits at one of the two true disparities (d = x_L - x_R)
    near = (np.abs(d - D_BACK) <= 1) | (np.abs(d - D_FRONT) <= 1)
    assert near.mean() > 0.95
    assert (np.abs(d - D_BACK) <= 1).sum() > 20 and (np.abs(d - D_FRONT) <= 1).sum() > 20


def test_banded_matching_finds_the_same_row_consistent_matches(pair):
    pl, pr = matched_points(pair, max_dy=2.0)
    bl, br = matched_points(pair, max_dy=2.0, row_band=16)  # bands of 16 rows, 2 rows of reach
    assert len(bl) >= 0.9 * len(pl) > 100
    assert np.abs(bl[:, 1] - br[:, 1]).max() <= 2.0
    d = bl[:, 0] - br[:, 0]
    assert ((np.abs(d - D_BACK) <= 1) | (np.abs(d - D_FRONT) <= 1)).mean() > 0.95
    common = {tuple(p) for p in np.round(pl, 2)} & {tuple(p) for p in np.round(bl, 2)}
    assert len(common) >= 0.85 * len(pl)


@pytest.mark.parametrize("dense_check", [False, True])
def test_range_covers_known_shifts_with_margin(pair, dense_check):
    est = estimate_range([pair], dense_check=dense_check)
    assert not est.fallback and est.frames_used == 1 and est.n_matches > 100
    r = est.range
    # span -20..12 (32 px): margin 0.15 * 32 + 8 = 12.8 px each side, rounded outward
    assert r.dmin <= D_BACK - 12 and r.dmax >= D_FRONT + 12
    assert r.dmin >= D_BACK - 16 and r.dmax <= D_FRONT + 16  # not absurdly wide
    assert float(r.dmin).is_integer() and float(r.dmax).is_integer()
    assert "auto range" in est.describe() and "1 frame" in est.describe()


def test_margin_rule_by_hand():
    assert range_with_margin(-10.0, 10.0, 1000) == DisparityRange(-21, 21)  # 0.15 * 20 + 8 = 11
    assert range_with_margin(-10.2, 9.1, 1000, margin=0.0, margin_px=0.0) == DisparityRange(-11, 10)
    assert range_with_margin(-400.0, 400.0, 500) == DisparityRange(-250, 250)  # clamped to +-W/2


def test_too_few_matches_falls_back_with_a_warning(caplog):
    flat = np.full((64, 96, 3), 0.5, np.float32)
    with caplog.at_level(logging.WARNING, logger="stereo2view.disparity.autorange"):
        est = estimate_range([StereoPair(flat, flat.copy())])
    assert est.fallback and est.range == default_range(96) == DisparityRange(-24, 24)
    assert "fallback" in est.describe() and "only 0 feature matches" in est.reason
    assert any("fallback" in r.getMessage() for r in caplog.records)
    custom = DisparityRange(-5, 50)
    assert estimate_range([StereoPair(flat, flat.copy())], fallback=custom).range == custom
    none = estimate_range([])
    assert none.fallback and none.frames_used == 0


def test_auto_setting_means_no_fixed_range():
    assert build_config(["in.mp4"], {"range": "auto"}).disparity.range is None
    assert build_config(["in.mp4"], {}).disparity.range is None
    assert build_config(["in.mp4"], {"range": (-5, 9)}).disparity.range == DisparityRange(-5, 9)

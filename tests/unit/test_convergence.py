"""Convergence (HIT) and the depth budget: hand-computed cases (issue 9, item 4)."""

from __future__ import annotations

import numpy as np
import pytest

from stereo2view.config import build_config
from stereo2view.convergence import auto_convergence, budget_positions, shift_view, view_shift
from stereo2view.errors import S2VError
from stereo2view.types import View


def test_auto_convergence_picks_the_nearest_large_object():
    rng = np.random.default_rng(0)
    far = rng.normal(-20, 1.0, 6000)  # background, 60 %
    near = rng.normal(15, 1.0, 3000)  # a large object in front, 30 %
    specks = rng.normal(40, 0.5, 300)  # small and nearest: 3 %, not "large"
    c = auto_convergence(np.concatenate([far, near, specks]))
    assert c == pytest.approx(15, abs=0.5)
    assert auto_convergence(rng.uniform(0, 200, 5000)) == pytest.approx(100, abs=5)  # no peak: median


def test_budget_narrows_about_the_centre_and_never_widens():
    d = np.linspace(0, 100, 1001)  # parallel cameras: d in 0..100, p1 = 1, p99 = 99
    pos, s = budget_positions((0.0, 1.0), d, width=1000, convergence=50, max_pct=2.0)
    assert s == pytest.approx(0.40, abs=0.011)  # 20 px allowed / 49 px worst, rounded down
    assert pos[0] + pos[1] == pytest.approx(1.0) and pos[1] - pos[0] == pytest.approx(s)
    assert budget_positions((0.25, 0.75), d, 1000, 50, 10.0) == ((0.25, 0.75), 1.0)


def test_shift_view_moves_the_picture_and_marks_the_new_columns():
    img = np.zeros((2, 6, 3), np.float32)
    img[:, 2] = 1.0
    out = shift_view(View(img, np.zeros((2, 6), bool), 1.0), view_shift(1.0, 4.0))  # +2 px
    assert np.argmax(out.image[0, :, 0]) == 4 and out.holes[:, :2].all() and not out.holes[:, 2:].any()


def test_settings_parse_px_auto_and_percent(tmp_path):
    cfg = build_config([tmp_path / "m.mp4"], {"convergence": "auto", "max_parallax": "2%"})
    assert cfg.views.convergence == "auto" and cfg.views.max_parallax == 2.0
    assert build_config([tmp_path / "m.mp4"], {"convergence": "-12.5"}).views.convergence == -12.5
    with pytest.raises(S2VError, match="max_parallax"):
        build_config([tmp_path / "m.mp4"], {"max_parallax": "-1%"})

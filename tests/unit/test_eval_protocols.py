"""Disparity protocols: shift/range bookkeeping checked with a tiny brute-force matcher."""

import cv2
import numpy as np
import pytest

from stereo2view.evaluation.datasets import EvalSample
from stereo2view.evaluation.disparity_eval import evaluate_sample, mean_tree, protocol_input, shift_pair
from stereo2view.synthetic import synthetic_pair
from stereo2view.types import Disparity, DisparityRange


class BruteForce:
    """Integer SAD block matching over the signed range, d = x_L - x_R (test double)."""

    name, version = "brute", "test"

    @staticmethod
    def _match(ref, other, dmin, dmax, sign):
        h, w = ref.shape[:2]
        best = np.full((h, w), np.inf)
        disp = np.zeros((h, w), np.float32)
        xs = np.arange(w)
        for d in range(int(np.ceil(dmin)), int(np.floor(dmax)) + 1):
            xo = xs + sign * d  # column in the other view
            inside = (xo >= 0) & (xo < w)
            diff = np.abs(ref - other[:, np.clip(xo, 0, w - 1)]).sum(2)
            cost = cv2.blur(diff, (5, 5))
            cost[:, ~inside] = np.inf
            better = cost < best
            best[better], disp[better] = cost[better], d
        return disp, np.isfinite(best)

    def estimate(self, pair, drange):
        dl, vl = self._match(pair.left, pair.right, drange.dmin, drange.dmax, -1)
        dr, vr = self._match(pair.right, pair.left, drange.dmin, drange.dmax, +1)
        return Disparity(dl, dr, vl.astype(np.float32), vl, vr.astype(np.float32), vr, drange, self.name)


@pytest.fixture(scope="module")
def sample():
    pair, gt = synthetic_pair(72, 40, DisparityRange(0, 12), seed=3)
    gt = np.rint(gt).astype(np.float32)  # the synthetic GT is integer here
    nocc = np.ones(gt.shape, bool)
    return EvalSample("syn", "synthetic", pair, gt, nocc, DisparityRange(0, 14))


def test_shift_pair_keeps_every_column():
    pair, _ = synthetic_pair(32, 16, DisparityRange(0, 4))
    s = shift_pair(pair, 5)
    assert s.width == 37
    np.testing.assert_array_equal(s.left[:, :32], pair.left)
    np.testing.assert_array_equal(s.right[:, 5:], pair.right)
    with pytest.raises(ValueError):
        shift_pair(pair, -1)


def test_protocol_inputs(sample):
    _, r, s = protocol_input(sample, "plain")
    assert (r.dmin, r.dmax, s) == (0, 14, 0)
    pair, r, s = protocol_input(sample, "shift")
    assert s == 7 and (r.dmin, r.dmax) == (-7, 7) and pair.width == 72 + 7
    _, r, s = protocol_input(sample, "range", wide_range=192)
    assert (r.dmin, r.dmax, s) == (-71, 71, 0)  # clamped to the 72 px image


def test_protocols_agree_on_same_pixels(sample):
    rec = evaluate_sample(BruteForce(), sample, ("plain", "shift", "range"))
    plain = rec["plain"]["dense"]["noc"]
    assert plain["bad2"] < 15.0
    # shift: prediction + s compared with the unshifted GT; a sign slip would give ~100 % bad
    assert rec["shift"]["dense"]["noc"]["npx"] == plain["npx"]
    assert rec["shift"]["delta_bad2"]["dense_noc"] < 3.0
    assert rec["range"]["range"] == [-71, 71]
    assert set(rec["range"]["delta_bad2"]) == {"dense_all", "dense_noc", "common_all", "common_noc"}
    assert "delta_bad2" not in rec["plain"]


def test_mean_tree():
    m = mean_tree([{"a": {"x": 1.0}, "r": [0, 1]}, {"a": {"x": 3.0, "y": float("nan")}}])
    assert m["a"]["x"] == 2.0 and np.isnan(m["a"]["y"]) and "r" not in m

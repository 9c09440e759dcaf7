"""The learned semi-dense backend through the CLI: signed accuracy, EXR mask, range shift."""

from __future__ import annotations

import numpy as np
import pytest
from integration_media import D_BACK, D_FRONT, RANGE

from stereo2view.evaluation.metrics import disparity_metrics
from stereo2view.io.exr import read_exr


def _run(cli, media, tmp_path, *extra):
    r = cli(
        media["pair_left"],
        media["pair_right"],
        "--model",
        "semidense",
        *extra,
        "--export",
        "disparity,confidence",
        "-o",
        tmp_path,
        "-q",
    )
    assert r.rc == 0, r.stderr
    ch, header = read_exr(tmp_path / "pair.000000.exr")
    return ch, header


def test_semidense_signed_accuracy_and_mask(cli, media, gt, tmp_path):
    ch, header = _run(cli, media, tmp_path, *RANGE)
    d = -ch["disparityL.x"]
    truth = gt(0)
    valid = ch["mask.L"] > 0.5
    assert 0.4 < valid.mean() < 1.0  # semi-dense: the occluded strip is rejected
    m = disparity_metrics(d, truth, valid=valid)
    assert m["bad2"] < 10.0, m
    front, back = truth == D_FRONT, truth == D_BACK
    assert abs(np.median(d[front & valid]) - D_FRONT) < 1.0
    assert abs(np.median(d[back & valid]) - D_BACK) < 1.0
    assert "semidense" in str(header.get("stereo2view/backend", ""))


@pytest.mark.parametrize("rng", [("-24", "24"), ("-12", "20")])
def test_semidense_other_ranges_give_the_same_answer(cli, media, gt, tmp_path, rng):
    ch, _ = _run(cli, media, tmp_path, "--range", *rng)
    d = -ch["disparityL.x"]
    truth = gt(0)
    valid = ch["mask.L"] > 0.5
    assert abs(np.median(d[(truth == D_FRONT) & valid]) - D_FRONT) < 1.0
    assert abs(np.median(d[(truth == D_BACK) & valid]) - D_BACK) < 1.0

"""The contract every registered disparity backend keeps (run over ``list_backends()``):
shapes and dtypes, the sign convention ``d = x_L - x_R`` in both maps, results inside the search
range, confidence in [0, 1] and boolean validity masks that cover textured content."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from stereo2view.disparity.base import create_backend, list_backends
from stereo2view.errors import RangeError
from stereo2view.types import DisparityRange, StereoPair

H, W = 64, 128
RANGE = DisparityRange(-16, 16)


def shifted_pair(d: int) -> StereoPair:
    """A textured plane at constant disparity ``d``: ``left(x) = right(x - d)``."""
    rng = np.random.default_rng(3)
    pad = 32
    tex = cv2.GaussianBlur(rng.uniform(0, 1, (H, W + 2 * pad, 3)).astype(np.float32), (0, 0), 1.2)
    tex = (tex - tex.min()) / (tex.max() - tex.min())
    x = np.arange(W) + pad
    return StereoPair(np.ascontiguousarray(tex[:, x]), np.ascontiguousarray(tex[:, x + d]))


@pytest.fixture(scope="module", params=sorted(list_backends()))
def backend(request):
    return request.param, create_backend(request.param)


@pytest.mark.parametrize("d", [-7, 6])
def test_shapes_sign_range_and_masks(backend, d):
    name, be = backend
    disp = be.estimate(shifted_pair(d), RANGE)
    assert disp.backend == name and disp.range == RANGE
    for m in (disp.left, disp.right, disp.confidence, disp.confidence_right):
        assert m.shape == (H, W) and m.dtype == np.float32 and np.isfinite(m).all()
    for m in (disp.valid, disp.valid_right):
        assert m.shape == (H, W) and m.dtype == np.bool_
    assert 0 <= disp.confidence.min() and disp.confidence.max() <= 1
    assert 0 <= disp.confidence_right.min() and disp.confidence_right.max() <= 1
    inner = np.zeros((H, W), bool)
    inner[8:-8, 24:-24] = True  # away from the borders a constant shift leaves visible everywhere
    for dmap, valid in ((disp.left, disp.valid), (disp.right, disp.valid_right)):
        ok = valid & inner
        assert ok.mean() > 0.5 * inner.mean(), f"{name}: too few valid pixels"
        assert np.median(dmap[ok]) == pytest.approx(d, abs=1.0)  # same sign in both maps
        assert RANGE.dmin - 1 <= dmap[valid].min() and dmap[valid].max() <= RANGE.dmax + 1


def test_range_wider_than_the_image_is_a_range_error(backend):
    _, be = backend
    with pytest.raises(RangeError, match="wider than the image"):
        be.estimate(shifted_pair(0), DisparityRange(-200, 200))

"""Float frames to the encoders' integers: numpy's clip-scale-round, bit for bit, in one pass."""

import numpy as np
import pytest

from stereo2view.io.quantize import quantize


@pytest.mark.parametrize(("dtype", "top"), [(np.uint8, 255.0), (np.uint16, 65535.0)])
def test_quantize_equals_numpys_clip_scale_round(dtype, top):
    rng = np.random.default_rng(1)
    img = rng.random((37, 53, 3), dtype=np.float32) * 1.4 - 0.2  # out-of-range values too
    img[0, :6, 0] = [np.nan, np.inf, -np.inf, 1.0, 0.0, 0.5 / top]  # a rounding tie as well
    ref = (np.clip(np.nan_to_num(img, nan=0.0), 0.0, 1.0) * np.float32(top) + np.float32(0.5)).astype(dtype)
    got = quantize(img, dtype)
    assert got.dtype == dtype and got.shape == img.shape
    np.testing.assert_array_equal(got, ref)
    assert list(got[0, :5, 0]) == [0, top, 0, top, 0]


def test_quantize_takes_float64_and_refuses_other_targets():
    img = np.linspace(0, 1, 11)[None, :]
    assert quantize(img, np.uint8)[0].tolist() == [0, 26, 51, 77, 102, 128, 153, 179, 204, 230, 255]
    with pytest.raises(ValueError, match="uint8 or numpy.uint16"):
        quantize(img, np.int32)  # type: ignore[arg-type]

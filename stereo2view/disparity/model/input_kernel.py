"""Compiled network input (numba): a view as the learned chain's two tensors in one pass.

:func:`.learned._to_tensor` clips an ``(H, W, 3)`` view to ``[0, 1]`` (NaN as 0), moves it to
``(1, 3, Hp, Wp)`` and pads it to the network's divisor by replication; the feature net's copy then
normalises it (``(x - mean) / std``), rounds it to its dtype and lays it out channels-last: five
passes over a 1080p frame's 25 MB. :func:`input_kernel` writes both from the view in one: the
clipped planes (the completion reads them) and the normalised channels-last copy (the feature
stem's input, float32 or bf16 bit patterns rounded to nearest even), with the same float32 steps,
so the same values bit for bit.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .completion_kernel import _to_bf16

__all__ = ["input_kernel"]


@njit(cache=True, nogil=True)
def input_kernel(img, mean, std, bf16, y0, y1, planes, normed):
    """Rows ``[y0, y1)`` of ``planes`` ``(3, Hp, Wp)`` float32 (``img`` ``(H, W, 3)`` float32
    clipped to ``[0, 1]``, NaN as 0, edge rows and columns replicated past ``H``/``W``) and of
    ``normed`` ``(Hp, Wp, 3)``: ``(planes - mean) / std`` per channel, float32 or bf16 bit patterns
    (uint16) where ``bf16``."""
    h, w, _ = img.shape
    wp = planes.shape[2]
    row = np.empty(wp * 3, np.float32)
    bits = row.view(np.uint32)
    for y in range(y0, y1):
        src = img[min(y, h - 1)]
        for x in range(wp):
            s = src[min(x, w - 1)]
            for c in range(3):
                v = s[c]
                v = v if v >= np.float32(0.0) else np.float32(0.0)  # np.fmax(v, 0): NaN -> 0
                v = v if v <= np.float32(1.0) else np.float32(1.0)
                planes[c, y, x] = v
                row[3 * x + c] = (v - mean[c]) / std[c]
        out = normed[y].reshape(wp * 3)
        if bf16:
            for i in range(wp * 3):
                out[i] = _to_bf16(bits[i])
        else:
            for i in range(wp * 3):
                out[i] = row[i]

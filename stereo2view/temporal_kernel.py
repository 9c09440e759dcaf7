"""Compiled blend of the temporal filter (numba): the last step of
:func:`stereo2view.temporal._step`, the history weights and the new map and weight of every pixel
in one pass (numpy: a dozen full-size passes, 1080p about 35 ms a map; here about 5).

numba has no vectorised ``exp``, so :func:`_exp_row` is one: Cephes' ``expf`` (range reduction
by ``ln 2`` in two parts, a degree-5 polynomial on ``|r| <= ln 2 / 2``, the power of two added to
the exponent bits), accurate to about 1 float32 ulp; 0 below -87 (numpy gives a denormal there:
a history weight under 1e-38 either way). The rest is the reference's float32 arithmetic, so the
maps agree with numpy's to rounding (``tests/unit/test_temporal.py``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["blend"]

_LOG2E = np.float32(1.44269504088896341)
_LN2_HI = np.float32(0.693359375)  # ln 2 = _LN2_HI + _LN2_LO; _LN2_HI * n is exact
_LN2_LO = np.float32(-2.12194440e-4)
_P = (  # Cephes expf: exp(r) = 1 + r + r^2 P(r)
    np.float32(1.9875691500e-4),
    np.float32(1.3981999507e-3),
    np.float32(8.3334519073e-3),
    np.float32(4.1665795894e-2),
    np.float32(1.6666665459e-1),
    np.float32(5.0000001201e-1),
)


@njit(cache=True, nogil=True)
def _exp_row(x, out, k):
    """``out = exp(x)`` for float32 rows ``x <= 0`` (0 below -87); ``k``: int32 scratch. Two
    branch-free passes, both vectorised."""
    n = x.shape[0]
    p0, p1, p2, p3, p4, p5 = _P
    one, lo = np.float32(1.0), np.float32(-87.0)
    for i in range(n):
        v = max(x[i], lo)
        m = np.floor(v * _LOG2E + np.float32(0.5))
        r = (v - m * _LN2_HI) - m * _LN2_LO
        p = ((((p0 * r + p1) * r + p2) * r + p3) * r + p4) * r + p5
        out[i] = (one + r + r * r * p) * (x[i] >= lo)
        k[i] = np.int32(m) << 23
    bits = out.view(np.int32)
    for i in range(n):  # times 2^m: m added to the exponent (0 stays 0)
        bits[i] = (bits[i] + k[i]) * (bits[i] != 0)


@njit(cache=True, nogil=True)
def blend(change, d, conf, d_prev, w_prev, inv_change, floor, memory, y0, y1, out, w_out):
    """Rows ``[y0, y1)`` (all ``(H, W)`` float32): ``c = max(conf, floor)``,
    ``h = exp(-(change * inv_change)^2 / 2) * w_prev``, ``out = (h d_prev + c d) / (h + c)``,
    ``w_out = min(h + c, memory)``."""
    w = d.shape[1]
    z = np.empty(w, np.float32)
    s = np.empty(w, np.float32)
    k = np.empty(w, np.int32)
    inv, fl, mem, half = np.float32(inv_change), np.float32(floor), np.float32(memory), np.float32(-0.5)
    for y in range(y0, y1):
        ch, dd, cf, dp, wp = change[y], d[y], conf[y], d_prev[y], w_prev[y]
        for x in range(w):
            t = ch[x] * inv
            z[x] = half * (t * t)
        _exp_row(z, s, k)
        o, wo = out[y], w_out[y]
        for x in range(w):
            c = max(cf[x], fl)
            h = s[x] * wp[x]
            o[x] = (h * dp[x] + c * dd[x]) / (h + c)
            wo[x] = min(h + c, mem)

"""Compiled stage-1 correlation and regression (numba): :func:`.semidense.regress` of the
:func:`.semidense.cost_volumes` cost, one pixel at a time, the cost volume never built.

Per reference pixel ``x`` of row ``y`` the ``D = kmax - kmin + 1`` candidate costs
``c(k) = s * <ref(y, x), oth(y, x + step * k)>`` (``step = -1``: left reference, the match of ``x``
is ``x - k``; ``step = +1``: right reference, ``x + k``) go into a buffer of ``D`` floats, ``-inf``
where the match falls outside the ``valid_width`` real columns; then the argmax (the first of
equal maxima), the 3-tap sub-pixel offset and the reliability over the softmax window of
``RELIABILITY_WINDOW`` candidates each side, as :func:`.semidense.regress` computes them. The
torch path builds the ``(B, D, h, w)`` volume in row chunks (band matmuls, a gather, a mask, a
max, a window gather, exp) and reads it several times; here each pixel's costs stay in cache.

The values equal the torch path's to float32 rounding (the dot products sum in another order);
an argmax can differ where two candidates tie within that rounding. The kernel runs on the
calling thread and releases the GIL: the two reference views run side by side.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["regress_kernel"]


@njit(cache=True, nogil=True, fastmath=True)
def _dot(a, b):
    s = np.float32(0.0)
    for c in range(a.shape[0]):
        s += a[c] * b[c]
    return s


@njit(cache=True, nogil=True)
def regress_kernel(ref, oth, kmin, kmax, step, scale, valid_width, window, disp, rel):
    """Fill ``disp`` (feature px, ``kmin + argmax + offset``) and ``rel`` (in [0, 1]), both
    ``(h, w)`` float32, from channels-last features ``ref``, ``oth`` ``(h, w, C)`` float32.
    Columns with no candidate inside ``[0, valid_width)`` get 0 and 0."""
    h, w, _ = ref.shape
    n = kmax - kmin + 1
    cost = np.empty(n, np.float32)
    neg_inf = np.float32(-np.inf)
    scale32 = np.float32(scale)
    for y in range(h):
        for x in range(w):
            a = ref[y, x]
            best = neg_inf
            bi = -1
            # Candidates whose match lies inside: i in [lo, hi), from 0 <= x + step*(kmin+i) < vw.
            if step < 0:
                lo = max(0, x - valid_width + 1 - kmin)
                hi = min(n, x - kmin + 1)
            else:
                lo = max(0, -x - kmin)
                hi = min(n, valid_width - x - kmin)
            for i in range(n):
                cost[i] = neg_inf
            for i in range(lo, hi):
                v = _dot(a, oth[y, x + step * (kmin + i)]) * scale32
                cost[i] = v
                if v > best:
                    best = v
                    bi = i
            if bi < 0:  # no candidate inside the image
                disp[y, x] = 0.0
                rel[y, x] = 0.0
                continue
            total = 0.0
            p_m = 0.0
            p_p = 0.0
            for t in range(max(0, bi - window), min(n, bi + window + 1)):
                e = math.exp(cost[t] - best)  # 0 for outside candidates
                total += e
                if t == bi - 1:
                    p_m = e
                elif t == bi + 1:
                    p_p = e
            p_0 = 1.0 / total
            p_m /= total
            p_p /= total
            s = p_m + p_0 + p_p
            disp[y, x] = bi + kmin + (p_p - p_m) / max(s, 1e-8)
            rel[y, x] = s

"""Both views' maps checked against each other, on torch tensors: the left-right error, the
confidence it implies, speckles, the occlusion fill and a median (the learned chain's steps after
the propagation, as sgbm's own).

Disparity ``d = x_L - x_R`` px at input resolution; a left-referenced map's match of ``x`` is
``x - d`` (``sign = -1``), a right-referenced one's ``x + d`` (``+1``). Maps ``(H, W)``.
"""

from __future__ import annotations

import cv2
import numpy as np
import torch
from numba import njit

from ..threads import in_parallel
from .model.completion import fill_background_torch
from .postprocess import FILL_MEDIAN, check_median_ksize
from .sgbm import SPECKLE_RANGE

__all__ = ["confidence_from_lr_torch", "fill_inconsistent", "lr_error_torch", "median_torch", "speckle_mask"]


def lr_error_torch(d_ref: torch.Tensor, d_other: torch.Tensor, sign: int, dead: int = 0) -> torch.Tensor:
    """``|d_ref(x) - d_other(x + sign * d_ref(x))|`` (linear lookup along the row), ``inf`` where
    the match falls outside the image or within ``dead`` columns of the side it leaves by (the
    other view's flat margin, :mod:`.borders`); ``(H, W)`` maps without NaN. Left reference:
    ``sign=-1`` (the match of ``x`` is ``x - d``), right reference ``+1``; as
    :func:`~.postprocess.lr_error`. On the CPU, float32 ``(H, W)`` maps take the compiled pass
    (:func:`_lr_error_kernel`, the same float32 steps); :func:`_lr_error_reference` is its
    reference."""
    if _compiled(d_ref, d_other):
        out = np.empty(tuple(d_ref.shape), np.float32)
        lo, hi = (dead, d_ref.shape[-1]) if sign < 0 else (0, d_ref.shape[-1] - dead)
        _lr_error_kernel(d_ref.numpy(), d_other.numpy(), float(sign), float(lo), float(hi), out)
        return torch.from_numpy(out)
    return _lr_error_reference(d_ref, d_other, sign, dead)


def _compiled(*maps: torch.Tensor) -> bool:
    return all(
        m.device.type == "cpu" and m.dtype == torch.float32 and m.dim() == 2 and not m.requires_grad
        for m in maps
    ) and all(m.is_contiguous() for m in maps)


@njit(cache=True, nogil=True, fastmath={"contract"})  # fused multiply-adds, as torch's lerp
def _lr_error_kernel(ref, other, sign, lo, hi, out):
    """:func:`_lr_error_reference` pixel by pixel into ``out``, in its float32 steps (torch's
    ``lerp``: ``a + t (b - a)`` below ``t = 0.5``, ``b - (b - a)(1 - t)`` from it)."""
    h, w = ref.shape
    s = np.float32(sign)
    lo32, hi32 = np.float32(lo - 0.5), np.float32(hi - 0.5)
    top = np.float32(w - 1)
    one, half = np.float32(1.0), np.float32(0.5)
    inf = np.float32(np.inf)
    for y in range(h):
        row, oth, dst = ref[y], other[y], out[y]
        for x in range(w):
            r = row[x]
            pos = np.float32(x) + s * r
            inside = pos >= lo32 and pos <= hi32  # False for NaN
            if not inside:
                pos = np.float32(0.0)  # any column: the lookup is discarded (NaN must not index)
            pos = min(max(pos, np.float32(0.0)), top)
            x0 = np.floor(pos)
            i0 = np.uint64(x0)
            t = pos - x0
            a = oth[i0]
            b = oth[min(i0 + np.uint64(1), np.uint64(w - 1))]
            # both branches of the lerp, then a select: t is random, a branch mispredicts half the time
            low, high = a + t * (b - a), b - (b - a) * (one - t)
            err = abs(r - (low if t < half else high))
            dst[x] = err if inside else inf


def _lr_error_reference(d_ref: torch.Tensor, d_other: torch.Tensor, sign: int, dead: int = 0) -> torch.Tensor:
    """:func:`lr_error_torch` in torch's whole-map steps (any device)."""
    w = d_ref.shape[-1]
    pos = torch.arange(w, device=d_ref.device, dtype=d_ref.dtype) + sign * d_ref
    lo, hi = (dead, w) if sign < 0 else (0, w - dead)
    inside = (pos >= lo - 0.5) & (pos <= hi - 0.5)
    pos = pos.clamp(0, w - 1)
    x0 = pos.floor()
    i0 = x0.long()
    v = torch.lerp(d_other.gather(-1, i0), d_other.gather(-1, (i0 + 1).clamp(max=w - 1)), pos - x0)
    return torch.where(inside, (d_ref - v).abs(), torch.full_like(d_ref, float("inf")))


def _lr_errors(
    d_left: torch.Tensor, d_right: torch.Tensor, margins: tuple[int, int]
) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`lr_error_torch` of both views (``margins`` as :func:`fill_inconsistent`'s), side by
    side: the compiled lookup drops the GIL."""
    left, right = in_parallel(
        lambda: lr_error_torch(d_left, d_right, -1, margins[1]),
        lambda: lr_error_torch(d_right, d_left, +1, margins[0]),
    )
    return left, right


def confidence_from_lr_torch(
    d_left: torch.Tensor,
    d_right: torch.Tensor,
    r_left: torch.Tensor,
    r_right: torch.Tensor,
    tol: float,
    margins: tuple[int, int] = (0, 0),
) -> tuple[torch.Tensor, torch.Tensor]:
    """Confidence of the final ``(H, W)`` maps: stage 1's reliability ``r`` times the left-right
    agreement of the final maps, ``exp(-0.5 (err / tol)^2)`` (as sgbm's), 0 where the match
    leaves the other view or lands in its flat margin."""
    err_l, err_r = _lr_errors(d_left, d_right, margins)
    c_l, c_r = (torch.exp(-0.5 * torch.square(e / tol)).nan_to_num(0.0) for e in (err_l, err_r))
    return r_left * c_l, r_right * c_r


def speckle_mask(d: torch.Tensor, window: int, max_diff: float) -> torch.Tensor:
    """``(H, W)`` bool, True on the speckles of the map ``d`` (px): 4-connected regions of fewer
    than ``window`` pixels whose neighbours step by at most ``max_diff`` px inside the region and
    by more at its border (OpenCV's speckle filter, in 1/16 px as sgbm runs it)."""
    # numpy, not torch: this runs on a side thread (:func:`~stereo2view.threads.in_parallel`)
    q16 = np.round(d.float().cpu().numpy() * np.float32(16))
    q = q16 - q16.min() + np.float32(1)  # >= 1: 0 marks the speckles
    if window <= 0 or q.max() > np.iinfo(np.int16).max:  # off, or a span of > 2,000 px: no test
        return torch.zeros(d.shape, dtype=torch.bool, device=d.device)
    a = q.astype(np.int16)
    cv2.filterSpeckles(a, 0, window, round(16 * max_diff))
    return torch.from_numpy(a == 0).to(d.device)


def median_torch(d: torch.Tensor, ksize: int) -> torch.Tensor:
    """``(H, W)`` map after a ``ksize`` (3 or 5) median, edges replicated (OpenCV's)."""
    out = cv2.medianBlur(np.ascontiguousarray(d.float().cpu().numpy()), ksize)
    return torch.from_numpy(out).to(d.device, d.dtype)


def fill_inconsistent(
    d_left: torch.Tensor,
    d_right: torch.Tensor,
    tol: float,
    speckle_window: int = 0,
    speckle_range: float = SPECKLE_RANGE,
    margins: tuple[int, int] = (0, 0),
    median_ksize: int = FILL_MEDIAN,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Both ``(H, W)`` maps with every pixel that fails the left-right check (``tol`` px), or lies
    on a speckle (:func:`speckle_mask`; ``speckle_window = 0``: none), replaced by the row-wise
    background fill of the others (the farther bordering value), then a ``median_ksize`` median
    over the replaced pixels (0 or 1: none), as sgbm's fill. ``margins``: flat-margin widths at
    the right side of the left view and the left side of the right view (:mod:`.borders`): a
    match there fails the check."""
    check_median_ksize(median_ksize)
    spk_l, spk_r = in_parallel(  # OpenCV's speckle filter is one thread; it drops the GIL
        lambda: speckle_mask(d_left, speckle_window, speckle_range),
        lambda: speckle_mask(d_right, speckle_window, speckle_range),
    )
    err_l, err_r = _lr_errors(d_left, d_right, margins)
    ok_l = (err_l <= tol) & ~spk_l
    ok_r = (err_r <= tol) & ~spk_r
    ok = torch.stack([ok_l, ok_r])
    filled = fill_background_torch(torch.stack([d_left, d_right]), ok)
    if median_ksize > 1:
        med = torch.stack(  # OpenCV's median of a float map is one thread
            in_parallel(
                lambda: median_torch(filled[0], median_ksize), lambda: median_torch(filled[1], median_ksize)
            )
        )
        filled = torch.where(ok, filled, med)
    return filled[0], filled[1]

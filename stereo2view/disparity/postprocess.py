"""Backend-independent disparity post-processing: left-right check, background filling, confidence.

Pure numpy/OpenCV functions shared by the classical and learned backends.

Convention (project-wide): ``d = x_L - x_R`` in px at input resolution. A left-referenced map holds
``d_left(x_L)``, a right-referenced map ``d_right(x_R) = x_L - x_R`` (same sign: one point has the
same ``d`` in both maps). Larger ``d`` is nearer, whatever its sign, so "background" is the smaller
value. Maps are ``(H, W)`` float32; invalid samples may be NaN.
"""

from __future__ import annotations

import logging

import cv2
import numpy as np
from numba import njit

logger = logging.getLogger(__name__)

__all__ = [
    "FILL_MEDIAN",
    "bordering_valid",
    "check_median_ksize",
    "lr_error",
    "lr_check",
    "fill_from_background",
    "row_fill",
    "confidence_from_lr",
]

FILL_MEDIAN = 5  # median size over the filled pixels: removes the row-to-row streaks of a row fill
MEDIAN_SIZES = (0, 1, 3, 5)  # what cv2.medianBlur takes for float maps (0, 1: no median)


def check_median_ksize(ksize: int, name: str = "median_ksize") -> None:
    """Raise ``ValueError`` unless ``ksize`` is one of :data:`MEDIAN_SIZES`."""
    if ksize not in MEDIAN_SIZES:
        raise ValueError(f"{name} must be 0, 1, 3 or 5, got {ksize}")


def bordering_valid(valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For ``(..., W)`` bool masks, the column of the nearest valid pixel at or left of each pixel
    (-1: none) and at or right of it (``W``: none), int64, along the last axis."""
    w = valid.shape[-1]
    cols = np.arange(w)
    left = np.maximum.accumulate(np.where(valid, cols, -1), axis=-1)
    right = np.minimum.accumulate(np.where(valid, cols, w)[..., ::-1], axis=-1)[..., ::-1]
    return left, right


def _check_pair(d_left: np.ndarray, d_right: np.ndarray) -> None:
    for name, m in (("d_left", d_left), ("d_right", d_right)):
        if not isinstance(m, np.ndarray) or m.ndim != 2:
            raise ValueError(f"{name} must be an (H, W) array, got shape {getattr(m, 'shape', None)}")
    if d_left.shape != d_right.shape:
        raise ValueError(f"d_left and d_right differ in shape: {d_left.shape} vs {d_right.shape}")


def _lookup_error(d_ref: np.ndarray, d_other: np.ndarray, sign: float) -> np.ndarray:
    """|d_ref(x) - d_other(x + sign * d_ref(x))| with linear sub-pixel lookup, inf where undefined.

    The lookup falls back to the nearest sample when one of the two bracketing samples is NaN
    (so a valid pixel beside an invalid one can still be checked) and is inf out of the image.
    Compiled (:func:`_lookup_error_kernel`, one pass in float64); :func:`_lookup_error_numpy` is
    its reference, with the same result.
    """
    both32 = d_ref.dtype == np.float32 and d_other.dtype == np.float32
    dtype = np.float32 if both32 else np.float64  # float64 maps (ground truth) keep their digits
    ref = np.ascontiguousarray(d_ref, dtype=dtype)
    other = np.ascontiguousarray(d_other, dtype=dtype)
    out = np.empty(ref.shape, np.float32)
    _lookup_error_kernel(ref, other, float(sign), out)
    return out


@njit(cache=True, nogil=True)
def _lookup_error_kernel(ref, other, sign, out):
    """:func:`_lookup_error_numpy` pixel by pixel into ``out`` (the same float64 steps)."""
    h, w = ref.shape
    for y in range(h):
        for x in range(w):
            r = np.float64(ref[y, x])
            xs = x + sign * r
            if not (np.isfinite(xs) and xs >= -0.5 and xs <= w - 0.5):
                out[y, x] = np.inf
                continue
            xq = min(max(xs, 0.0), w - 1.0)
            x0 = np.int64(np.floor(xq))
            x1 = min(x0 + 1, w - 1)
            a = xq - x0
            v0 = np.float64(other[y, x0])
            v1 = np.float64(other[y, x1])
            val = (1.0 - a) * v0 + a * v1
            if not np.isfinite(val):
                val = v0 if a < 0.5 else v1
                if not np.isfinite(val):
                    val = v1 if a < 0.5 else v0
            err = abs(r - val)
            out[y, x] = err if np.isfinite(err) else np.inf


def _lookup_error_numpy(d_ref: np.ndarray, d_other: np.ndarray, sign: float) -> np.ndarray:
    """:func:`_lookup_error` in whole-array numpy steps (the reference of the compiled one)."""
    h, w = d_ref.shape
    ref = d_ref.astype(np.float64)
    other = d_other.astype(np.float64)
    xs = np.arange(w, dtype=np.float64)[None, :] + sign * ref  # (H, W) position in the other view
    inside = np.isfinite(xs) & (xs >= -0.5) & (xs <= w - 0.5)
    xq = np.clip(np.nan_to_num(xs, nan=0.0), 0.0, w - 1.0)
    x0 = np.floor(xq).astype(np.intp)
    x1 = np.minimum(x0 + 1, w - 1)
    a = xq - x0
    rows = np.arange(h)[:, None]
    v0 = other[rows, x0]
    v1 = other[rows, x1]
    lin = (1.0 - a) * v0 + a * v1
    nearest = np.where(a < 0.5, v0, v1)
    nearest = np.where(np.isfinite(nearest), nearest, np.where(a < 0.5, v1, v0))
    val = np.where(np.isfinite(lin), lin, nearest)
    err = np.abs(ref - val)
    err[~inside | ~np.isfinite(err)] = np.inf
    return err.astype(np.float32)


def lr_error(d_left: np.ndarray, d_right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Left-right consistency errors, px, float32 ``(H, W)`` each, ``inf`` where undefined.

    ``err_left(x) = |d_left(x) - d_right(x - d_left(x))|`` and
    ``err_right(x) = |d_right(x) - d_left(x + d_right(x))|`` (linear sub-pixel lookup). Undefined:
    NaN input, or the matching position outside the image.
    """
    _check_pair(d_left, d_right)
    return _lookup_error(d_left, d_right, -1.0), _lookup_error(d_right, d_left, +1.0)


def lr_check(d_left: np.ndarray, d_right: np.ndarray, tol: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Left-right consistency check.

    Args:
        d_left: ``(H, W)`` left-referenced ``d = x_L - x_R``, px; NaN = no estimate.
        d_right: ``(H, W)`` right-referenced ``d_right(x_R) = x_L - x_R``, px; NaN = no estimate.
        tol: largest accepted disagreement, px (> 0).

    Returns:
        ``(valid_left, valid_right)``, bool ``(H, W)``: left pixel ``x`` is valid iff
        ``|d_left(x) - d_right(x - d_left(x))| <= tol`` (sub-pixel lookup), right pixel ``x`` iff
        ``|d_right(x) - d_left(x + d_right(x))| <= tol``. Matches outside the image are invalid.
    """
    if not tol > 0:
        raise ValueError(f"lr_check tolerance must be > 0, got {tol}")
    err_l, err_r = lr_error(d_left, d_right)
    return err_l <= tol, err_r <= tol


def confidence_from_lr(
    d_left: np.ndarray, d_right: np.ndarray, valid: np.ndarray | None = None, tol: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """Confidence in ``[0, 1]`` from the left-right disagreement, float32 ``(H, W)`` for each view.

    ``conf = exp(-0.5 * (err / tol)^2)`` with ``err`` from :func:`lr_error`, 0 where undefined.
    ``valid``: optional ``(valid_left, valid_right)`` masks (e.g. from :func:`lr_check` combined
    with range checks); confidence is 0 outside them.
    """
    if not tol > 0:
        raise ValueError(f"confidence tolerance must be > 0, got {tol}")
    err_l, err_r = lr_error(d_left, d_right)
    out = []
    for i, err in enumerate((err_l, err_r)):
        with np.errstate(over="ignore", invalid="ignore"):
            c = np.exp(-0.5 * np.square(err / tol))
        c[~np.isfinite(err)] = 0.0
        if valid is not None:
            m = valid[i]
            if m.shape != err.shape or m.dtype != np.bool_:
                raise ValueError(f"valid mask {i} must be bool {err.shape}, got {m.dtype} {m.shape}")
            c[~m] = 0.0
        out.append(c.astype(np.float32))
    return out[0], out[1]


@njit(cache=True, nogil=True)
def row_fill(d, valid):
    """``(B, h, w)`` float maps and bool masks -> per pixel the smaller (farther) of the nearest
    valid values left and right of it along its row (its own where valid), ``inf`` where neither
    side has one: the background fill's core, compiled (one pass each way along a row)."""
    b, h, w = d.shape
    out = np.empty_like(d)
    inf = np.float32(np.inf)
    for i in range(b):
        for y in range(h):
            last = inf
            for x in range(w):
                if valid[i, y, x]:
                    last = d[i, y, x]
                out[i, y, x] = last
            last = inf
            for x in range(w - 1, -1, -1):
                if valid[i, y, x]:
                    last = d[i, y, x]
                if last < out[i, y, x]:
                    out[i, y, x] = last
    return out


def _fill_rows(d: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Row-wise background fill; rows without a valid pixel are left NaN. ``d`` float64 (H, W)."""
    filled = row_fill(np.ascontiguousarray(d)[None], np.ascontiguousarray(valid)[None])[0]
    filled[np.isinf(filled)] = np.nan  # no valid neighbour on either side (the valid are finite)
    return np.where(valid, d, filled)


def fill_from_background(d: np.ndarray, valid: np.ndarray, median_ksize: int = FILL_MEDIAN) -> np.ndarray:
    """Fill invalid disparities from the background side.

    Args:
        d: ``(H, W)`` disparity (left- or right-referenced, ``d = x_L - x_R``, px); values under
            ``~valid`` are ignored (may be NaN).
        valid: ``(H, W)`` bool, True where ``d`` is trusted.
        median_ksize: median filter size (0/1 = off, else 3 or 5) applied to the filled pixels
            only, to remove row-to-row streaks.

    Returns:
        Dense float32 ``(H, W)``: each invalid run along a row takes the smaller (farther) of its
        two bordering valid values; a run touching the frame border takes its one neighbour. Rows
        with no valid pixel are filled by the same rule down the columns; with no valid pixel at
        all the map is 0 (a warning is logged). Valid pixels are returned unchanged.
    """
    if not isinstance(d, np.ndarray) or d.ndim != 2:
        raise ValueError(f"disparity must be an (H, W) array, got shape {getattr(d, 'shape', None)}")
    if not isinstance(valid, np.ndarray) or valid.shape != d.shape or valid.dtype != np.bool_:
        raise ValueError(f"valid mask must be a bool array of shape {d.shape}")
    check_median_ksize(median_ksize)
    src = d.astype(np.float64)
    valid = valid & np.isfinite(src)
    if valid.all():
        return d.astype(np.float32, copy=True)
    if not valid.any():
        logger.warning("no valid disparity to fill from; returning a zero map")
        return np.zeros(d.shape, np.float32)
    out = _fill_rows(src, valid)
    empty_rows = ~valid.any(axis=1)
    if empty_rows.any():
        col_valid = np.broadcast_to(~empty_rows[:, None], d.shape)  # type: ignore[index]
        out = _fill_rows(out.T, np.ascontiguousarray(col_valid.T)).T
    out = out.astype(np.float32)
    if median_ksize > 1:
        med = cv2.medianBlur(out, median_ksize)
        out = np.where(valid, out, med).astype(np.float32)
    return out

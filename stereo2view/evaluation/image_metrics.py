"""Image quality metrics for synthesized views: PSNR and SSIM (numpy + cv2).

Convention: images are ``(H, W, 3)`` float32 RGB in ``[0, 1]`` (peak 1.0); masks are ``(H, W)``
bool, True = scored.

* PSNR: ``10 log10(1 / MSE)``, the MSE taken over all channels of the scored pixels.
* SSIM: Wang et al. 2004 on **luminance** ``Y = 0.299 R + 0.587 G + 0.114 B`` (BT.601), an
  11x11 Gaussian window with sigma 1.5, ``K1 = 0.01``, ``K2 = 0.03``, population (co)variances,
  borders reflected (``cv2.BORDER_REFLECT``). The score is the mean of the SSIM map over the
  scored pixels. On the interior (5 px in from each border) it equals scikit-image's
  ``structural_similarity(gaussian_weights=True, sigma=1.5, use_sample_covariance=False,
  data_range=1)``.
"""

from __future__ import annotations

import cv2
import numpy as np

_LUMA = np.array([0.299, 0.587, 0.114], dtype=np.float64)
SSIM_WINDOW = 11
SSIM_SIGMA = 1.5


def _check_pair(a: np.ndarray, b: np.ndarray, mask: np.ndarray | None) -> None:
    if a.shape != b.shape or a.ndim != 3 or a.shape[2] != 3:
        raise ValueError(f"images must be equal (H, W, 3) shapes, got {a.shape} and {b.shape}")
    if mask is not None and (mask.shape != a.shape[:2] or mask.dtype != np.bool_):
        raise ValueError(f"mask must be a bool array of shape {a.shape[:2]}")


def luminance(img: np.ndarray) -> np.ndarray:
    """BT.601 luma of an ``(H, W, 3)`` RGB image, ``(H, W)`` float64."""
    return img.astype(np.float64) @ _LUMA


def psnr(a: np.ndarray, b: np.ndarray, mask: np.ndarray | None = None) -> float:
    """PSNR in dB (peak 1.0) over ``mask`` (all pixels if None); ``inf`` for identical images."""
    _check_pair(a, b, mask)
    diff2 = (a.astype(np.float64) - b.astype(np.float64)) ** 2  # (H, W, 3)
    sel = diff2 if mask is None else diff2[mask]
    if sel.size == 0:
        return float("nan")
    mse = float(sel.mean())
    return float("inf") if mse == 0 else float(10.0 * np.log10(1.0 / mse))


def ssim_map(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per-pixel SSIM of the luminances of two RGB images, ``(H, W)`` float64."""
    _check_pair(a, b, None)
    x, y = luminance(a), luminance(b)
    c1, c2 = 0.01**2, 0.03**2

    def blur(z: np.ndarray) -> np.ndarray:
        return cv2.GaussianBlur(z, (SSIM_WINDOW, SSIM_WINDOW), SSIM_SIGMA, borderType=cv2.BORDER_REFLECT)

    mx, my = blur(x), blur(y)
    vx = blur(x * x) - mx * mx
    vy = blur(y * y) - my * my
    cxy = blur(x * y) - mx * my
    return ((2 * mx * my + c1) * (2 * cxy + c2)) / ((mx * mx + my * my + c1) * (vx + vy + c2))


def ssim(a: np.ndarray, b: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Mean SSIM (luminance, see module docstring) over ``mask`` (all pixels if None)."""
    _check_pair(a, b, mask)
    m = ssim_map(a, b)
    sel = m if mask is None else m[mask]
    return float(sel.mean()) if sel.size else float("nan")

"""Typed values passed between the pipeline stages.

Conventions (project-wide, see docs/architecture.md, "Conventions"):

* Images are ``(H, W, C)`` ``float32`` arrays, RGB, values as stored in the source scaled to
  ``[0, 1]`` for integer inputs (8/16-bit) and kept as-is for float inputs (EXR). ``C`` is 3
  (grey inputs are expanded). The source sample type is remembered in ``StereoPair.dtype`` so
  outputs can be written back at the input bit depth.
* Disparity ``d = x_left - x_right`` in pixels at input resolution, referenced to the left view
  unless a name says otherwise: ``right`` maps hold ``d_right(x_R) = x_L - x_R``. Larger ``d`` is
  nearer to the viewer, whatever its sign (3D movies have both signs).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import RangeError


def check_image(img: np.ndarray, name: str = "image") -> None:
    """Raise ``ValueError`` unless ``img`` is an ``(H, W, 3)`` float32 array."""
    if not isinstance(img, np.ndarray) or img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"{name} must be an (H, W, 3) array, got shape {getattr(img, 'shape', None)}")
    if img.dtype != np.float32:
        raise ValueError(f"{name} must be float32, got {img.dtype}")


def check_map(m: np.ndarray, shape: tuple[int, int], name: str, dtype=np.float32) -> None:
    """Raise ``ValueError`` unless ``m`` is an ``(H, W)`` array of ``dtype`` with the given shape."""
    if not isinstance(m, np.ndarray) or m.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {getattr(m, 'shape', None)}")
    if m.dtype != dtype:
        raise ValueError(f"{name} must be {np.dtype(dtype)}, got {m.dtype}")


@dataclass(frozen=True)
class DisparityRange:
    """Signed search range ``[dmin, dmax]`` in pixels at input resolution, ``d = x_L - x_R``."""

    dmin: float
    dmax: float

    def __post_init__(self) -> None:
        if not (np.isfinite(self.dmin) and np.isfinite(self.dmax)):
            raise ValueError(f"disparity range must be finite, got {self.dmin}..{self.dmax}")
        if self.dmin >= self.dmax:
            raise ValueError(f"disparity range MIN must be < MAX, got {self.dmin}..{self.dmax}")

    @property
    def width(self) -> float:
        return self.dmax - self.dmin

    def check_fits(self, image_width: int) -> None:
        """Raise :class:`~stereo2view.errors.RangeError` if the range cannot be searched in an
        image this wide (a user-facing error: the range and the image are the user's)."""
        if max(abs(self.dmin), abs(self.dmax)) >= image_width:
            raise RangeError(
                f"disparity range {self.dmin:g}..{self.dmax:g} is wider than the image ({image_width} px)"
            )

    def __str__(self) -> str:
        return f"{self.dmin:g}..{self.dmax:g}"


@dataclass(frozen=True)
class StereoPair:
    """One rectified stereo frame.

    ``left``/``right``: ``(H, W, 3)`` float32 (see module docstring), same shape.
    ``index``: frame number in the source (0-based). ``dtype``: the source sample type
    (``uint8``, ``uint16``, ``float16`` or ``float32``) used when writing frames back.
    ``repeated``: the source frame ``index`` could not be decoded and this is the previous good
    frame in its place (``--on-bad-frame repeat``).
    """

    left: np.ndarray
    right: np.ndarray
    index: int = 0
    dtype: np.dtype = field(default_factory=lambda: np.dtype(np.uint8))
    time: float | None = None  # presentation time in seconds, for video sources
    repeated: bool = False

    def __post_init__(self) -> None:
        check_image(self.left, "left view")
        check_image(self.right, "right view")
        if self.left.shape != self.right.shape:
            raise ValueError(
                f"left and right views differ in size: {self.left.shape[1]}x{self.left.shape[0]} "
                f"vs {self.right.shape[1]}x{self.right.shape[0]}"
            )

    @property
    def height(self) -> int:
        return self.left.shape[0]

    @property
    def width(self) -> int:
        return self.left.shape[1]


@dataclass(frozen=True)
class Disparity:
    """Disparity estimate for one stereo pair.

    All maps are ``(H, W)`` at input resolution.

    * ``left``: dense (holes filled) ``d = x_L - x_R`` for each left pixel, float32, px.
    * ``right``: dense ``d_right(x_R) = x_L - x_R`` for each right pixel, float32, px (same sign
      as ``left``: a point has the same ``d`` in both maps).
    * ``confidence``/``confidence_right``: float32 in ``[0, 1]``.
    * ``valid``/``valid_right``: bool, True where the estimate passed the backend's checks
      (left-right consistency, reliability threshold) before filling.
    * ``range``: the search range used; ``backend``/``version``: what produced it.
    """

    left: np.ndarray
    right: np.ndarray
    confidence: np.ndarray
    valid: np.ndarray
    confidence_right: np.ndarray
    valid_right: np.ndarray
    range: DisparityRange
    backend: str
    version: str = ""

    def __post_init__(self) -> None:
        shape = self.left.shape
        if self.left.ndim != 2:
            raise ValueError(f"disparity must be (H, W), got {shape}")
        check_map(self.left, shape, "left disparity")
        check_map(self.right, shape, "right disparity")
        check_map(self.confidence, shape, "confidence")
        check_map(self.confidence_right, shape, "right confidence")
        check_map(self.valid, shape, "valid mask", dtype=np.bool_)
        check_map(self.valid_right, shape, "right valid mask", dtype=np.bool_)

    @property
    def shape(self) -> tuple[int, int]:
        return self.left.shape  # type: ignore[return-value]


@dataclass(frozen=True)
class View:
    """A synthesized view at ``position`` (0 = left view, 1 = right view, outside extrapolates).

    ``image``: ``(H, W, 3)`` float32. ``holes``: ``(H, W)`` bool, True where neither source view
    was visible and the pixel was filled.
    """

    image: np.ndarray
    holes: np.ndarray
    position: float

"""Generated benchmark clips: scikit-image's motorcycle pair, panned, as an SBS H.264 + AAC file.

The right view is shifted by ``shift`` px so that disparities are signed; each frame is a window
moving across the (upscaled) pair, so consecutive frames differ as in a slow pan.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np


def pan_clip(path: Path, frames: int, width: int, height: int, shift: int = 40) -> Path:
    """Write (once: an existing ``path`` is reused) ``frames`` SBS frames of ``2*width x height``."""
    from skimage import data

    from stereo2view.samples import _shift_right, write_sbs_video

    if path.exists():
        return path
    left, right, _ = data.stereo_motorcycle()
    scale = max((width + 2 * shift) / left.shape[1], height / left.shape[0]) * 1.15
    left = cv2.resize(left, None, fx=scale, fy=scale, interpolation=cv2.INTER_CUBIC)
    right = _shift_right(cv2.resize(right, None, fx=scale, fy=scale, interpolation=cv2.INTER_CUBIC), shift)
    span = left.shape[1] - width - shift
    # a back-and-forth pan, so a long clip does not repeat one frame for ever
    phase = np.linspace(0.0, max(1.0, frames / 240.0) * np.pi, frames)
    x0 = (shift + (0.5 - 0.5 * np.cos(phase)) * span).astype(int)
    y0 = (left.shape[0] - height) // 2

    def gen() -> Iterator[np.ndarray]:
        for x in x0:
            yield np.concatenate(
                [left[y0 : y0 + height, x : x + width], right[y0 : y0 + height, x : x + width]], 1
            )

    tmp = path.with_name(path.stem + ".tmp" + path.suffix)
    write_sbs_video(tmp, gen(), crf=20)
    tmp.replace(path)
    return path

"""Tiny synthetic stereo media for tests and demos (no external data needed).

Everything here is deterministic and small: meant for 64x48-sized frames and a dozen frames.
"""

from __future__ import annotations

import os
from fractions import Fraction
from pathlib import Path

import av
import numpy as np

__all__ = ["stereo_frame_pair", "write_test_video"]


def stereo_frame_pair(index: int, width: int, height: int, shift: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """A ``(height, width, 3)`` float32 left/right pair: a gradient background with a bright
    square whose left-view position moves with ``index``; in the right view the square sits
    ``shift`` px further left, i.e. ``d = x_L - x_R = shift`` on the square, 0 elsewhere."""
    y, x = np.mgrid[0:height, 0:width].astype(np.float32)
    base = np.stack(
        [x / max(1, width - 1), y / max(1, height - 1), np.full_like(x, 0.25)], axis=-1
    )  # (H, W, 3)
    left, right = base.copy(), base.copy()
    s = max(2, min(width, height) // 4)
    x0 = (index * 2) % max(1, width - s - shift) + shift
    y0 = height // 2 - s // 2
    left[y0 : y0 + s, x0 : x0 + s] = 1.0
    right[y0 : y0 + s, x0 - shift : x0 - shift + s] = 1.0
    return left, right


def write_test_video(
    path: str | os.PathLike[str],
    frames: np.ndarray | list[np.ndarray],
    fps: int | Fraction = 24,
    audio: bool = False,
    sample_rate: int = 48000,
    stream_metadata: dict[str, str] | None = None,
    codec: str = "libx264",
) -> Path:
    """Encode ``frames`` (each ``(H, W, 3)`` float32 in [0, 1], even ``H`` and ``W``) to ``path``
    (format by extension), optionally with a 440 Hz stereo sine AAC track as long as the video.

    ``stream_metadata`` are video stream tags (e.g. ``{"stereo_mode": "left_right"}`` for mkv).
    Written directly (not atomically): test helper only.
    """
    p = Path(path)
    frames = list(frames)
    h, w = frames[0].shape[:2]
    with av.open(str(p), mode="w") as out:
        vs = out.add_stream(codec, rate=fps)
        vs.width, vs.height, vs.pix_fmt = w, h, "yuv420p"
        for k, v in (stream_metadata or {}).items():
            vs.metadata[k] = v
        ast = None
        if audio:
            ast = out.add_stream("aac", rate=sample_rate)
            ast.layout = "stereo"
        for img in frames:
            u8 = (np.clip(img, 0, 1) * 255 + 0.5).astype(np.uint8)
            for pkt in vs.encode(av.VideoFrame.from_ndarray(u8, format="rgb24")):
                out.mux(pkt)
        for pkt in vs.encode():
            out.mux(pkt)
        if ast is not None:
            n = int(round(len(frames) / float(fps) * sample_rate))
            t = np.arange(n) / sample_rate
            tone = (0.3 * np.sin(2 * np.pi * 440.0 * t)).astype(np.float32)
            for i in range(0, n, 1024):
                chunk = np.ascontiguousarray(np.stack([tone[i : i + 1024]] * 2))  # (2, n) planar
                af = av.AudioFrame.from_ndarray(chunk, format="fltp", layout="stereo")
                af.sample_rate, af.pts = sample_rate, i
                for pkt in ast.encode(af):
                    out.mux(pkt)
            for pkt in ast.encode():
                out.mux(pkt)
    return p

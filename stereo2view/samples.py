"""Embedded sample media with known ground truth (used by ``make demo`` and the tests).

* :func:`make_motorcycle_clip` turns scikit-image's ``stereo_motorcycle`` (Middlebury 2014,
  shipped inside the scikit-image wheel) into a short SBS movie: a slow horizontal pan of a crop
  window over both views, with the right view shifted by ``shift`` px so the disparities are
  signed (``d' = d - shift``, e.g. ``7..60 -> -23..+30`` for ``shift = 30``), plus a generated
  AAC audio track. The ground truth is saved beside it (:class:`SampleTruth`).
* the generated scenes for tests live in :mod:`stereo2view.synthetic`.
* :func:`write_sbs_video` muxes frames (and optionally a sine-tone AAC track) into a video.

Convention: ``d = x_L - x_R`` in px, referenced to the left view; ``inf`` = unknown.
"""

from __future__ import annotations

import logging
import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import S2VError

log = logging.getLogger(__name__)

__all__ = [
    "SampleTruth",
    "make_motorcycle_clip",
    "make_motorcycle_pair",
    "load_truth",
    "write_sbs_video",
]


def _motorcycle() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(left uint8 (H,W,3), right uint8, disparity float32 (H,W), inf = unknown)``."""
    try:
        from skimage import data
    except ImportError:  # pragma: no cover - scikit-image is a dev/demo dependency
        raise S2VError("the embedded sample needs scikit-image: pip install 'stereo2view[demo]'") from None
    left, right, disp = data.stereo_motorcycle()
    return left, right, disp.astype(np.float32)


def _shift_right(img: np.ndarray, shift: int, fill=0) -> np.ndarray:
    """``out[:, x] = img[:, x - shift]`` (content moves right by ``shift``), edges filled."""
    out = np.full_like(img, fill)
    w = img.shape[1]
    if shift >= 0:
        out[:, shift:] = img[:, : w - shift]
    else:
        out[:, :shift] = img[:, -shift:]
    return out


@dataclass(frozen=True)
class SampleTruth:
    """Ground truth of a generated clip: ``disparity`` of the full (shifted) scene and, per frame,
    the crop window ``(x0, y0, width, height)``: frame ``i``'s left-view GT is
    ``disparity[y0:y0+h, x0[i]:x0[i]+w]``."""

    disparity: np.ndarray  # (H_full, W_full) float32, inf = unknown, already includes the shift
    x0: np.ndarray  # (N,) int
    y0: int
    width: int
    height: int
    shift: int

    def frame(self, i: int) -> np.ndarray:
        x = int(self.x0[i])
        return self.disparity[self.y0 : self.y0 + self.height, x : x + self.width]

    def save(self, path: Path) -> None:
        np.savez_compressed(
            path,
            disparity=self.disparity,
            x0=self.x0,
            y0=self.y0,
            width=self.width,
            height=self.height,
            shift=self.shift,
        )


def load_truth(path: str | Path) -> SampleTruth:
    """Load a ``*_gt.npz`` written by :func:`make_motorcycle_clip` / :func:`make_motorcycle_pair`."""
    with np.load(path) as z:
        return SampleTruth(
            z["disparity"], z["x0"], int(z["y0"]), int(z["width"]), int(z["height"]), int(z["shift"])
        )


def write_sbs_video(
    path: str | Path,
    frames: Iterable[np.ndarray],
    fps: int = 24,
    audio: bool = True,
    codec: str = "libx264",
    crf: int = 12,
    stereo_mode: str | None = None,
) -> Path:
    """Encode ``frames`` (uint8 RGB ``(H, W, 3)``, even ``H`` and ``W``) into ``path``.

    With ``audio``, a stereo 440/660 Hz AAC tone of the clip's length is muxed in.
    ``stereo_mode`` sets the Matroska ``stereo_mode`` tag (e.g. ``left_right``) for ``.mkv``.
    One writer for generated media: :func:`stereo2view.synthetic.write_test_video`.
    """
    from .synthetic import write_test_video

    return write_test_video(
        path,
        frames,
        fps,
        audio=audio,
        codec=codec,
        crf=crf,
        stream_metadata={"stereo_mode": stereo_mode} if stereo_mode else None,
        tones=(440.0, 660.0),
        amplitude=0.2,
    )


def _pan_windows(n: int, full_w: int, width: int, shift: int) -> np.ndarray:
    lo = max(0, shift)
    hi = full_w - width - max(0, -shift)
    if hi < lo:
        raise S2VError(f"crop {width} px + shift {shift} does not fit the {full_w} px sample")
    return np.round(np.linspace(lo, hi, n)).astype(np.int64) if n > 1 else np.array([lo])


def make_motorcycle_clip(
    out_dir: str | Path,
    frames: int = 36,
    width: int = 400,
    height: int = 300,
    shift: int = 30,
    fps: int = 24,
    audio: bool = True,
    name: str = "motorcycle_SBS",
) -> tuple[Path, Path]:
    """Write ``<out_dir>/<name>.mp4`` (full SBS, ``2*width x height``, ``frames`` frames at
    ``fps``) and ``<name>_gt.npz``; returns both paths.

    The crop window pans left to right over the scene; the right view is shifted right by
    ``shift`` px before cropping, so ``d' = d - shift`` (signed).
    """
    if width % 2 or height % 2:
        raise S2VError("sample width and height must be even")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    left, right, disp = _motorcycle()
    full_h, full_w = disp.shape
    right = _shift_right(right, shift)
    y0 = max(0, (full_h - height) // 2)
    x0 = _pan_windows(frames, full_w, width, shift)
    truth = SampleTruth(disp - shift, x0, y0, width, height, shift)

    def sbs():
        for x in x0:
            sl = np.s_[y0 : y0 + height, x : x + width]
            yield np.concatenate([left[sl], right[sl]], axis=1)

    video = write_sbs_video(out_dir / f"{name}.mp4", sbs(), fps=fps, audio=audio)
    gt = out_dir / f"{name}_gt.npz"
    truth.save(gt)
    log.info(
        "sample clip %s (%d frames, %dx%d per eye, d = %.1f..%.1f)",
        video,
        frames,
        width,
        height,
        float(np.min(truth.disparity[np.isfinite(truth.disparity)])),
        float(np.max(truth.disparity[np.isfinite(truth.disparity)])),
    )
    return video, gt


def make_motorcycle_pair(out_dir: str | Path, shift: int = 0, scale: int = 1) -> tuple[Path, Path, Path]:
    """Write the full motorcycle pair ``motorcycle[_s{shift}]_L.png``/``_R.png`` (right view
    shifted by ``shift`` px, optionally downscaled by an integer ``scale``) and its ``_gt.npz``."""
    import cv2

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    left, right, disp = _motorcycle()
    right = _shift_right(right, shift)
    disp = disp - shift
    if scale > 1:
        h, w = disp.shape
        size = (w // scale, h // scale)
        left = cv2.resize(left, size, interpolation=cv2.INTER_AREA)
        right = cv2.resize(right, size, interpolation=cv2.INTER_AREA)
        disp = cv2.resize(disp, size, interpolation=cv2.INTER_NEAREST) / scale
    stem = f"motorcycle_s{shift}" if shift else "motorcycle"
    paths = out_dir / f"{stem}_L.png", out_dir / f"{stem}_R.png", out_dir / f"{stem}_gt.npz"
    cv2.imwrite(str(paths[0]), left[:, :, ::-1])
    cv2.imwrite(str(paths[1]), right[:, :, ::-1])
    h, w = disp.shape
    SampleTruth(disp.astype(np.float32), np.array([0]), 0, w, h, shift).save(paths[2])
    return paths


def score_exports(
    exr_dir: str | Path, name: str, truth: SampleTruth, frames: Iterable[int]
) -> dict[str, float]:
    """EPE / bad-2 (and the rest of :func:`~stereo2view.evaluation.metrics.disparity_metrics`) of the
    exported ``<exr_dir>/<name>.<frame:06d>.exr`` left disparities against ``truth``, averaged
    over ``frames`` (``d = -disparityL.x``)."""
    from .evaluation.metrics import disparity_metrics
    from .io.exr import read_exr

    rows = []
    for i in frames:
        channels, _ = read_exr(Path(exr_dir) / f"{name}.{i:06d}.exr")
        rows.append(disparity_metrics(-channels["disparityL.x"], truth.frame(i)))
    if not rows:
        raise S2VError(f"no EXR frames to score in {exr_dir}")
    return {k: float(np.mean([r[k] for r in rows])) for k in rows[0]}


def _main(argv: Sequence[str]) -> int:
    """``python -m stereo2view.samples make DIR`` | ``score EXR_DIR GT_NPZ`` (used by ``make demo``)."""
    usage = "usage: python -m stereo2view.samples make DIR | score EXR_DIR GT_NPZ"
    if len(argv) == 2 and argv[0] == "make":
        video, gt = make_motorcycle_clip(argv[1])
        print(video)
        return 0
    if len(argv) == 3 and argv[0] == "score":
        truth = load_truth(argv[2])
        name = Path(argv[2]).name.removesuffix("_gt.npz")
        m = score_exports(argv[1], name, truth, range(len(truth.x0)))
        print(
            f"disparity vs ground truth over {len(truth.x0)} frames: EPE {m['epe']:.2f} px, "
            f"bad-2.0 {m['bad2']:.1f} %, D1 {m['d1']:.1f} % (known-GT pixels, occlusions included)"
        )
        return 0
    print(usage, file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))

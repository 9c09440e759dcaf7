"""Generated stereo media with exact signed ground truth: the one home of the synthetic scenes,
textures and test videos used by the tests, the demo, the benchmarks and the evaluation.

Convention: ``d = x_L - x_R`` in px, referenced to the left view; images ``(H, W, 3)`` float32
RGB in ``[0, 1]``.

* textures: :func:`blurred_noise`, :func:`multiscale_noise` (around a random base colour, with a
  contrast), :func:`octave_noise` (multi-octave value noise);
* :func:`layered_scene`: a textured background plane and a nearer rectangle, integer disparities;
* :func:`stereo_frame_pair`: a gradient with a bright square moving with the frame index (tiny);
* :func:`synthetic_pair`: a slanted background and rectangles spanning a signed range (speed and
  accuracy checks at any size);
* :func:`moving_layers_sequence`: a static camera on a slanted background with moving layers and
  sensor noise (temporal stability);
* :func:`write_test_video`: frames (and a sine-tone AAC track) muxed into a video, not atomically;
  :func:`damage_video_packet` and :func:`truncate_video` break a copy of one (bad-frame tests).

The training scenes (:mod:`stereo2view.training.scenes`, with :mod:`stereo2view.training.textures`)
are a separate generator: randomised on the fly for learning, owned by the training code.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import av
import cv2
import numpy as np

from .errors import S2VError
from .types import DisparityRange, StereoPair

__all__ = [
    "blurred_noise",
    "multiscale_noise",
    "octave_noise",
    "layered_scene",
    "stereo_frame_pair",
    "synthetic_pair",
    "LayerSpec",
    "MovingLayers",
    "DEFAULT_LAYERS",
    "moving_layers_sequence",
    "write_test_video",
    "damage_video_packet",
    "truncate_video",
]


def blurred_noise(rng: np.random.Generator, h: int, w: int, blur: float = 1.0) -> np.ndarray:
    """Uniform noise ``(h, w, 3)`` float32 blurred by a ``blur``-sigma Gaussian, in ``[0, 1]``."""
    t = rng.random((h, w, 3), dtype=np.float32)
    return np.clip(cv2.GaussianBlur(t, (0, 0), blur), 0, 1)


def multiscale_noise(rng: np.random.Generator, h: int, w: int, contrast: float) -> np.ndarray:
    """Multi-scale blurred noise ``(h, w, 3)`` around a random base colour."""
    t = np.zeros((h, w, 3), np.float32)
    for sigma, amp in ((0.8, 0.35), (2.5, 0.35), (7.0, 0.3)):
        n = rng.standard_normal((h, w, 3)).astype(np.float32)
        n = cv2.GaussianBlur(n, (0, 0), sigma)  # type: ignore[assignment]
        t += amp * n / (n.std() + 1e-6)
    base = rng.uniform(0.3, 0.7, 3).astype(np.float32)
    return np.clip(base + 0.12 * contrast * t, 0, 1)


def octave_noise(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """Multi-octave noise texture, ``(H, W, 3)`` float32 in ``[0, 1]``."""
    tex = np.zeros((h, w, 3), np.float32)
    for octave in range(2, 8):
        cells = 2**octave
        small = rng.random((max(2, h * cells // w), cells, 3), dtype=np.float32)
        tex += cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC) / (1.5 ** (8 - octave))  # type: ignore[arg-type]
    tex -= tex.min()
    return tex / max(float(tex.max()), 1e-6)


def layered_scene(
    width: int = 96,
    height: int = 64,
    d_back: int = -6,
    d_front: int = 8,
    rect: Sequence[int] | None = None,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A background plane at ``d_back`` and a nearer rectangle at ``d_front`` (integers, px).

    ``rect = (x, y, w, h)`` of the rectangle in the left view (default: the central third).
    Returns ``(left, right, gt_left)``: float32 RGB ``(H, W, 3)`` in ``[0, 1]`` and the exact
    left-referenced disparity ``(H, W)`` float32 (``d = x_L - x_R``, so the rectangle appears
    ``d_front`` px further left in the right view).
    """
    if d_front <= d_back:
        raise S2VError("the rectangle must be nearer than the background: d_front > d_back")
    rng = np.random.default_rng(seed)
    pad = max(abs(d_back), abs(d_front)) + 2
    back = blurred_noise(rng, height, width + 2 * pad)  # background texture over u in [-pad, W + pad)
    front = blurred_noise(rng, height, width + 2 * pad, blur=0.7) * 0.8 + 0.1
    x, y, rw, rh = rect if rect is not None else (width // 3, height // 3, width // 3, height // 3)
    xs = np.arange(width)
    in_rows = np.zeros(height, bool)
    in_rows[y : y + rh] = True

    def render(offset_back: int, offset_front: int) -> tuple[np.ndarray, np.ndarray]:
        u_front = xs + offset_front  # left-view x of the rectangle surface seen at this pixel
        on_front = (u_front >= x) & (u_front < x + rw)
        img = back[:, xs + offset_back + pad].copy()
        mask = in_rows[:, None] & on_front[None, :]
        img[mask] = front[:, u_front.clip(-pad, width + pad - 1) + pad][mask]
        return img, mask

    left, mask_l = render(0, 0)
    right, _ = render(d_back, d_front)  # right(xR) shows the surface at xL = xR + d
    gt = np.where(mask_l, np.float32(d_front), np.float32(d_back)).astype(np.float32)
    return left.astype(np.float32), right.astype(np.float32), gt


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


def synthetic_pair(
    width: int, height: int, drange: DisparityRange, seed: int = 0
) -> tuple[StereoPair, np.ndarray]:
    """A layered synthetic pair spanning ``drange`` and its exact left GT ``(H, W)`` float32."""
    if width < 8 or height < 8:
        raise S2VError(f"synthetic pair must be at least 8x8, got {width}x{height}")
    drange.check_fits(width)
    rng = np.random.default_rng(seed)
    mid = 0.5 * (drange.dmin + drange.dmax)
    ys, xs = np.mgrid[0:height, 0:width].astype(np.float32)  # (H, W) each
    # (disparity map, rectangle x0, y0, x1, y1 in left-view coordinates or None = everywhere)
    layers: list[tuple[np.ndarray, tuple[float, float, float, float] | None]] = [
        (
            np.broadcast_to(
                np.linspace(drange.dmin, mid, height, dtype=np.float32)[:, None], (height, width)
            ),
            None,
        )
    ]
    n_rect = 4
    for k in range(n_rect):
        d = mid + (drange.dmax - mid) * (k + 1) / n_rect
        x0, y0 = rng.uniform(0.05, 0.6) * width, rng.uniform(0.05, 0.6) * height
        x1, y1 = x0 + rng.uniform(0.15, 0.35) * width, y0 + rng.uniform(0.15, 0.35) * height
        layers.append((np.full((height, width), d, np.float32), (x0, y0, x1, y1)))
    pad = int(np.ceil(max(abs(drange.dmin), abs(drange.dmax)))) + 2  # texture column of left x = 0
    textures = [octave_noise(rng, height, width + 2 * pad) for _ in layers]

    views = []
    gt = np.zeros((height, width), np.float32)
    for p in (0.0, 1.0):
        img = np.zeros((height, width, 3), np.float32)
        for (d, rect), tex in zip(layers, textures, strict=True):  # type: ignore[assignment]
            xl = xs + p * d  # (H, W) left-view column of each pixel of view p on this layer
            if rect is None:
                vis = np.ones((height, width), bool)
            else:
                vis = (xl >= rect[0]) & (xl < rect[2]) & (ys >= rect[1]) & (ys < rect[3])
            col = cv2.remap(tex, xl + pad, ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
            img[vis] = col[vis]
            if p == 0.0:
                gt[vis] = d[vis]  # type: ignore[index]
        views.append(img)
    return StereoPair(views[0], views[1]), gt


@dataclass(frozen=True)
class LayerSpec:
    """A fronto-parallel textured rectangle: left-view box ``(x, y, w, h)`` at frame 0, disparity
    ``d`` px, horizontal velocity ``vx`` px/frame, texture ``contrast`` (0.03 = nearly flat)."""

    x: int
    y: int
    w: int
    h: int
    d: float
    vx: int = 0
    contrast: float = 1.0


DEFAULT_LAYERS = (
    LayerSpec(14, 34, 40, 34, 6.0, vx=0),  # static object
    LayerSpec(60, 12, 30, 26, 10.0, vx=2),  # moving right
    LayerSpec(110, 50, 34, 30, 14.0, vx=-1),  # moving left, nearest
    LayerSpec(96, 8, 44, 22, 3.0, vx=0, contrast=0.06),  # static, weakly textured
)


@dataclass(frozen=True)
class MovingLayers:
    """A generated sequence: per frame ``left``/``right`` ``(H, W, 3)`` float32 in ``[0, 1]``
    (noisy), ``clean_left`` (noise-free) and ``gt`` ``(H, W)`` float32 exact left disparity."""

    left: list[np.ndarray]
    right: list[np.ndarray]
    clean_left: list[np.ndarray]
    gt: list[np.ndarray]
    range: tuple[float, float]


def moving_layers_sequence(
    frames: int = 24,
    width: int = 160,
    height: int = 96,
    background: tuple[float, float] = (-8.0, 2.0),
    layers: Sequence[LayerSpec] = DEFAULT_LAYERS,
    noise: float = 0.015,
    seed: int = 0,
    pan: float = 0.0,
) -> MovingLayers:
    """Render the sequence (module docstring). ``background``: disparity at the top and bottom
    rows (linear in the row). ``noise``: std of the per-frame Gaussian sensor noise. ``pan``: a
    camera pan, px per frame the whole picture moves left (sub-pixel allowed; a rotation about the
    vertical axis, so disparities do not change); the moving layers move on top of it."""
    if pan < 0:
        raise ValueError(f"pan must be >= 0 (the picture moves left), got {pan}")
    rng = np.random.default_rng(seed)
    pad = int(np.ceil(max(abs(background[0]), abs(background[1]), *(abs(ly.d) for ly in layers)))) + 2
    pan_px = int(np.ceil(pan * frames)) + 1
    bg_tex = multiscale_noise(rng, height, width + 2 * pad + pan_px, 1.0)
    d_bg = np.linspace(background[0], background[1], height, dtype=np.float32)  # (H,)
    tex = [multiscale_noise(rng, ly.h, ly.w, ly.contrast) for ly in layers]
    order = np.argsort([ly.d for ly in layers])  # far to near: nearer layers painted last
    xs = np.arange(width, dtype=np.float32)
    out = MovingLayers(
        [],
        [],
        [],
        [],
        (min(background[0], *(ly.d for ly in layers)), max(background[1], *(ly.d for ly in layers))),
    )
    for t in range(frames):
        views = []
        for eye in ("left", "right"):
            # view pixel x shows the surface point at left-view x_L = x + d (right eye) or x (left)
            mx = np.broadcast_to(
                xs[None, :] + pad + pan * t + (d_bg[:, None] if eye == "right" else 0), (height, width)
            )
            my = np.broadcast_to(np.arange(height, dtype=np.float32)[:, None], (height, width))
            img = cv2.remap(
                bg_tex,
                np.ascontiguousarray(mx, np.float32),
                np.ascontiguousarray(my, np.float32),
                cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_REFLECT,
            )
            gt = np.repeat(d_bg[:, None], width, axis=1)
            for k in order:
                ly = layers[k]
                x0 = ly.x + ly.vx * t - pan * t
                u = xs + (ly.d if eye == "right" else 0.0) - x0  # layer-texture column, float
                cols = (u >= 0) & (u <= ly.w - 1)
                if not cols.any():
                    continue
                ys = slice(max(ly.y, 0), min(ly.y + ly.h, height))
                ty = np.arange(ys.start - ly.y, ys.stop - ly.y, dtype=np.float32)
                um = np.broadcast_to(np.clip(u, 0, ly.w - 1)[None, :], (len(ty), width))
                vm = np.broadcast_to(ty[:, None], (len(ty), width))
                patch = cv2.remap(
                    tex[k],
                    np.ascontiguousarray(um, np.float32),
                    np.ascontiguousarray(vm, np.float32),
                    cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_REPLICATE,
                )
                sub = img[ys]
                sub[:, cols] = patch[:, cols]
                if eye == "left":
                    gt[ys, cols] = ly.d
            views.append((img, gt))
        (clean_l, gt), (clean_r, _) = views
        out.clean_left.append(clean_l)
        out.gt.append(gt.astype(np.float32))
        out.left.append(np.clip(clean_l + noise * rng.standard_normal(clean_l.shape, np.float32), 0, 1))
        out.right.append(np.clip(clean_r + noise * rng.standard_normal(clean_r.shape, np.float32), 0, 1))
    return out


def write_test_video(
    path: str | os.PathLike[str],
    frames: np.ndarray | Iterable[np.ndarray],
    fps: int | Fraction = 24,
    audio: bool = False,
    sample_rate: int = 48000,
    stream_metadata: dict[str, str] | None = None,
    codec: str = "libx264",
    crf: int | None = None,
    tones: tuple[float, ...] = (440.0,),
    amplitude: float = 0.3,
    gop: int | None = None,
) -> Path:
    """Encode ``frames`` (each ``(H, W, 3)``: uint8, or float32 in [0, 1]; even ``H`` and ``W``) to
    ``path`` (format by extension), optionally with a stereo sine AAC track as long as the video
    (channel ``i`` plays ``tones[i % len(tones)]`` Hz at ``amplitude``).

    ``stream_metadata`` are video stream tags (e.g. ``{"stereo_mode": "left_right"}`` for mkv);
    ``crf`` sets x264's quality (with the ``veryfast`` preset); ``gop``: frames per group of
    pictures (1: every frame intra-coded, so damage to one packet stays in its frame). ``frames``
    is consumed once, frame by frame (a generator keeps a long clip out of memory). Written
    directly (not atomically): for generated samples and tests only.
    """
    p = Path(path)
    it = iter(frames)
    first = next(it, None)
    if first is None:
        raise S2VError("no frames to write")
    h, w = first.shape[:2]
    count = 0
    with av.open(str(p), mode="w") as out:
        vs = out.add_stream(codec, rate=fps)
        vs.width, vs.height, vs.pix_fmt = w, h, "yuv420p"  # type: ignore[union-attr]
        if crf is not None and codec == "libx264":
            vs.options = {"crf": str(crf), "preset": "veryfast"}  # type: ignore[union-attr]
        if gop is not None:
            vs.codec_context.gop_size = gop  # type: ignore[union-attr]
        for k, v in (stream_metadata or {}).items():
            vs.metadata[k] = v
        ast = None
        if audio:
            ast = out.add_stream("aac", rate=sample_rate)
            ast.layout = "stereo"  # type: ignore[union-attr]
        for img in itertools.chain([first], it):
            count += 1
            u8 = img if img.dtype == np.uint8 else (np.clip(img, 0, 1) * 255 + 0.5).astype(np.uint8)
            for pkt in vs.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(u8), format="rgb24")):  # type: ignore[union-attr]
                out.mux(pkt)
        for pkt in vs.encode():  # type: ignore[union-attr]
            out.mux(pkt)
        if ast is not None:
            n = int(round(count / float(fps) * sample_rate))
            t = np.arange(n) / sample_rate
            wave = np.stack([amplitude * np.sin(2 * np.pi * tones[c % len(tones)] * t) for c in range(2)])
            wave = wave.astype(np.float32)  # (2, n) planar
            for i in range(0, n, 1024):
                chunk = np.ascontiguousarray(wave[:, i : i + 1024])
                af = av.AudioFrame.from_ndarray(chunk, format="fltp", layout="stereo")
                af.sample_rate, af.pts = sample_rate, i
                for pkt in ast.encode(af):  # type: ignore[union-attr]
                    out.mux(pkt)
            for pkt in ast.encode():  # type: ignore[union-attr]
                out.mux(pkt)
    return p


def _video_packets(path: Path) -> list[tuple[int, int]]:
    """``(file offset, size)`` of each video packet with data, in file order."""
    with av.open(str(path)) as c:
        return [
            (int(p.pos), int(p.size)) for p in c.demux(c.streams.video[0]) if p.size and p.pos is not None
        ]


def damage_video_packet(
    src: str | os.PathLike[str], dst: str | os.PathLike[str], packet: int, keep: int = 4
) -> Path:
    """Copy ``src`` to ``dst`` with the data of video packet ``packet`` (file order) scrambled
    after its first ``keep`` bytes (a start code kept, the decoder takes it for a picture and
    fails on the rest). With an intra-only stream (``write_test_video(gop=1)``) that is exactly
    one frame that does not decode."""
    data = bytearray(Path(src).read_bytes())
    pos, size = _video_packets(Path(src))[packet]
    for k in range(pos + keep, pos + size):
        data[k] = (data[k] * 7 + 13) & 0xFF
    out = Path(dst)
    out.write_bytes(bytes(data))
    return out


def truncate_video(src: str | os.PathLike[str], dst: str | os.PathLike[str], packet: int) -> Path:
    """Copy ``src`` to ``dst`` cut in the middle of video packet ``packet`` (a download that
    stopped; containers with their index at the front, such as AVI's header count, still announce
    every frame)."""
    pos, size = _video_packets(Path(src))[packet]
    out = Path(dst)
    out.write_bytes(Path(src).read_bytes()[: pos + size // 2])
    return out

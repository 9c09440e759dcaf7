"""Helpers for the integration tests: media they generate (tiny: 96x64 eyes, 6-8 frames) and a CLI runner.

Every scene is :func:`stereo2view.synthetic.layered_scene`: a background plane at ``D_BACK`` and a
nearer rectangle at ``D_FRONT`` (signed, exact integers), so disparity accuracy can be checked.
"""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stereo2view.io.frames import write_image
from stereo2view.io.layouts import pack_pair
from stereo2view.samples import write_sbs_video
from stereo2view.synthetic import layered_scene

W, H = 96, 64
D_BACK, D_FRONT = -6, 8
RANGE = ["--range", "-16", "16"]
N_FRAMES = 8


@dataclass
class Result:
    rc: int
    stdout: str
    stderr: str

    @property
    def error_lines(self) -> list[str]:
        return [ln for ln in self.stderr.splitlines() if ln.startswith("stereo2view: error:")]


def _cli() -> list[str]:
    script = Path(sys.executable).with_name("stereo2view")
    return [str(script)] if script.exists() else [sys.executable, "-m", "stereo2view.cli.main"]


def run_cli(*args: str | os.PathLike, cwd: Path | None = None, timeout: float = 120) -> Result:
    """Run ``stereo2view ARGS`` as a subprocess; returns exit status and output."""
    env = {**os.environ, "PYTHONWARNINGS": "ignore", "OMP_NUM_THREADS": "1"}
    p = subprocess.run(
        [*_cli(), *map(str, args)], capture_output=True, text=True, timeout=timeout, cwd=cwd, env=env
    )
    return Result(p.returncode, p.stdout, p.stderr)


def scene(i: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Frame ``i`` of the moving test scene: the rectangle slides 2 px right per frame."""
    return layered_scene(W, H, D_BACK, D_FRONT, rect=(28 + 2 * i, 20, 32, 24), seed=i)


def to_u8(img: np.ndarray) -> np.ndarray:
    return (np.clip(img, 0, 1) * 255 + 0.5).astype(np.uint8)


def truth(i: int = 0) -> np.ndarray:
    return scene(i)[2]


def make_media(root: Path) -> dict[str, Path]:
    """Write every generated input under ``root``; returns them by name."""
    frames = [scene(i) for i in range(N_FRAMES)]
    out: dict[str, Path] = {}

    def packed(layout: str, swap: bool = False):
        for l, r, _ in frames:
            yield to_u8(pack_pair(r, l, layout) if swap else pack_pair(l, r, layout))

    out["sbs_video"] = write_sbs_video(root / "scene_SBS.mp4", packed("sbs"))
    out["tab_video"] = write_sbs_video(root / "scene_TB.mkv", packed("tab"), audio=False)
    out["rl_video"] = write_sbs_video(root / "scene.mp4", packed("sbs", swap=True), audio=False)
    vids = root / "two"
    vids.mkdir()
    out["left_video"] = write_sbs_video(vids / "cam_L.mp4", (to_u8(l) for l, _, _ in frames))
    out["right_video"] = write_sbs_video(vids / "cam_R.mp4", (to_u8(r) for _, r, _ in frames), audio=False)
    out["short_right_video"] = write_sbs_video(
        vids / "short_R.mp4", (to_u8(r) for _, r, _ in frames[:5]), audio=False
    )

    shot = root / "sh010"  # left/ + right/ folders of 16-bit PNG frames
    for eye in ("left", "right"):
        (shot / eye).mkdir(parents=True)
    for i, (l, r, _) in enumerate(frames[:6]):
        write_image(shot / "left" / f"sh010.{1001 + i}.png", l, np.uint16)
        write_image(shot / "right" / f"sh010.{1001 + i}.png", r, np.uint16)
    out["frame_folder"] = shot

    l, r, _ = frames[0]
    write_image(root / "pair_L.png", l)
    write_image(root / "pair_R.png", r)
    out["pair_left"], out["pair_right"] = root / "pair_L.png", root / "pair_R.png"
    write_image(root / "still.jps", pack_pair(r, l, "sbs"))  # JPS: right eye first
    out["jps"] = root / "still.jps"
    exr = root / "exrpair"
    exr.mkdir()
    write_image(exr / "plate_L.exr", l * 4.0, np.float32)  # float input, values above 1
    write_image(exr / "plate_R.exr", r * 4.0, np.float32)
    out["exr_left"], out["exr_right"] = exr / "plate_L.exr", exr / "plate_R.exr"

    bad = root / "bad"
    bad.mkdir()
    (bad / "corrupt.mp4").write_bytes(b"\x00\x00\x00\x18ftypmp42" + os.urandom(2000))
    (bad / "empty").mkdir()
    write_image(bad / "small_R.png", l[:48, :80])
    unpaired = bad / "unpaired"
    unpaired.mkdir()
    for name in ("a_L.png", "a_R.png", "b_L.png"):
        write_image(unpaired / name, l)
    write_image(bad / "odd_SBS.png", np.concatenate([l, r[:, :-1]], axis=1))
    (bad / "not_a_dir").write_text("x")
    out["bad"] = bad
    return out


def make_moving_video(path: Path, frames: int) -> Path:
    """A longer SBS clip (the test scene's frames repeated), for interruption tests."""
    cache = [to_u8(pack_pair(*scene(i)[:2], "sbs")) for i in range(N_FRAMES)]
    return write_sbs_video(path, (cache[i % N_FRAMES] for i in range(frames)), audio=False)

"""``--ray-transfer object-store`` without Ray (:mod:`stereo2view.transfer`): a frame folder
reaches a worker as its listing with only the frames a segment reads; scratch folders of killed
workers are swept."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np

from stereo2view import transfer
from stereo2view.config import build_config
from stereo2view.io.frames import find_frames, write_image
from stereo2view.transfer import InputFiles, Relocation, materialise, relocated


def test_a_segment_gets_its_frames_and_placeholders_for_the_rest(tmp_path):
    shot = tmp_path / "sh"
    img = np.full((8, 8, 3), 0.5, np.float32)
    for i in range(6):
        for eye in ("left", "right"):
            write_image(shot / eye / f"sh.{1001 + i}.png", img, np.uint8)
    cfg = build_config([shot], {"start": 1, "step": 2})  # selection: frames 1, 3, 5
    store: dict[int, np.ndarray] = {}

    def put(data):
        store[len(store)] = np.array(data)
        return len(store) - 1

    entries = InputFiles(cfg, put).entries(range(2, 3))  # the third selected frame (sh.1006)
    shipped = sorted(rel for _, rel, ref in entries if ref is not None)
    # ... and the first selected one (sh.1002), which opening the input reads
    assert shipped == ["left/sh.1002.png", "left/sh.1006.png", "right/sh.1002.png", "right/sh.1006.png"]
    where = Relocation.of(cfg)
    root = tmp_path / "scratch"
    materialise(root, where, entries, store.__getitem__)
    mine = relocated(cfg, root, where)
    assert mine.input.paths == (root / "in" / "0" / "sh",) and mine.output.path is None
    theirs, real = find_frames(mine.input.paths[0]), find_frames(shot)
    assert theirs.names == real.names  # names and numbers as in the input
    copy = mine.input.paths[0] / "left"
    assert (copy / "sh.1006.png").read_bytes() == (shot / "left" / "sh.1006.png").read_bytes()
    assert (copy / "sh.1004.png").stat().st_size == 0  # not read by this segment


def test_scratch_of_a_dead_worker_is_swept(tmp_path, monkeypatch):
    monkeypatch.setattr(transfer.tempfile, "gettempdir", lambda: str(tmp_path))
    monkeypatch.setattr(transfer.tempfile, "tempdir", str(tmp_path))
    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True)
    host = transfer._host()
    dead = tmp_path / f"{transfer.SCRATCH_PREFIX}{host}-{int(gone.stdout)}-x1"
    alive = tmp_path / f"{transfer.SCRATCH_PREFIX}{host}-{os.getpid()}-x2"
    other = tmp_path / f"{transfer.SCRATCH_PREFIX}elsewhere-{int(gone.stdout)}-x3"  # another host's
    for d in (dead, alive, other):
        (d / "in").mkdir(parents=True)
    with transfer.scratch() as mine:
        assert mine.parent == tmp_path and mine.name.startswith(f"{transfer.SCRATCH_PREFIX}{host}-")
        assert transfer.sweep_scratch() == 1
        assert not dead.exists() and alive.exists() and other.exists() and mine.exists()
    assert not mine.exists()

"""``--executor ray`` on a local Ray instance with 2 workers (issue 11): the output equals a
single-process run; a worker killed mid-segment has its segment redone, the output complete
with no frame twice. ``--ray-transfer object-store``: the same outputs with workers that never
see the input or output paths, a killed worker's segment redone (no duplicates, no scratch
folder left), a stopped run resumed in either mode. Skipped when ray is not installed
(``pip install 'stereo2view[ray]'``)."""

from __future__ import annotations

import os
import re
import shutil
import signal
import tempfile
import threading
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from threading import Event

import numpy as np
import pytest
from test_resume import _packets, _probe
from test_segments import FRAMES, SEG, _cfg, _exr_pixels, clip  # noqa: F401  (clip: the fixture)

pytest.importorskip("ray")
pytestmark = pytest.mark.ray

from stereo2view.config import build_config  # noqa: E402
from stereo2view.errors import Cancelled  # noqa: E402
from stereo2view.executor import run_ray  # noqa: E402
from stereo2view.io.frames import write_image  # noqa: E402
from stereo2view.pipeline import run  # noqa: E402
from stereo2view.synthetic import layered_scene  # noqa: E402
from stereo2view.transfer import SCRATCH_PREFIX  # noqa: E402


def _store_cfg(video: Path, out: Path, resume: bool = False):
    """``_cfg`` with ``--ray-transfer object-store``."""
    s = {"range": (-16.0, 16.0), "positions": (0.25, 0.75), "segment_frames": SEG}
    return build_config([video], {**s, "ray_transfer": "object-store"}, output=out, resume=resume)


@pytest.fixture(scope="module")
def reference(clip, tmp_path_factory) -> Path:  # noqa: F811
    out = tmp_path_factory.mktemp("ray_ref") / "ref.mp4"
    run(_cfg(clip, out))
    return out


def test_ray_two_workers_equal_one_run(clip, reference, tmp_path):  # noqa: F811
    out = tmp_path / "out.mp4"
    seen: list[tuple[int, int | None]] = []
    result = run_ray(_cfg(clip, out), progress=lambda d, t: seen.append((d, t)), workers=2)
    assert result.frames == FRAMES and not (tmp_path / "out.mp4.parts").exists()
    assert _packets(out) == _packets(reference)
    assert seen[0] == (0, FRAMES) and seen[-1] == (FRAMES, FRAMES) and len(seen) == FRAMES // SEG + 1


def _kill_one_writer(writing: Callable[[], Iterable[Path]], killed: list[int], done: threading.Event) -> None:
    """SIGKILL the first worker seen writing a segment after the first (its temporary file
    ``.seg_<k>.<pid>.part.mp4``, one of ``writing()``, names its process)."""
    while not done.is_set() and not killed:
        for f in writing():
            m = re.match(r"\.seg_(\d+)\.(\d+)\.part", f.name)
            if m and int(m.group(1)) >= 1:
                try:
                    os.kill(int(m.group(2)), signal.SIGKILL)
                except ProcessLookupError:  # that worker ended between the listing and the kill
                    continue
                killed.append(int(m.group(1)))
                return
        time.sleep(0.005)


def _in_parts(parts: Path) -> Callable[[], Iterable[Path]]:
    return lambda: parts.glob(".seg_*.part*") if parts.is_dir() else ()


def _scratch() -> set[Path]:
    """The object-store workers' scratch folders on this machine."""
    return set(Path(tempfile.gettempdir()).glob(f"{SCRATCH_PREFIX}*"))


def _in_scratch() -> Iterable[Path]:
    return (f for d in _scratch() for f in d.glob("out/*.parts/.seg_*.part*"))


@pytest.mark.parametrize("transfer", ["shared", "object-store"])
def test_ray_worker_killed_mid_segment_is_redone(clip, reference, tmp_path, caplog, transfer):  # noqa: F811
    # The watcher has to see a segment's temporary file in the short time it exists; on a loaded
    # machine it can miss it, so the run is repeated (up to 3 times) until a worker was killed.
    # object-store: the file is in the worker's scratch folder, which the next worker started
    # removes (the killed one cannot).
    before = _scratch()
    for attempt in range(3):
        out = tmp_path / f"try{attempt}" / "out.mp4"
        out.parent.mkdir()
        killed: list[int] = []
        done = threading.Event()
        writing = _in_scratch if transfer == "object-store" else _in_parts(out.with_name("out.mp4.parts"))
        watcher = threading.Thread(target=_kill_one_writer, args=(writing, killed, done))
        watcher.start()
        caplog.clear()
        try:
            with caplog.at_level("WARNING", logger="stereo2view.executor"):
                result = run_ray(_cfg(clip, out), workers=2, transfer=transfer)
        finally:
            done.set()
            watcher.join()
        assert result.frames == FRAMES and _packets(out) == _packets(reference)  # killed or not
        if killed:
            break
    assert killed, "no worker was caught writing a segment in 3 runs"
    assert f"segment {killed[0]}: worker lost" in caplog.text
    assert result.frames == FRAMES
    assert _probe(out)["frames"] == FRAMES  # complete, no frame twice
    assert _packets(out) == _packets(reference)
    assert not list(out.parent.glob("*.parts")) and _scratch() <= before


def test_ray_object_store_workers_never_read_the_input_path(clip, reference, tmp_path):  # noqa: F811
    """The input is moved away while the workers run (between the first progress call and the
    last, the driver holding it in the object store): they only read their own copies."""
    src = tmp_path / "in" / clip.name
    src.parent.mkdir()
    shutil.copy(clip, src)
    away = tmp_path / "away.mp4"
    seen: list[int] = []

    def progress(done, total):
        seen.append(done)
        if done == 0:
            src.rename(away)
        elif done == total:  # before the join, which copies the audio from the input
            away.rename(src)

    before = _scratch()
    out = tmp_path / "out" / "out.mp4"
    try:
        result = run_ray(_store_cfg(src, out), progress, workers=2)
    finally:
        if away.exists():
            away.rename(src)
    assert seen == [0, SEG, 2 * SEG, 3 * SEG, FRAMES]
    assert result.frames == FRAMES and _packets(out) == _packets(reference)
    assert _probe(out) == _probe(reference)  # audio joined as in one run
    assert result.seconds["transfer"] > 0 and _scratch() <= before


@pytest.fixture(scope="module")
def plates(tmp_path_factory) -> Path:
    """A shot of 12 plates, ``left/sh.1001.png`` ... and ``right/``."""
    shot = tmp_path_factory.mktemp("plates") / "sh"
    for i in range(12):
        left, right, _ = layered_scene(96, 64, -6, 8, rect=(28 + 2 * i, 20, 32, 24), seed=i)
        for eye, img in (("left", left), ("right", right)):
            write_image(shot / eye / f"sh.{1001 + i}.png", img, np.uint8)
    return shot


def _files(folder: Path) -> dict[str, bytes]:
    return {str(f.relative_to(folder)): f.read_bytes() for f in sorted(folder.rglob("*")) if f.is_file()}


@pytest.mark.parametrize("transfer", ["shared", "object-store"])
def test_ray_frame_folder_with_exrs_equals_one_run(plates, tmp_path, transfer):
    """Plates from frame 1 on (11 frames: segments of 4, 4, 3), views as sequences and EXRs,
    no -o (the outputs beside the input): the same files as one run. object-store: each
    worker gets its segment's plates, the 2 of its temporal warm-up and the first, the others
    as placeholders."""
    s = {"range": (-16.0, 16.0), "positions": (0.25, 0.75), "pack": "frames", "export": "disparity"}
    s |= {"segment_frames": 4, "start": 1, "temporal_memory": 1.0}
    one, ray = tmp_path / "one", tmp_path / "ray"
    for where in (one, ray):
        shutil.copytree(plates, where / "sh")
    run(build_config([one / "sh"], s))
    result = run_ray(build_config([ray / "sh"], s), workers=2, transfer=transfer)
    assert result.frames == 11
    a, b = _files(one / "sh_s2v"), _files(ray / "sh_s2v")
    assert len([n for n in a if n.endswith(".exr")]) == 11 and len(a) == 3 * 11
    assert a.keys() == b.keys()
    assert all(a[n] == b[n] for n in a if not n.endswith(".exr"))  # PNG views, byte for byte
    exr_a, exr_b = _exr_pixels(one / "sh_s2v"), _exr_pixels(ray / "sh_s2v")
    assert exr_a.keys() == exr_b.keys() and all(np.array_equal(exr_a[n], exr_b[n]) for n in exr_a)


def _kept(out: Path) -> set[int]:
    """The segments recorded in ``out``'s parts folder."""
    return {int(f.stem[4:]) for f in out.with_name(out.name + ".parts").glob("seg_*.json")}


def test_ray_stopped_runs_resume_across_transfers(clip, reference, tmp_path, caplog):  # noqa: F811
    """Shared, stopped; object-store --resume skips what it kept and is stopped; shared --resume
    finds what the object-store driver recorded: every segment once, the output of one run."""
    out = tmp_path / "out.mp4"
    seen: list[int] = []
    stop = Event()

    def progress(done, total):
        seen.append(done)
        if done > seen[0]:
            stop.set()

    with pytest.raises(Cancelled):
        run_ray(_cfg(clip, out), progress, stop, workers=2)
    first = _kept(out)
    assert first and len(first) < FRAMES // SEG
    seen.clear()
    stop.clear()
    with pytest.raises(Cancelled):
        run_ray(_store_cfg(clip, out, resume=True), progress, stop, workers=2)
    assert seen[0] == len(first) * SEG  # the driver skipped the complete segments
    second = _kept(out)
    assert second > first
    with caplog.at_level("DEBUG", logger="stereo2view.executor"):
        result = run_ray(_cfg(clip, out, resume=True), workers=2)
    for k in second:  # the shared-storage workers trust the object-store driver's records
        assert f"segment {k} done (0 frames written)" in caplog.text
    assert result.frames == FRAMES and _packets(out) == _packets(reference)

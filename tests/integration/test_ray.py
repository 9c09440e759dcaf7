"""``--executor ray`` on a local Ray instance with 2 workers (issue 11): the output equals a
single-process run; a worker killed mid-segment has its segment redone, the output complete
with no frame twice. Skipped when ray is not installed (``pip install 'stereo2view[ray]'``)."""

from __future__ import annotations

import os
import re
import signal
import threading
import time
from pathlib import Path

import pytest
from test_resume import _packets, _probe
from test_segments import FRAMES, SEG, _cfg, clip  # noqa: F401  (clip: the fixture)

pytest.importorskip("ray")
pytestmark = pytest.mark.ray

from stereo2view.executor import run_ray  # noqa: E402
from stereo2view.pipeline import run  # noqa: E402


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


def _kill_one_writer(parts: Path, killed: list[int], done: threading.Event) -> None:
    """SIGKILL the first worker seen writing a segment after the first (its temporary file
    ``.seg_<k>.<pid>.part.mp4`` names its process)."""
    while not done.is_set() and not killed:
        for f in parts.glob(".seg_*.part*") if parts.is_dir() else ():
            m = re.match(r"\.seg_(\d+)\.(\d+)\.part", f.name)
            if m and int(m.group(1)) >= 1:
                os.kill(int(m.group(2)), signal.SIGKILL)
                killed.append(int(m.group(1)))
                return
        time.sleep(0.005)


def test_ray_worker_killed_mid_segment_is_redone(clip, reference, tmp_path, caplog):  # noqa: F811
    # The watcher has to see a segment's temporary file in the short time it exists; on a loaded
    # machine it can miss it, so the run is repeated (up to 3 times) until a worker was killed.
    for attempt in range(3):
        out = tmp_path / f"try{attempt}" / "out.mp4"
        out.parent.mkdir()
        killed: list[int] = []
        done = threading.Event()
        watcher = threading.Thread(
            target=_kill_one_writer, args=(out.with_name("out.mp4.parts"), killed, done)
        )
        watcher.start()
        caplog.clear()
        try:
            with caplog.at_level("WARNING", logger="stereo2view.executor"):
                result = run_ray(_cfg(clip, out), workers=2)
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

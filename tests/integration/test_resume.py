"""Resumable conversions: a real run killed with SIGKILL, then ``--resume``.

The killed run leaves complete segments (``<out>.parts/seg_*.mp4`` + ``manifest.json``) or frame
files; the resumed run must keep them (not re-encode / rewrite them), write the rest, and give a
video with every frame, the right duration and the audio in sync.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import time
from pathlib import Path

import av
import pytest
from integration_media import N_FRAMES, RANGE, _cli, pack_pair, scene, to_u8

from stereo2view.samples import write_sbs_video

FRAMES, SEG = 96, 8


@pytest.fixture(scope="module")
def long_video(tmp_path_factory) -> Path:
    """A 96-frame SBS clip with AAC audio (the test scene's frames repeated)."""
    cache = [to_u8(pack_pair(*scene(i)[:2], "sbs")) for i in range(N_FRAMES)]
    path = tmp_path_factory.mktemp("resume") / "long_SBS.mp4"
    return write_sbs_video(path, (cache[i % N_FRAMES] for i in range(FRAMES)), audio=True)


def _start(*args) -> subprocess.Popen:
    env = {**os.environ, "PYTHONWARNINGS": "ignore", "OMP_NUM_THREADS": "1"}
    return subprocess.Popen(
        [*_cli(), *map(str, args)], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def _kill_when(proc: subprocess.Popen, ready, timeout: float = 120) -> None:
    """SIGKILL ``proc`` as soon as ``ready()`` holds (fails if it finishes first)."""
    t0 = time.monotonic()
    while not ready():
        assert proc.poll() is None, "the run finished before it could be killed: " + proc.stderr.read()
        assert time.monotonic() - t0 < timeout, "timed out waiting for the run to make progress"
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL


def _run(*args) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONWARNINGS": "ignore", "OMP_NUM_THREADS": "1"}
    return subprocess.run([*_cli(), *map(str, args)], env=env, capture_output=True, text=True, timeout=300)


def _segments(parts: Path) -> list[dict]:
    try:
        return json.loads((parts / "manifest.json").read_text())["segments"]
    except (OSError, ValueError, KeyError):
        return []


def _probe(path: Path) -> dict:
    with av.open(str(path)) as c:
        v = c.streams.video[0]
        n = sum(1 for _ in c.decode(video=0))
        a = c.streams.audio[0] if c.streams.audio else None
        return {
            "frames": n,
            "video_s": float(v.duration * v.time_base) if v.duration else None,
            "audio_s": float(a.duration * a.time_base) if a is not None and a.duration else None,
            "audio_start": float(a.start_time * a.time_base) if a is not None and a.start_time else 0.0,
        }


def _packets(path: Path, stream: int = 0) -> list[bytes]:
    with av.open(str(path)) as c:
        return [bytes(p) for p in c.demux(video=stream) if p.size]


def test_killed_video_run_resumes_from_its_segments(long_video, tmp_path):
    out = tmp_path / "out.mp4"
    parts = tmp_path / "out.mp4.parts"
    args = [long_video, *RANGE, "--positions", "0.25", "0.75", "--segment-frames", SEG, "-o", out]
    proc = _start(*args, "-q")
    _kill_when(proc, lambda: len(_segments(parts)) >= 3)
    assert not out.exists()
    kept = _segments(parts)
    assert [s["first"] for s in kept] == [SEG * k for k in range(len(kept))]
    assert all(s["frames"] == SEG for s in kept)
    saved = tmp_path / "saved"
    shutil.copytree(parts, saved)  # the parts folder is removed once the output is joined

    r = _run(*args, "--resume", "-v")
    assert r.returncode == 0, r.stderr
    assert f"resuming, {len(kept)} complete segments kept" in r.stderr
    assert f"{len(kept) * SEG} kept from the interrupted run" in r.stderr
    assert not parts.exists() and out.is_file()
    info = _probe(out)
    assert info["frames"] == FRAMES
    assert info["video_s"] == pytest.approx(FRAMES / 24, abs=1 / 24)
    assert info["audio_s"] == pytest.approx(FRAMES / 24, abs=0.05)  # cut at the video's end
    assert abs(info["audio_start"]) < 0.03
    # The kept segments were stream-copied, not re-encoded: their packets open the output verbatim.
    joined = _packets(out)
    copied = [pkt for s in kept for pkt in _packets(saved / s["file"])]
    assert joined[: len(copied)] == copied

    # An uninterrupted run gives the same frames (the temporal filter restarts at each segment).
    ref = tmp_path / "ref.mp4"
    r = _run(long_video, *RANGE, "--positions", "0.25", "0.75", "--segment-frames", SEG, "-o", ref, "-q")
    assert r.returncode == 0, r.stderr
    assert _packets(ref) == joined


def test_resume_refuses_other_settings_and_plain_rerun_starts_over(long_video, tmp_path):
    out = tmp_path / "out.mp4"
    parts = tmp_path / "out.mp4.parts"
    args = [long_video, *RANGE, "--positions", "0.25", "0.75", "--segment-frames", SEG, "-o", out]
    _kill_when(_start(*args, "-q"), lambda: len(_segments(parts)) >= 1)
    r = _run(long_video, *RANGE, "--positions", "0.2", "0.8", "--segment-frames", SEG, "-o", out, "--resume")
    assert r.returncode == 1
    errors = [ln for ln in r.stderr.splitlines() if ln.startswith("stereo2view: error:")]
    assert len(errors) == 1 and "different settings" in errors[0] and "without --resume" in errors[0]
    assert _segments(parts), "a refused resume must not touch the parts"
    r = _run(*args, "-q")  # without --resume: from scratch, as before
    assert r.returncode == 0, r.stderr
    assert "kept" not in r.stderr and _probe(out)["frames"] == FRAMES


def test_killed_frames_and_exr_run_resumes(long_video, tmp_path):
    out = tmp_path / "o"
    args = [
        long_video,
        *RANGE,
        "--positions",
        "0.5",
        "--pack",
        "frames",
        "--export",
        "disparity",
        "--segment-frames",
        SEG,
        "-o",
        out,
    ]
    seq = out / "long_SBS_s2v_view0"

    def pngs():
        return sorted(p for p in seq.glob("*.png") if not p.name.startswith(".")) if seq.is_dir() else []

    _kill_when(_start(*args, "-q"), lambda: len(pngs()) >= 20)
    before = {p.name: p.stat().st_mtime_ns for p in pngs()}
    exr_before = {p.name: p.stat().st_mtime_ns for p in out.glob("long_SBS.*.exr")}
    r = _run(*args, "--resume", "-q")
    assert r.returncode == 0, r.stderr
    names = [f"long_SBS.{i:06d}.png" for i in range(FRAMES)]
    assert [p.name for p in pngs()] == names
    assert len(list(out.glob("long_SBS.*.exr"))) == FRAMES
    after = {p.name: p.stat().st_mtime_ns for p in pngs()}
    assert all(after[n] == t for n, t in before.items()), "complete frames were rewritten"
    exr_after = {p.name: p.stat().st_mtime_ns for p in out.glob("long_SBS.*.exr")}
    assert all(exr_after[n] == t for n, t in exr_before.items())
    assert not (seq / ".s2v_resume.json").exists()
    assert not list(out.rglob(".*.part*")), "temporary files of the killed run were left behind"

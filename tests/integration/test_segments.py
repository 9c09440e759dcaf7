"""Segments as the unit of work (issue 11): ``--segment K/N`` jobs then ``stereo2view join`` give
what one run gives; a stop right after a segment completes keeps it; a full disk leaves nothing
half-written and ``--resume`` finishes after space is freed."""

from __future__ import annotations

import errno
import json
from fractions import Fraction
from pathlib import Path
from threading import Event

import numpy as np
import OpenImageIO as oiio
import pytest
from integration_media import N_FRAMES, RANGE, pack_pair, run_cli, scene, to_u8
from test_resume import _packets, _probe

from stereo2view.config import build_config
from stereo2view.errors import Cancelled, OutputError
from stereo2view.io import video_writer as video_io
from stereo2view.io.segments import MANIFEST, SegmentedVideo, parts_dir
from stereo2view.io.source import SourceInfo
from stereo2view.pipeline import block_segments, run
from stereo2view.samples import write_sbs_video

FRAMES, SEG = 32, 8
VIEWS = ["--positions", "0.25", "0.75", "--segment-frames", str(SEG)]


@pytest.fixture(scope="module")
def clip(tmp_path_factory) -> Path:
    """A 32-frame SBS clip with audio: 4 segments of 8 frames."""
    cache = [to_u8(pack_pair(*scene(i)[:2], "sbs")) for i in range(N_FRAMES)]
    path = tmp_path_factory.mktemp("segments") / "clip_SBS.mp4"
    return write_sbs_video(path, (cache[(i * 3) % N_FRAMES] for i in range(FRAMES)), audio=True)


def _exr_pixels(folder: Path) -> dict[str, np.ndarray]:
    out = {}
    for f in sorted(folder.glob("*.exr")):
        buf = oiio.ImageBuf(str(f))
        out[f.name] = buf.get_pixels(oiio.FLOAT)
    return out


def test_block_segments_split_evenly():
    assert [block_segments((k, 3), 100, 10) for k in (1, 2, 3)] == [(0, 3), (3, 6), (6, 10)]
    assert block_segments((1, 1), 5, 10) == (0, 1)
    with pytest.raises(Exception, match="only 2 segments"):
        block_segments((1, 3), 20, 10)


def test_segment_jobs_then_join_equal_one_run(clip, tmp_path):
    ref, split = tmp_path / "ref", tmp_path / "split"
    r = run_cli(clip, *RANGE, *VIEWS, "--export", "disparity", "-o", ref, "-q", timeout=300)
    assert r.rc == 0, r.stderr
    # the jobs out of order, as an array job may run them; join refuses while one is missing
    r = run_cli(clip, *RANGE, *VIEWS, "--export", "disparity", "-o", split, "--segment", "2/2", timeout=300)
    assert r.rc == 0, r.stderr
    assert "run 'stereo2view join" in r.stderr
    parts = next(split.glob("*.parts"))
    assert sorted(p.name for p in parts.glob("seg_*.mp4")) == ["seg_00002.mp4", "seg_00003.mp4"]
    assert len(list(split.rglob("*.exr"))) == FRAMES - 2 * SEG  # only the job's frames
    r = run_cli("join", split)
    assert r.rc == 1
    assert "segments missing: 0 (frames 0-7), 1 (frames 8-15)" in r.stderr
    r = run_cli(clip, *RANGE, *VIEWS, "--export", "disparity", "-o", split, "--segment", "1/2", timeout=300)
    assert r.rc == 0, r.stderr
    r = run_cli("join", split)
    assert r.rc == 0, r.stderr
    assert not list(split.glob("*.parts")) and not list(split.rglob(".s2v_resume.json"))
    # identical: the video's packets (stream copy of identically encoded segments) and the EXRs
    # (the temporal filter is warmed up on the frames before each segment in both runs)
    (video,) = ref.glob("*.mp4")
    assert _packets(split / video.name) == _packets(video)
    info = _probe(split / video.name)
    assert info["frames"] == FRAMES and info["audio_s"] == pytest.approx(FRAMES / 24, abs=0.05)
    a, b = (
        _exr_pixels(next(p for p in ref.rglob("*.exr")).parent),
        _exr_pixels(next(p for p in split.rglob("*.exr")).parent),
    )
    assert len(a) == FRAMES and a.keys() == b.keys()
    assert all(np.array_equal(a[k], b[k]) for k in a)


def _cfg(clip: Path, out: Path, resume: bool = False):
    s = {"range": (-16.0, 16.0), "positions": (0.25, 0.75), "segment_frames": SEG}
    return build_config([clip], s, output=out, resume=resume)


def test_stop_right_after_a_segment_keeps_it(clip, tmp_path):
    """The stop comes after segment 0's last frame, before segment 1's first: segment 0 was
    recorded, so the message's 'complete segments kept' holds and --resume keeps it."""
    out = tmp_path / "out.mp4"
    stop = Event()

    def progress(done, total):
        if done == SEG:
            stop.set()

    with pytest.raises(Cancelled, match="complete segments/frames kept"):
        run(_cfg(clip, out), progress=progress, stop=stop)
    manifest = json.loads((tmp_path / "out.mp4.parts" / "manifest.json").read_text())
    assert [(s["index"], s["frames"]) for s in manifest["segments"]] == [(0, SEG)]
    result = run(_cfg(clip, out, resume=True))
    assert result.kept == SEG and result.frames == FRAMES
    assert _probe(out)["frames"] == FRAMES


def test_disk_full_leaves_nothing_half_written_and_resume_finishes(clip, tmp_path, monkeypatch):
    """ENOSPC from the encoder in segment 2 (a full disk, injected): a one-line OutputError,
    no final output, the complete segments kept; once space is back --resume finishes."""
    out = tmp_path / "out.mp4"
    real = video_io.VideoWriter.write
    calls = {"n": 0}

    def full(self, img):
        calls["n"] += 1
        if calls["n"] > 2 * SEG + 3:
            raise OSError(errno.ENOSPC, "No space left on device", str(self.path))
        return real(self, img)

    monkeypatch.setattr(video_io.VideoWriter, "write", full)
    with pytest.raises(OutputError, match="No space left on device"):
        run(_cfg(clip, out))
    assert not out.exists()
    parts = tmp_path / "out.mp4.parts"
    assert sorted(p.name for p in parts.iterdir() if not p.name.startswith(".")) == [
        "manifest.json",
        "seg_00000.json",
        "seg_00000.mp4",
        "seg_00001.json",
        "seg_00001.mp4",
    ]
    assert not list(parts.glob(".*"))  # the half-written segment's temporary file is gone
    monkeypatch.setattr(video_io.VideoWriter, "write", real)  # space freed
    result = run(_cfg(clip, out, resume=True))
    assert result.kept == 2 * SEG and _probe(out)["frames"] == FRAMES


def test_learned_segment_jobs_equal_one_run(clip, tmp_path):
    """With ``--model learned`` each frame also takes the previous frame's maps as a prior; the
    chain restarts where every job of a segment starts reading (memory 2: 4 frames before each
    segment start, inside the segment before), so a ``--segment`` job writes the disparity EXRs
    one run writes, bit for bit (and they differ without the prior)."""
    args = [*RANGE, "--model", "learned", "--segment-frames", str(SEG), "--temporal-memory", "2"]
    args += ["--export", "disparity"]
    ref, split, plain = tmp_path / "ref", tmp_path / "split", tmp_path / "plain"
    r = run_cli(clip, *args, "--frames", 2 * SEG, "-o", ref, "-q", timeout=600)
    assert r.rc == 0, r.stderr
    r = run_cli(clip, *args, "--frames", 2 * SEG, "-o", split, "--segment", "2/2", "-q", timeout=600)
    assert r.rc == 0, r.stderr
    r = run_cli(clip, *args, "--frames", 2 * SEG, "--no-temporal-prior", "-o", plain, "-q", timeout=600)
    assert r.rc == 0, r.stderr
    a, b, c = (_exr_pixels(next(p for p in d.rglob("*.exr")).parent) for d in (ref, split, plain))
    assert len(a) == 2 * SEG and len(b) == SEG and set(b) <= set(a)
    assert all(np.array_equal(a[k], b[k]) for k in b)
    assert not all(np.array_equal(a[k], c[k]) for k in b)


def test_shared_writer_leaves_a_starting_writers_folder_alone(tmp_path):
    """Writers sharing an output (Ray workers, --segment jobs) may start at the same moment, when
    the parts folder holds only another writer's half-written manifest: the folder and that file
    stay (removing the folder failed that writer's manifest write, CI of stop 21)."""
    out = tmp_path / "out.mp4"
    other = parts_dir(out) / f".manifest.{99999}.part.json"  # the other writer's temporary name
    other.parent.mkdir(parents=True)
    other.write_text("{}")
    info = SourceInfo("video", 64, 48, Fraction(24), 16, None, False, np.dtype(np.uint8), None, None, "clip")
    SegmentedVideo(out, info, (64, 48), SEG, "abc", resume=False, shared=True)
    assert other.is_file()
    assert json.loads((parts_dir(out) / MANIFEST).read_text())["settings"] == "abc"
    SegmentedVideo(out, info, (64, 48), SEG, "abc", resume=False)  # alone: a fresh folder
    assert not other.exists()

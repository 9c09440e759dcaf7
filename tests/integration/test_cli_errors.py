"""Bad input: one clear error line, a non-zero exit status, no traceback, nothing half-written."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time

import pytest
from integration_media import RANGE, _cli, make_moving_video


def _check_one_line(r, rc: int, *fragments: str) -> None:
    assert r.rc == rc, (r.rc, r.stderr)
    assert "Traceback" not in r.stderr
    assert len(r.error_lines) == 1, r.stderr
    for f in fragments:
        assert f in r.error_lines[0], r.error_lines[0]


CASES = [
    # (args built from the media dict, exit status, fragments of the message)
    (lambda m: ["missing.mp4"], 1, ["not found", "missing.mp4"]),
    (lambda m: [m["bad"] / "corrupt.mp4"], 1, ["corrupt.mp4"]),
    (lambda m: [m["bad"] / "empty"], 1, ["no images"]),
    (lambda m: [m["pair_left"], m["bad"] / "small_R.png"], 1, ["differ in size"]),
    (lambda m: [m["bad"] / "unpaired"], 1, ["b_L.png"]),
    (lambda m: [m["bad"] / "odd_SBS.png"], 1, ["odd width"]),
    (lambda m: [m["left_video"], m["short_right_video"]], 1, ["differ in length"]),
    (
        lambda m: [m["pair_left"], m["pair_right"], "--preset", "nope"],
        1,
        ["unknown preset 'nope'", "3d-movie"],
    ),
    (lambda m: [m["pair_left"], m["pair_right"], "--pack", "foo"], 2, ["--pack", "invalid choice"]),
    (lambda m: [m["pair_left"], m["pair_right"], "--layout", "side"], 2, ["--layout"]),
    (lambda m: [m["pair_left"], m["pair_right"], "--model", "nope"], 2, ["--model", "sgbm"]),
    (lambda m: [m["pair_left"], m["pair_right"], "--export", "normals"], 2, ["--export"]),
    (lambda m: [m["pair_left"], m["pair_right"], "--range", "5"], 2, ["--range"]),
    (lambda m: [m["pair_left"], m["pair_right"], "--bogus-flag"], 2, ["--bogus-flag"]),
    (lambda m: [m["pair_left"], m["pair_right"], "--views", "2", "--positions", "0.5"], 2, ["not allowed"]),
    (lambda m: [m["pair_left"], m["pair_right"], "--frames", "0"], 2, ["--frames"]),
    (lambda m: [m["pair_left"], m["pair_right"], "x", "--positions", "0.5"], 2, ["two inputs"]),
    (lambda m: [m["pair_left"], m["pair_right"], "--range", "5", "5"], 1, ["MIN must be < MAX"]),
    (lambda m: [m["pair_left"], m["pair_right"], "--range", "-300", "300"], 1, ["wider than the image"]),
    (lambda m: [m["pair_left"], m["pair_right"], "--pack", "sbs"], 1, ["exactly two"]),
    (lambda m: [m["pair_left"], m["pair_right"], "--export", "depth"], 1, ["--focal-px"]),
    (lambda m: [m["sbs_video"], "--start", "50"], 1, ["past the end"]),
    (lambda m: [m["sbs_video"], "--views", "3", "--pack", "separate", "-o", "x.mp4"], 1, ["give a folder"]),
    (lambda m: [m["pair_left"], m["pair_right"], "-o", m["bad"] / "not_a_dir" / "out"], 1, ["cannot"]),
    (lambda m: [m["pair_left"], m["pair_right"], "-o", m["bad"] / "not_a_dir" / "x.png"], 1, ["cannot"]),
]


@pytest.mark.parametrize("case", range(len(CASES)))
def test_bad_input_gives_one_line(cli, media, case, tmp_path):
    make_args, rc, fragments = CASES[case]
    args = [*make_args(media)]
    if "--range" not in args:
        args += RANGE
    r = cli(*args, "-q", cwd=tmp_path)
    _check_one_line(r, rc, *fragments)
    assert not [p for p in tmp_path.rglob("*") if "_s2v" in p.name or ".part" in p.name]


def test_debug_shows_the_traceback(cli, media):
    r = cli(media["pair_left"], media["pair_right"], "--range", "5", "5", "--debug")
    assert r.rc == 1 and "Traceback" in r.stderr


def test_ctrl_c_stops_cleanly_with_130(media, tmp_path):
    """SIGINT during a run: exit 130, one line, no output under its final name, no temp files
    (complete segments are kept in ``<output>.parts/`` for ``--resume``)."""
    src = make_moving_video(tmp_path / "long_SBS.mp4", frames=400)
    out = tmp_path / "out"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    p = subprocess.Popen(
        [*_cli(), str(src), *RANGE, "--views", "7", "-o", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=env,
    )
    seen = threading.Event()
    chunks: list[bytes] = []

    def read():
        while True:
            b = p.stderr.read1(4096) if hasattr(p.stderr, "read1") else p.stderr.read(1)
            if not b:
                return
            chunks.append(b)
            if b"frames/s" in b"".join(chunks):  # the progress line (stderr is not a terminal)
                seen.set()

    t = threading.Thread(target=read, daemon=True)
    t.start()
    assert seen.wait(60), b"".join(chunks).decode(errors="replace")
    time.sleep(0.3)
    p.send_signal(signal.SIGINT)
    rc = p.wait(60)
    t.join(10)
    stderr = b"".join(chunks).decode(errors="replace")
    assert rc == 130, stderr
    assert "Traceback" not in stderr
    assert "stereo2view: error: interrupted" in stderr
    assert "--resume" in stderr
    # Only the complete segments and their manifest stay (for --resume): no output under its
    # final name, no temporary files.
    leftovers = [q for q in out.rglob("*") if q.is_file()] if out.exists() else []
    assert all(q.parent.name.endswith(".parts") and not q.name.startswith(".") for q in leftovers), leftovers


@pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")
def test_pipeline_stop_event_removes_unfinished_video(media, tmp_path):
    from stereo2view.config import build_config
    from stereo2view.errors import Cancelled
    from stereo2view.pipeline import run

    stop = threading.Event()
    cfg = build_config([media["sbs_video"]], {"range": (-16, 16), "views": 3}, output=tmp_path)

    def progress(done, total):
        if done == 2:
            stop.set()

    with pytest.raises(Cancelled, match=r"after \d+ frames") as e:
        run(cfg, progress=progress, stop=stop)
    # the writer thread finishes what it was writing when the stop came (the count says it)
    assert int(str(e.value).split("after ")[1].split()[0]) >= 2
    assert list(tmp_path.iterdir()) == []

"""``--preview``: preview PNGs of the user's input, where they go and which frames."""

from __future__ import annotations

import numpy as np
from integration_media import N_FRAMES, RANGE

from stereo2view.io.frames import read_image

KINDS = ("confidence", "disparity", "mask", "sheet", "views")


def test_preview_of_a_pair(media, cli, tmp_path):
    out = tmp_path / "out"
    r = cli(media["pair_left"], media["pair_right"], *RANGE, "--views", "3", "--preview", "-o", out, "-q")
    assert r.rc == 0, r.stderr
    pngs = sorted(p.name for p in (out / "preview").iterdir())
    assert pngs == [f"pair.000000.{k}.png" for k in KINDS]
    assert str(out / "preview") in r.stdout.splitlines()
    disp, dtype = read_image(out / "preview" / "pair.000000.disparity.png")
    assert dtype == np.uint8 and disp.shape[2] == 3
    assert disp.shape[1] >= 320 and disp.shape[0] > 64  # 96x64 map padded, legend below
    assert not list((out / "preview").glob(".*"))  # no temporary files left


def test_preview_every_on_a_video_with_exports_only(media, cli, tmp_path):
    r = cli(media["sbs_video"], *RANGE, "--export", "disparity", "--preview-every", "3", "-o", tmp_path, "-q")
    assert r.rc == 0, r.stderr
    sheets = sorted(p.name for p in (tmp_path / "preview").glob("*.sheet.png"))
    assert sheets == [f"scene_SBS.{i:06d}.sheet.png" for i in range(0, N_FRAMES, 3)]
    assert not list((tmp_path / "preview").glob("*.views.png"))  # no views were synthesized


def test_preview_beside_a_single_output_file(media, cli, tmp_path):
    target = tmp_path / "new.png"
    r = cli(media["pair_left"], media["pair_right"], *RANGE, "--views", "1", "--preview", "-o", target, "-q")
    assert r.rc == 0, r.stderr
    assert target.is_file()
    assert len(list((tmp_path / "new_preview").glob("new.000000.*.png"))) == len(KINDS)


def test_segment_jobs_preview_the_frames_of_one_run(media, cli, tmp_path):
    """Preview positions count from the selection's start, not a segment's: two ``--segment``
    jobs preview exactly the frames one run previews."""
    args = (media["sbs_video"], *RANGE, "--export", "disparity", "--preview-every", "4")
    one = tmp_path / "one"
    assert cli(*args, "-o", one, "-q").rc == 0
    split = tmp_path / "split"
    for k in (1, 2):
        r = cli(*args, "--segment-frames", "3", "--segment", f"{k}/2", "-o", split, "-q")
        assert r.rc == 0, r.stderr
    names = sorted(p.name for p in (one / "preview").glob("*.sheet.png"))
    assert names == [f"scene_SBS.{i:06d}.sheet.png" for i in range(0, N_FRAMES, 4)]
    assert sorted(p.name for p in (split / "preview").glob("*.sheet.png")) == names

"""Help, version, presets, subcommand dispatch, logging, and the embedded motorcycle sample."""

from __future__ import annotations

import av
import numpy as np
from integration_media import RANGE

from stereo2view import __version__
from stereo2view.samples import load_truth, make_motorcycle_clip, score_exports


def test_version_and_help(cli):
    r = cli("--version")
    assert r.rc == 0 and r.stdout.strip() == f"stereo2view {__version__}"
    r = cli("--help")
    assert r.rc == 0
    for text in (
        "--range MIN MAX",
        "--pack",
        "--export",
        "--preset",
        "examples:",
        "defaults (no flags)",
        "presets",
        "--swap-eyes",
        "--quilt-grid",
        "--disparity-at-infinity",
    ):
        assert text in r.stdout, text


def test_presets_command_lists_what_each_sets(cli):
    r = cli("presets")
    assert r.rc == 0, r.stderr
    lines = r.stdout.splitlines()
    by_name = {ln.split()[0]: ln for ln in lines if ln and not ln.startswith(" ")}
    assert {"3d-movie", "kitti", "middlebury", "comfort", "lookingglass"} <= set(by_name)
    assert "--range -100 100" in by_name["3d-movie"]
    assert "--range 0 192" in by_name["kitti"]
    assert "--range 0 320" in by_name["middlebury"]
    assert "--positions 0.25 0.75" in by_name["comfort"]
    assert "--pack quilt" in by_name["lookingglass"]
    assert "--model learned --model-option work_pixels=518400" in by_name["fast"]
    r = cli("presets", "kitti")
    assert r.rc == 0 and "0 192" in r.stdout
    r = cli("presets", "nope")
    assert r.rc == 1 and r.error_lines


def test_subcommand_dispatch(cli, media, tmp_path):
    r = cli("-q", "presets")  # global flags before the subcommand name
    assert r.rc == 0 and "kitti" in r.stdout
    r = cli("eval", "--help")
    assert r.rc == 0 and "eval" in r.stdout
    # a first positional that is not a subcommand is an input, even if it is named like one
    folder = tmp_path / "train"
    folder.mkdir()
    r = cli(media["pair_left"], media["pair_right"], *RANGE, "--views", "2", "-o", folder, "-q")
    assert r.rc == 0 and len(list(folder.iterdir())) == 2


def test_verbose_logs_and_quiet_is_quiet(cli, media, tmp_path):
    r = cli(media["pair_left"], media["pair_right"], *RANGE, "--views", "2", "-o", tmp_path, "-v")
    assert r.rc == 0
    assert "range -16..16" in r.stderr and "output view 0" in r.stderr
    r = cli(media["pair_left"], media["pair_right"], *RANGE, "--views", "2", "-o", tmp_path, "-q")
    assert r.rc == 0 and r.stderr == ""


def test_a_misaligned_pair_is_realigned_once_for_the_run(cli, media, tmp_path):
    import cv2

    from stereo2view.io.frames import read_image, write_image

    right, _ = read_image(media["pair_right"])
    h, w = right.shape[:2]
    down = cv2.warpAffine(
        right, np.float32([[1, 0, 0], [0, 1, 1.5]]), (w, h), borderMode=cv2.BORDER_REPLICATE
    )
    write_image(tmp_path / "R.png", down)
    args = (media["pair_left"], tmp_path / "R.png", *RANGE, "--views", "2", "-o", tmp_path / "out", "-v")
    r = cli(*args, "--model-option", "align_rows=true")
    assert r.rc == 0, r.stderr
    line = next(ln for ln in r.stderr.splitlines() if "right view's rows" in ln)
    assert "realigned, dy = +1.5" in line or "realigned, dy = +1.4" in line, line
    r = cli(*args)  # sgbm's default: the baseline leaves the rows as they are
    assert r.rc == 0 and "right view's rows" not in r.stderr


def test_embedded_sample_is_a_signed_sbs_movie_with_audio(cli, tmp_path):
    video, gt_path = make_motorcycle_clip(tmp_path, frames=3, width=200, height=150, shift=30)
    assert video.name == "motorcycle_SBS.mp4"
    with av.open(str(video)) as c:
        assert c.streams.video[0].codec_context.width == 400 and len(c.streams.audio) == 1
        assert sum(1 for _ in c.decode(video=0)) == 3
    truth = load_truth(gt_path)
    d = truth.frame(0)
    known = d[np.isfinite(d)]
    assert known.min() < -10 and known.max() > 10  # signed: behind and in front of the screen

    r = cli(video, "--range", "-40", "40", "--export", "disparity", "-o", tmp_path / "exr", "-q")
    assert r.rc == 0, r.stderr
    m = score_exports(tmp_path / "exr", "motorcycle_SBS", truth, range(3))
    assert m["epe"] < 4.0 and m["bad2"] < 25.0, m  # occlusions included; sgbm measured ~2.0 / 11 %

"""``pipeline.prepare`` (the Ray driver's plan) settles what the sampled frames decide (the range,
``--convergence auto``, ``--max-parallax``) once: a worker's ``run(..., settled=...)`` samples
nothing and writes what one run writes, under the same names and resume guard."""

from __future__ import annotations

import numpy as np

from stereo2view import pipeline
from stereo2view.config import build_config
from stereo2view.io.frames import write_image
from stereo2view.pipeline import prepare, run
from stereo2view.synthetic import layered_scene


def test_prepare_settles_convergence_and_positions_for_the_workers(tmp_path, monkeypatch):
    shot = tmp_path / "sh"
    for i in range(4):
        left, right, _ = layered_scene(96, 64, -6, 8, rect=(28 + 2 * i, 20, 32, 24), seed=i)
        write_image(shot / "left" / f"sh.{1001 + i}.png", left, np.uint8)
        write_image(shot / "right" / f"sh.{1001 + i}.png", right, np.uint8)
    s = {"positions": (0.0, 1.0), "convergence": "auto", "max_parallax": 2.0, "pack": "frames"}
    s |= {"segment_frames": 2}
    one = run(build_config([shot], s, output=tmp_path / "one"))
    cfg = build_config([shot], s, output=tmp_path / "two")
    settled, _, plan = prepare(cfg)
    assert settled.range == one.range and settled.views is not None
    positions, convergence = settled.views
    assert positions == one.positions and positions != (0.0, 1.0)  # narrowed by --max-parallax
    assert convergence > 0  # auto: the nearest large object (d = 8) near the screen

    def no_sampling(*args):
        raise AssertionError("a settled run samples frames again")

    monkeypatch.setattr(pipeline, "_sample_pairs", no_sampling)
    two = run(cfg, segments=(0, 1), settled=settled)  # a worker's segment
    assert two.positions == one.positions and two.outputs == plan.paths
    # the other segment by a worker that settles them itself: the folders' resume guard (the
    # settings hash) is the same, else it would refuse to write beside the first
    monkeypatch.undo()
    run(cfg, segments=(1, 2))
    files = {p.relative_to(tmp_path / "one"): p.read_bytes() for p in (tmp_path / "one").rglob("*.png")}
    assert len(files) == 8 and {p.parent.name for p in files} == {"sh_s2v_L", "sh_s2v_R"}
    assert all((tmp_path / "two" / name).read_bytes() == data for name, data in files.items())

"""--resume compares the resolved settings: the range "--range auto" chose, given explicitly, is
the same run (issue 9)."""

from __future__ import annotations

from threading import Event

import numpy as np
import pytest

from stereo2view.config import build_config
from stereo2view.errors import Cancelled
from stereo2view.io.frames import write_image
from stereo2view.pipeline import run, search_range
from stereo2view.synthetic import layered_scene


def test_resume_with_the_range_the_auto_range_printed(tmp_path):
    shot = tmp_path / "sh"
    for eye in ("left", "right"):
        (shot / eye).mkdir(parents=True)
    for i in range(12):
        left, right, _ = layered_scene(96, 64, -6, 8, rect=(28 + 2 * i, 20, 32, 24), seed=i)
        write_image(shot / "left" / f"sh.{1001 + i}.png", left, np.uint8)
        write_image(shot / "right" / f"sh.{1001 + i}.png", right, np.uint8)
    stop = Event()

    def progress(done, total):
        if done >= 1:  # frames ahead in the stage queues still get written
            stop.set()

    auto = build_config([shot], {"export": "disparity"}, output=tmp_path / "exr")
    with pytest.raises(Cancelled):
        run(auto, progress=progress, stop=stop)
    written = sorted(p.name for p in (tmp_path / "exr").glob("*.exr"))
    assert 1 <= len(written) < 12 and written[0] == "sh_disparity.1001.exr"
    with auto.input.open() as src:  # the auto range as the run chose (and printed) it
        rng = search_range(auto, src.info)
    explicit = build_config(
        [shot], {"export": "disparity", "range": (rng.dmin, rng.dmax)}, output=tmp_path / "exr", resume=True
    )
    result = run(explicit)
    assert result.kept == len(written) and result.frames == 12

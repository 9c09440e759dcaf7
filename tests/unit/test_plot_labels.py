"""The analyze plot keeps every label inside the picture (issue 9, item 7)."""

from __future__ import annotations

import numpy as np

from stereo2view.preview import draw_text


def test_labels_at_the_edges_stay_inside_the_canvas():
    for x, anchor in ((595, "left"), (2, "right"), (300, "center")):
        c = np.full((40, 600, 3), 255, np.uint8)
        draw_text(c, "range 44 px (+3 % of width)", x, 25, anchor=anchor, color=(0, 0, 0))
        ink = np.flatnonzero((c < 200).any(axis=(0, 2)))
        assert ink.size and ink[0] >= 1 and ink[-1] <= 598, (x, anchor, ink[[0, -1]])
    c = np.full((40, 200, 3), 255, np.uint8)  # a title longer than the canvas is shrunk
    draw_text(
        c,
        "a_very_long_input_name_SBS.mkv: 36 frames, 1 shot, suggested range -37..44 px",
        20,
        25,
        color=(0, 0, 0),
    )
    ink = np.flatnonzero((c < 200).any(axis=(0, 2)))
    assert ink[-1] <= 198

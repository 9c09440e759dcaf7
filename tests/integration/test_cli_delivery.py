"""What a stereographer or a compositor checks in a delivery (issue 9): audio cut to the
converted span, plate names and frame numbers kept, stereo metadata, 2D input caught, errors
before any work."""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import av
import pytest
from integration_media import RANGE


def durations(path: Path) -> tuple[float, float, int]:
    """``(video s, audio s, audio sample rate)`` measured from the packets (first pts to last end)."""
    with av.open(str(path)) as c:
        v, a = c.streams.video[0], c.streams.audio[0]
        spans: dict[int, list[tuple[int, int]]] = {v.index: [], a.index: []}
        for p in c.demux(v, a):
            if p.pts is not None and p.size:
                spans[p.stream.index].append((p.pts, p.pts + (p.duration or 0)))
        rate = a.codec_context.sample_rate
        out = [
            float(
                (max(e for _, e in spans[st.index]) - min(s for s, _ in spans[st.index]))
                * Fraction(st.time_base)
            )
            for st in (v, a)
        ]
    return out[0], out[1], rate


@pytest.mark.parametrize("ext", [".mp4", ".mkv"])
@pytest.mark.parametrize("selection", [("--frames", "3"), ("--start", "2", "--step", "2", "--frames", "3")])
def test_audio_covers_exactly_the_converted_span(cli, media, tmp_path, ext, selection):
    out = tmp_path / f"cut{ext}"
    r = cli(media["sbs_video"], *RANGE, "--positions", "0.25", "0.75", *selection, "-o", out, "-q")
    assert r.rc == 0, r.stderr
    video, audio, rate = durations(out)
    step = 2 if "--step" in selection else 1
    assert video == pytest.approx(3 * step / 24, abs=2e-3)  # 3 frames at 24/step fps
    # copied AAC is cut at packet boundaries: within half a packet (1024 samples) at each end
    assert abs(audio - video) <= 1024 / rate + 2e-3, (audio, video)

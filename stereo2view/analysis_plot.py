"""The picture of a depth-budget analysis (``stereo2view analyze``'s ``<stem>_analyze.png``): the histogram of
every sampled disparity and the per-frame timeline (cv2 drawing only).

Convention: ``d = x_left - x_right`` px at input resolution, larger nearer; "% of width" is
``100 * d / eye_width`` (:mod:`stereo2view.analysis`).
"""

from __future__ import annotations

import cv2
import numpy as np

from ._text import plural
from .analysis import AnalysisReport
from .preview import draw_text, nice_ticks

__all__ = ["plot_report"]

_BG, _FG, _GRID = (255, 255, 255), (30, 30, 30), (225, 225, 225)
_BLUE, _RED, _GREEN, _GREY = (40, 90, 200), (200, 50, 40), (30, 140, 60), (150, 150, 150)


class _Axes:
    """A plot area on an RGB canvas mapping data ``(x, y)`` to pixels."""

    def __init__(self, canvas, box, xlim, ylim, title, xlabel, ylabel):
        self.c, (self.x0, self.y0, self.x1, self.y1) = canvas, box
        self.xlim = xlim if xlim[1] > xlim[0] else (xlim[0] - 0.5, xlim[0] + 0.5)
        self.ylim = ylim if ylim[1] > ylim[0] else (ylim[0] - 0.5, ylim[0] + 0.5)
        cv2.rectangle(canvas, (self.x0, self.y0), (self.x1, self.y1), _FG, 1)
        for t in nice_ticks(*self.ylim):
            y = self.py(t)
            cv2.line(canvas, (self.x0 + 1, y), (self.x1 - 1, y), _GRID, 1)
            draw_text(canvas, f"{t:g}", self.x0 - 6, y + 5, anchor="right", color=_FG)
        for t in nice_ticks(*self.xlim):
            x = self.px(t)
            cv2.line(canvas, (x, self.y0 + 1), (x, self.y1 - 1), _GRID, 1)
            draw_text(canvas, f"{t:g}", x, self.y1 + 20, anchor="center", color=_FG)
        draw_text(canvas, title, self.x0, self.y0 - 10, scale=0.6, thick=2, color=_FG)
        draw_text(canvas, xlabel, (self.x0 + self.x1) // 2, self.y1 + 42, anchor="center", color=_FG)
        draw_text(canvas, ylabel, self.x0 - 6, self.y0 - 10 + 0, anchor="right", scale=0.45, color=_FG)

    def px(self, x: float) -> int:
        a, b = self.xlim
        return int(round(self.x0 + (x - a) / (b - a) * (self.x1 - self.x0)))

    def py(self, y: float) -> int:
        a, b = self.ylim
        return int(round(self.y1 - (y - a) / (b - a) * (self.y1 - self.y0)))

    def hline(self, y, color, label=""):
        if self.ylim[0] <= y <= self.ylim[1]:
            yy = self.py(y)
            _dashed(self.c, (self.x0, yy), (self.x1, yy), color)
            if label:
                draw_text(self.c, label, self.x1 - 4, yy - 4, anchor="right", color=color, scale=0.4)

    def vline(self, x, color, label=""):
        if self.xlim[0] <= x <= self.xlim[1]:
            xx = self.px(x)
            _dashed(self.c, (xx, self.y0), (xx, self.y1), color)
            if label:
                draw_text(self.c, label, xx + 3, self.y0 + 14, color=color, scale=0.4)

    def polyline(self, xs, ys, color, thick=2):
        pts = np.array([[self.px(x), self.py(y)] for x, y in zip(xs, ys, strict=True)], np.int32)
        if len(pts) == 1:
            cv2.circle(self.c, tuple(int(v) for v in pts[0]), 3, color, -1)
        elif len(pts):
            cv2.polylines(self.c, [pts], False, color, thick, cv2.LINE_AA)


def _dashed(img, p0, p1, color, dash=8):
    p0, p1 = np.array(p0, float), np.array(p1, float)
    n = max(1, int(np.linalg.norm(p1 - p0) // dash))
    for i in range(0, n, 2):
        a, b = p0 + (p1 - p0) * i / n, p0 + (p1 - p0) * min(n, i + 1) / n
        cv2.line(img, tuple(int(v) for v in a), tuple(int(v) for v in b), color, 1)


def plot_report(report: AnalysisReport, width: int = 1200) -> np.ndarray:
    """The analysis as an ``(H, W, 3)`` uint8 RGB picture: the histogram of every sampled value
    (px, with % of width), then the per-frame timeline (p1/p50/p99 and min..max of each sampled
    frame, cuts, the comfort budget and the suggested range)."""
    h = 820
    c = np.full((h, width, 3), _BG, np.uint8)
    W = report.eye_width
    o = report.options
    rng = report.overall.suggested_range
    edges, counts = report.histogram
    draw_text(
        c,
        f"{report.input}: {plural(report.frames_decoded, 'frame')}, {plural(len(report.shots), 'shot')}, "
        f"{report.frames_sampled} sampled; suggested range {rng[0]:g}..{rng[1]:g} px, comfort positions "
        f"{report.overall.comfort_positions[0]:g} {report.overall.comfort_positions[1]:g}"
        if rng
        else f"{report.input}: no disparities found",
        20,
        28,
        scale=0.5,
        thick=1,
        color=_FG,
    )
    budget = (-o.max_behind * W / 100.0, o.max_front * W / 100.0)
    if len(edges) > 1:
        lo = min(edges[0], budget[0], rng[0] if rng else edges[0])
        hi = max(edges[-1], budget[1], rng[1] if rng else edges[-1])
        pct = np.asarray(counts, float) * 100.0 / max(1, sum(counts))
        ax = _Axes(
            c,
            (90, 70, width - 30, 330),
            (lo, hi),
            (0.0, float(pct.max()) * 1.1),
            "disparity histogram (all sampled frames)",
            "d = x_L - x_R, px  (% of width in brackets at the budget lines)",
            "% of values",
        )
        for e0, e1, p in zip(edges[:-1], edges[1:], pct, strict=True):
            col = _BLUE if (e0 + e1) / 2 < 0 else _RED
            cv2.rectangle(c, (ax.px(e0), ax.py(p)), (max(ax.px(e0), ax.px(e1) - 1), ax.py(0)), col, -1)
        ax.vline(budget[0], _GREEN, f"-{o.max_behind:g}% ({budget[0]:.0f})")
        ax.vline(budget[1], _GREEN, f"+{o.max_front:g}% ({budget[1]:.0f})")
        if rng:
            ax.vline(rng[0], _FG, f"range {rng[0]:g}")
            ax.vline(rng[1], _FG, f"range {rng[1]:g}")
    if report.samples:
        ss = [s for s in report.samples if s.stats]
        frames, vals = [s.frame for s in ss], [s.stats for s in ss]
        if frames:
            x0, x1 = report.shots[0].start, report.shots[-1].end
            ys = [v[k] for v in vals for k in ("min", "max")] + list(budget)
            ax = _Axes(
                c,
                (90, 420, width - 30, h - 70),
                (x0, max(x1, x0 + 1)),
                (min(ys), max(ys)),
                "per sampled frame: p1 / p50 / p99 (lines), min..max (grey)",
                "source frame",
                "d, px",
            )
            for f, v in zip(frames, vals, strict=True):
                cv2.line(c, (ax.px(f), ax.py(v["min"])), (ax.px(f), ax.py(v["max"])), _GREY, 2)
            ax.hline(0.0, _FG, "screen (d = 0)")
            ax.hline(budget[0], _GREEN, f"-{o.max_behind:g}% of width")
            ax.hline(budget[1], _GREEN, f"+{o.max_front:g}% of width")
            for cut in report.cuts:
                ax.vline(cut, (120, 0, 160), f"cut {cut}")
            for k, col in (("p1", _BLUE), ("p50", _FG), ("p99", _RED)):
                for s in report.shots:  # one polyline per shot (no line across a cut)
                    fs = [(smp.frame, smp.stats[k]) for smp in ss if smp.shot == s.index]
                    if fs:
                        ax.polyline([a for a, _ in fs], [b for _, b in fs], col)
    return c

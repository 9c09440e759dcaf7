"""Flat margins: pillarbox bars, floating-window masks and edge padding at a view's sides.

3D movies often mask the left edge of the left view and the right edge of the right view (floating
windows), and pillarboxed or padded frames carry constant columns at both sides. A constant
column holds no match: every disparity that lands in it fits the same, so a pixel whose true match
lies outside the other view (the left-border band of the left view) finds a spurious one there.
Matches that land in the other view's margin are treated like matches outside it.

Arrays: ``(H, W, 3)`` float32 views (any common scale); widths in px at that resolution.
"""

from __future__ import annotations

import numpy as np

FLAT_TOL = 2.0 / 255  # per channel, on the 0..1 scale: coded black bars and edge padding are exact
ROW_SHARE = 0.9  # a margin must be flat in this share of the rows (a flat sky at the top is not)
MIN_WIDTH = 2  # narrower runs are ordinary image content
_FIRST_SPAN = 64  # px: the columns looked at first


def flat_margin(image: np.ndarray, side: str, tol: float = FLAT_TOL, row_share: float = ROW_SHARE) -> int:
    """Width in px of the constant margin at ``side`` (``"left"`` or ``"right"``) of ``image``:
    the widest ``b`` such that, in ``row_share`` of the rows, every column within ``b`` of that side
    equals the row's outermost pixel to ``tol`` on every channel. 0 when narrower than
    ``MIN_WIDTH``."""
    if image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"image must be (H, W, 3), got {image.shape}")
    if side not in ("left", "right"):
        raise ValueError(f"side must be 'left' or 'right', got {side!r}")
    h, w = image.shape[:2]
    img = image if side == "left" else image[:, ::-1]
    # Look at the outer `span` columns only, doubling it while the margin fills it: the quantile
    # of the runs cut at `span` is the uncut one cut at `span` (margins are narrow, frames wide).
    span = min(w, _FIRST_SPAN)
    while True:
        part = img[:, :span]
        differs = (np.abs(part - part[:, :1]) > tol).any(axis=2)  # (H, span)
        # Run length per row: the first column that differs from the outermost one (span if none).
        runs = np.where(differs.any(axis=1), differs.argmax(axis=1), span)
        width = int(np.quantile(runs, 1.0 - row_share, method="lower"))
        if width < span or span == w:
            return width if width >= MIN_WIDTH else 0
        span = min(w, 2 * span)

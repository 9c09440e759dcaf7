"""Small text helpers for messages and logs."""

from __future__ import annotations


def plural(n: int | None, noun: str) -> str:
    """``1 frame``, ``6 frames``, ``? frames`` (``n`` unknown)."""
    return f"{n if n is not None else '?'} {noun}{'' if n == 1 else 's'}"

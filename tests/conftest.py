"""Fixtures shared by every test level."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import pytest

#: The project's shared folder (dev data, docs): ``$STEREO2VIEW_SHARED`` or ``../shared`` beside
#: the checkout's parent (``<root>/<checkout>/tests`` -> ``<root>/shared``).
SHARED = Path(os.environ.get("STEREO2VIEW_SHARED", Path(__file__).resolve().parents[2] / "shared"))


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    """The shared folder (may not exist on a fresh machine: see :func:`dev_data`)."""
    return SHARED


@pytest.fixture(scope="session")
def dev_data(shared_dir: Path) -> Callable[[str], Path]:
    """``dev_data("sbs3d/MaryOculus.mp4") -> Path`` under ``shared/data/dev``; skips the test
    when it is absent (the dev data is not part of the repository)."""

    def need(rel: str) -> Path:
        path = shared_dir / "data" / "dev" / rel
        if not path.exists():
            pytest.skip(f"shared dev data absent: {rel}")
        return path

    return need

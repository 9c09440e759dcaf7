"""Fixtures of the integration tests (media are generated once per session)."""

from __future__ import annotations

from pathlib import Path

import pytest
from integration_media import make_media, run_cli, truth


@pytest.fixture(scope="session")
def media(tmp_path_factory) -> dict[str, Path]:
    """Every generated input, by name (see ``integration_media.make_media``)."""
    return make_media(tmp_path_factory.mktemp("media"))


@pytest.fixture(scope="session")
def cli():
    """``cli(*args) -> Result``: run the console script."""
    return run_cli


@pytest.fixture(scope="session")
def gt():
    """``gt(i) -> (H, W)`` exact left disparity of frame ``i``."""
    return truth

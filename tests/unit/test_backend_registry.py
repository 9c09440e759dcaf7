"""The backend registry (``disparity/base.py``): built-in backends listed without importing them."""

from __future__ import annotations

import subprocess
import sys

import pytest

from stereo2view.disparity.base import BUILTIN_BACKENDS, create_backend, list_backends


def test_listing_imports_no_backend_and_not_torch():
    """The CLI builds its parser from the list: a run with sgbm, --help and --version start
    without torch (about 3 s of imports)."""
    code = (
        "import sys; from stereo2view.disparity.base import list_backends; "
        "names = list_backends(); "
        "assert 'learned' in names and 'sgbm' in names, names; "
        "loaded = [m for m in ('torch', 'stereo2view.disparity.learned', 'stereo2view.disparity.sgbm') "
        "if m in sys.modules]; "
        "assert not loaded, loaded"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_created_backends_carry_the_table_descriptions():
    create_backend("sgbm")  # imports its module, which registers it
    assert list_backends()["sgbm"] == BUILTIN_BACKENDS["sgbm"][1]
    assert set(BUILTIN_BACKENDS) <= set(list_backends())


def test_unknown_model_names_the_choices():
    with pytest.raises(ValueError, match="choose one of: learned, semidense, sgbm, sgbm-complete"):
        create_backend("nope")

"""Shipped weights load by name, are sha256-checked, and fail with a clear message."""

import json
import shutil

import pytest

from stereo2view.disparity.weights import available_weights, load_weights, weights_dir
from stereo2view.errors import S2VError


def test_shipped_semidense_weights_load():
    assert "semidense_v1" in available_weights()
    state, card = load_weights("semidense_v1")
    assert card["config"]["features"] in {"s2d_unet_v1"}
    assert any(k.startswith("features.") for k in state)


def test_corrupt_or_missing_weights_are_reported(tmp_path):
    for ext in (".safetensors", ".json"):
        shutil.copy(weights_dir() / f"semidense_v1{ext}", tmp_path / f"semidense_v1{ext}")
    with (tmp_path / "semidense_v1.safetensors").open("r+b") as fh:
        fh.seek(200)
        fh.write(b"\x00garbage")
    with pytest.raises(S2VError, match="corrupt"):
        load_weights("semidense_v1", tmp_path)
    with pytest.raises(S2VError, match="missing"):
        load_weights("nope", tmp_path)
    card = json.loads((tmp_path / "semidense_v1.json").read_text())
    assert len(card["sha256"]) == 64

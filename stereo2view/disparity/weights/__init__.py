"""Shipped model weights: safetensors files inside the package, sha256-checked on load.

Each model ``NAME`` ships ``weights/NAME.safetensors`` and ``weights/NAME.json`` (architecture
and kwargs, sha256 of the tensor file, training facts). Loading needs only the name; a missing
or corrupt file raises :class:`~stereo2view.errors.S2VError` that says how to restore it.
"""

from __future__ import annotations

import hashlib
import json
import logging
from importlib import resources
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file

from ...errors import S2VError

log = logging.getLogger(__name__)


def weights_dir() -> Path:
    return Path(str(resources.files("stereo2view.disparity.weights")))


def sha256_of(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def available_weights() -> list[str]:
    return sorted(p.stem for p in weights_dir().glob("*.json"))


def load_weights(name: str, folder: Path | None = None) -> tuple[dict[str, torch.Tensor], dict]:
    """``(state_dict, card)`` of shipped model ``name``; checks the sha256 recorded in the card."""
    folder = folder or weights_dir()
    card_path, tensor_path = folder / f"{name}.json", folder / f"{name}.safetensors"
    if not card_path.exists() or not tensor_path.exists():
        raise S2VError(
            f"weights for model {name!r} are missing from {folder}; reinstall stereo2view "
            f"or retrain with 'stereo2view train' and export the checkpoint"
        )
    card = json.loads(card_path.read_text())
    digest = sha256_of(tensor_path)
    if digest != card.get("sha256"):
        raise S2VError(
            f"weights file {tensor_path} is corrupt (sha256 {digest[:12]}… does not match "
            f"{str(card.get('sha256'))[:12]}…); reinstall stereo2view"
        )
    return load_file(str(tensor_path)), card


def export_checkpoint(
    checkpoint: Path, name: str, dest: Path | None = None, extra: dict | None = None
) -> Path:
    """Write a training checkpoint's model as ``dest/name.safetensors`` + ``name.json``: its
    weight average (``"ema"``) where it has one, else the raw weights."""
    ck = torch.load(checkpoint, map_location="cpu", weights_only=False)
    dest = dest or weights_dir()
    dest.mkdir(parents=True, exist_ok=True)
    tensor_path = dest / f"{name}.safetensors"
    tmp = tensor_path.with_suffix(".tmp")
    state = ck.get("ema", ck["model"])
    save_file({k: v.contiguous() for k, v in state.items()}, str(tmp))
    tmp.chmod(0o644)
    tmp.replace(tensor_path)
    card = {
        "name": name,
        "arch": ck.get("arch", "SemiDenseNet"),
        "config": ck["config"],
        "sha256": sha256_of(tensor_path),
        "step": ck["step"],
        "train_wall_s": round(ck.get("wall", 0.0), 1),
        "weights": "ema" if "ema" in ck else "raw",
        "train_config": ck.get("train_config", {}),
        **(extra or {}),
    }
    (dest / f"{name}.json").write_text(json.dumps(card, indent=2) + "\n")
    log.info("exported %s (step %d) to %s", checkpoint, ck["step"], tensor_path)
    return tensor_path

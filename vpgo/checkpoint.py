"""Checkpoints: written atomically, read with ``torch.load(weights_only=True)`` (no unpickling of code)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import torch

from vpgo.model import VPGO, VPGOConfig

SOFTWARE_VERSION = "vpgo-foresight 0.1.0"


class CheckpointError(ValueError):
    """A checkpoint that is missing, corrupt, or made for another model."""


def save_checkpoint(path: str | Path, payload: dict) -> Path:
    """``torch.save`` to a temporary file in the same directory, then rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        torch.save({**payload, "software_version": SOFTWARE_VERSION}, tmp)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict:
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file")
    try:
        payload = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as error:  # torch raises several types for corrupt or foreign files
        raise CheckpointError(f"{path}: not a readable checkpoint ({type(error).__name__}: "
                              f"{str(error).splitlines()[0][:200]})") from None
    if not isinstance(payload, dict) or "model" not in payload or "model_config" not in payload:
        raise CheckpointError(f"{path}: not a VP-GO checkpoint (no model weights and config inside)")
    return payload


def model_from_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> VPGO:
    """The model a checkpoint describes, with its weights."""
    payload = load_checkpoint(path, map_location)
    config = payload["model_config"]
    config = VPGOConfig(**{**config, "image_size": tuple(config["image_size"])})
    model = VPGO(config)
    model.load_state_dict(payload["model"])
    return model


def check_same_config(path: str | Path, saved: dict, expected: dict) -> None:
    """Refuse weights made for another architecture, naming the fields that differ."""
    saved = {**saved, "image_size": tuple(saved["image_size"])}
    expected = {**expected, "image_size": tuple(expected["image_size"])}
    differ = [f"{k}: checkpoint {saved.get(k)!r} vs run {expected.get(k)!r}"
              for k in sorted(set(saved) | set(expected)) if saved.get(k) != expected.get(k)]
    if differ:
        raise CheckpointError(f"{path}: made for another model config ({'; '.join(differ)})")

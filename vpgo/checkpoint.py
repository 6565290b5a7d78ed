"""Checkpoints: written atomically, read with ``torch.load(weights_only=True)`` (no unpickling of code)."""

from __future__ import annotations

from dataclasses import asdict, fields
from pathlib import Path

import torch

from collect.files import SOFTWARE_VERSION, atomic_write
from vpgo.model import VPGO, VPGOConfig

# The shipped default: `small`, trained by scripts/train_default_model.sh (docs/model-card.md).
DEFAULT_CHECKPOINT = Path(__file__).parent / "weights" / "vpgo_small_grasp.pt"


class CheckpointError(ValueError):
    """A checkpoint that is missing, corrupt, or made for another model."""


def save_checkpoint(path: str | Path, payload: dict) -> Path:
    """``torch.save`` to a temporary file in the same directory, then rename."""
    with atomic_write(path) as tmp:
        torch.save({**payload, "software_version": SOFTWARE_VERSION}, tmp)
    return Path(path)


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


def resolve_checkpoint(path: str | Path | None) -> Path:
    """``path``, or the shipped default model when none is given."""
    if path:
        return Path(path)
    if not DEFAULT_CHECKPOINT.is_file():
        raise CheckpointError(f"no --checkpoint given and the shipped model {DEFAULT_CHECKPOINT} is missing; "
                              "train one with train-vpgo and pass --checkpoint PATH")
    return DEFAULT_CHECKPOINT


# Config fields of experiments removed from the code (tag experiments-2026-12,
# docs/negative-results.md), with the value that meant "off": a checkpoint that has them off
# loads, one that used them is refused.
RETIRED = {"use_labels": False, "action_offsets": False, "skips": "last_context", "transport": False,
           "gripper_camera": (), "n_labels": None, "label_channels": None}


def model_config(saved: dict, source: str | Path) -> VPGOConfig:
    """The :class:`VPGOConfig` a checkpoint's ``model_config`` describes (lists as tuples)."""
    saved = {key: tuple(value) if isinstance(value, list) else value for key, value in saved.items()}
    used = [f"{key}={saved[key]!r}" for key, off in RETIRED.items() if key in saved and off is not None
            and saved[key] != off]
    if used:
        raise CheckpointError(f"{source}: made with {', '.join(used)}, an experiment this version removed; "
                              "load it with the code at git tag experiments-2026-12")
    known = {f.name for f in fields(VPGOConfig)}
    return VPGOConfig(**{key: value for key, value in saved.items() if key in known})


def model_from_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> VPGO:
    """The model a checkpoint describes, with its weights."""
    payload = load_checkpoint(path, map_location)
    model = VPGO(model_config(payload["model_config"], path))
    model.load_state_dict(payload["model"])
    return model


# What fine-tuning may add to a checkpoint's model: the carry path, its config fields and the
# weights that come with it, which keep their initial values (the other fields must stay as
# they were).
ADDED_BY_FINE_TUNING = {"camera": ("decoder.held.",), "carry_radius": (), "carry_lag": (), "carry_sag": ()}
# ... and what it may add to a model that carries already: fields without weights of their own.
ADDED_TO_A_CARRY_MODEL = ("carry_paste",)


def check_same_config(path: str | Path, saved: dict, expected: dict, fine_tuning: bool = False) -> None:
    """Refuse weights made for another architecture, naming the fields that differ. A field the
    checkpoint lacks (added to VPGOConfig since) counts as its default: the old behaviour. When
    ``fine_tuning`` a checkpoint without the carry path, the fields of ``ADDED_BY_FINE_TUNING``
    may differ: they add it; with it, those of ``ADDED_TO_A_CARRY_MODEL``."""
    saved = asdict(model_config(saved, path))
    expected = {k: tuple(v) if isinstance(v, list) else v for k, v in expected.items()}
    adding = fine_tuning and not saved["camera"]
    differ = [f"{k}: checkpoint {saved.get(k)!r} vs run {expected.get(k)!r}"
              for k in sorted(set(saved) | set(expected)) if saved.get(k) != expected.get(k)
              and not (adding and k in ADDED_BY_FINE_TUNING) and not (fine_tuning and k in ADDED_TO_A_CARRY_MODEL)]
    if differ:
        raise CheckpointError(f"{path}: made for another model config ({'; '.join(differ)})")


def load_fine_tuned(path: str | Path, model: VPGO, weights: dict) -> None:
    """``weights`` (from ``path``) into ``model``; only the weights that fine-tuning adds
    (``ADDED_BY_FINE_TUNING``) may be missing, and they keep their initial values."""
    added = tuple(prefix for prefixes in ADDED_BY_FINE_TUNING.values() for prefix in prefixes)
    missing, unexpected = model.load_state_dict(weights, strict=False)
    missing = [k for k in missing if not k.startswith(added)]
    if missing or unexpected:
        raise CheckpointError(f"{path}: weights do not fit the model (missing {missing}, unexpected {unexpected})")


def export_weights(source: str | Path, destination: str | Path, carry_paste: float | None = None) -> Path:
    """A weights-only copy of a training checkpoint (no optimiser state): what ships as the default.
    ``carry_paste`` (pixels) sets that field of a carry model's config: it has no weights, so
    it may be switched on after training (``train_config`` keeps what the training ran)."""
    payload = load_checkpoint(source)
    keep = ("model", "model_config", "step", "train_config", "data")
    exported = {k: payload[k] for k in keep if k in payload}
    if carry_paste is not None:
        if carry_paste < 0:
            raise ValueError(f"--carry-paste must be >= 0 pixels, got {carry_paste}")
        if not model_config(payload["model_config"], source).camera:
            raise CheckpointError(f"{source}: --carry-paste pastes along the carry path; this model has none")
        exported["model_config"] = {**payload["model_config"], "carry_paste": float(carry_paste)}
    return save_checkpoint(destination, exported)

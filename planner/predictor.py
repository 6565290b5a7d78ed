"""The inference API planners use, and the checks that a model fits the environment.

A model is anything with ``predict(context_frames, actions, samples, states=, temperature=) -> frames``:
context (B, c, 3, H, W) in [0, 1], actions (B, c - 1 + horizon, A), the end effector's states
at the context frames (B, c, S) or None, result (B, samples, horizon, 3, H, W); VP-GO's
:meth:`vpgo.model.VPGO.predict` is one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
import torch


PRECISIONS = ("bf16", "fp32")


class VideoModel(Protocol):
    def predict(self, context_frames: torch.Tensor, actions: torch.Tensor, samples: int = 1,
                states: torch.Tensor | None = None, temperature: float = 1.0) -> torch.Tensor: ...


class ModelMismatch(ValueError):
    """A checkpoint made for other images or actions than the environment's."""


def check_model_fits(model, image_size: tuple[int, int], action_dim: int, source: str) -> None:
    cfg = getattr(model, "cfg", None)
    if cfg is None:
        return
    if tuple(cfg.image_size) != tuple(image_size):
        raise ModelMismatch(f"{source}: trained on {cfg.image_size[0]}x{cfg.image_size[1]} images, the environment "
                            f"renders {image_size[0]}x{image_size[1]}; use a checkpoint trained at that size")
    if cfg.action_dim != action_dim:
        raise ModelMismatch(f"{source}: trained with {cfg.action_dim}-d actions, the environment takes {action_dim}-d")
    if cfg.use_state or cfg.use_labels:
        raise ModelMismatch(f"{source}: needs robot-state or label inputs, which planned futures do not have")


def check_model_camera(model, intrinsics, position: np.ndarray, rotation: np.ndarray, source: str) -> None:
    """A model that carries along the gripper's path projects it through the camera it was
    trained with (``VPGOConfig.gripper_camera``); the environment's camera (``intrinsics`` at the
    model's image size, world-frame ``position`` in m and ``rotation``) must be that one."""
    from vpgo.model import gripper_camera

    trained = getattr(getattr(model, "cfg", None), "gripper_camera", ())
    if not trained:
        return
    ours = np.array(gripper_camera(intrinsics, position, np.asarray(rotation)))
    if not np.allclose(ours, trained, atol=1e-3):
        raise ModelMismatch(f"{source}: carries along the gripper's path through its training camera at "
                            f"{np.round(trained[4:7], 3).tolist()} (fx {trained[0]:.2f}); the environment's camera "
                            f"is at {np.round(position, 3).tolist()} (fx {intrinsics.fx:.2f}); use a model "
                            "trained with this camera")


@dataclass
class Imagination:
    """Predicts futures of candidate action sequences from the observed history."""

    model: VideoModel
    context: int = 2
    samples: int = 1  # model samples per candidate
    temperature: float = 1.0  # of the latent's prior (0: its mean, a deterministic prediction)
    chunk: int = 256  # candidates per model call
    device: str | torch.device = "cpu"
    precision: str = "bf16"  # bf16 autocast (predictions 39-42 dB from fp32's, ~1.7x faster on CPU) or fp32

    def rollouts(self, frames: np.ndarray, past_actions: np.ndarray, candidates: np.ndarray,
                 state: np.ndarray | None = None) -> torch.Tensor:
        """frames (>= context, H, W, 3) uint8 observed so far, past_actions (len(frames) - 1, A),
        candidates (N, T, A) -> predicted (N, samples, T, 3, H, W) in [0, 1]. ``state`` (S,): the
        end effector's at the last frame, for models that carry along the gripper's path."""
        context = torch.from_numpy(np.ascontiguousarray(frames[-self.context:])).permute(0, 3, 1, 2).float() / 255
        # Only the last context state is known here; a model carrying along the gripper's path
        # reads its path from that one on.
        states = None if state is None else torch.as_tensor(state, dtype=torch.float32).expand(self.context, -1)
        past = np.asarray(past_actions[len(past_actions) - (self.context - 1):], np.float32)
        past = np.broadcast_to(past, (len(candidates), *past.shape)) if len(past) else \
            np.zeros((len(candidates), 0, candidates.shape[-1]), np.float32)
        actions = torch.from_numpy(np.concatenate([past, candidates.astype(np.float32)], axis=1))
        if self.precision not in PRECISIONS:
            raise ValueError(f"--precision must be one of {PRECISIONS}, got {self.precision!r}")
        device_type = torch.device(self.device).type
        out = []
        for start in range(0, len(candidates), self.chunk):
            batch = actions[start: start + self.chunk].to(self.device)
            ctx = context[None].expand(len(batch), -1, -1, -1, -1).to(self.device)
            known = None if states is None else states[None].expand(len(batch), -1, -1).to(self.device)
            with torch.autocast(device_type, dtype=torch.bfloat16, enabled=self.precision == "bf16"):
                predicted = self.model.predict(ctx, batch, self.samples, known, temperature=self.temperature)
            out.append(predicted.float().cpu())
        return torch.cat(out)

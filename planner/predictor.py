"""The inference API planners use, and the checks that a model fits the environment.

A model is anything with ``predict(context_frames, actions, samples, states=, temperature=, centring=)
-> frames``: context (1, c, 3, H, W) in [0, 1], shared by all (B) candidates, actions (B, c - 1 + horizon,
A), the end effector's states at the context frames (1, c, S) or None, each candidate's grasp
centring (B, 2; m, world xy; :func:`vpgo.carry.carry_path`) or None, result
(B, samples, horizon, 3, H, W); VP-GO's :meth:`vpgo.model.VPGO.predict` is one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
import torch

from vpgo.device import Precision

CHUNK = 256  # candidates per model call: bounds memory, larger batches gain nothing on a CPU


class VideoModel(Protocol):
    def predict(self, context_frames: torch.Tensor, actions: torch.Tensor, samples: int = 1,
                states: torch.Tensor | None = None, temperature: float = 1.0,
                centring: torch.Tensor | None = None) -> torch.Tensor: ...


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
    if cfg.use_state:
        raise ModelMismatch(f"{source}: needs robot-state inputs at every step, which planned futures do not have")


def check_model_camera(model, intrinsics, position: np.ndarray, rotation: np.ndarray, source: str) -> None:
    """A model with the carry path projects the gripper's path through the camera it was trained
    with (``VPGOConfig.camera``); the environment's camera (``intrinsics`` at the model's image
    size, world-frame ``position`` in m and ``rotation``) must be that one."""
    from vpgo.carry import camera_numbers

    trained = getattr(getattr(model, "cfg", None), "camera", ())
    if trained and not np.allclose(camera_numbers(intrinsics, position, rotation), trained, atol=1e-3):
        raise ModelMismatch(f"{source}: carries along the gripper's path through its training camera at "
                            f"{np.round(trained[4:7], 3).tolist()} (fx {trained[0]:.2f}); the environment's camera "
                            f"is at {np.round(position, 3).tolist()} (fx {intrinsics.fx:.2f}); use a model trained "
                            "with this camera")


@dataclass
class Imagination:
    """Predicts futures of candidate action sequences from the observed history."""

    model: VideoModel
    context: int  # frames the model starts from
    samples: int  # model samples per candidate
    temperature: float  # of the latent's prior (0: its mean, a deterministic prediction)
    precision: Precision  # bf16 autocast or fp32 (vpgo.device.resolve_precision)
    device: torch.device

    def rollouts(self, frames: np.ndarray, past_actions: np.ndarray, candidates: np.ndarray,
                 state: np.ndarray | None = None, centring: np.ndarray | None = None) -> torch.Tensor:
        """frames (>= context, H, W, 3) uint8 observed so far, past_actions (len(frames) - 1, A),
        candidates (N, T, A) -> predicted (N, samples, T, 3, H, W) in [0, 1]. ``state`` (S,): the
        end effector's at the last frame; ``centring`` (N, 2): each candidate's grasp centring
        (``collect.grasp_sampler.centring_offset``), None where unknown."""
        context = torch.from_numpy(np.ascontiguousarray(frames[-self.context:])).permute(0, 3, 1, 2).float() / 255
        context = context[None].to(self.device)
        # Only the last context state is known here.
        states = None if state is None else \
            torch.as_tensor(state, dtype=torch.float32).expand(1, self.context, -1).to(self.device)
        past = np.asarray(past_actions[len(past_actions) - (self.context - 1):], np.float32)
        past = np.broadcast_to(past, (len(candidates), *past.shape)) if len(past) else \
            np.zeros((len(candidates), 0, candidates.shape[-1]), np.float32)
        actions = torch.from_numpy(np.concatenate([past, candidates.astype(np.float32)], axis=1))
        dtype = self.precision.dtype
        out = []
        for start in range(0, len(candidates), CHUNK):
            batch = actions[start: start + CHUNK].to(self.device)
            offsets = None if centring is None else \
                torch.as_tensor(centring[start: start + CHUNK], dtype=torch.float32).to(self.device)
            with torch.autocast(self.device.type, dtype=dtype, enabled=dtype is not None):
                predicted = self.model.predict(context, batch, self.samples, states, temperature=self.temperature,
                                               centring=offsets)
            out.append(predicted.float().cpu())
        return torch.cat(out)

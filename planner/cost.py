"""Goal-image costs of predicted videos: lower is closer to the goal."""

from __future__ import annotations

import torch

COSTS = ("l2", "l1")


def frame_weights(horizon: int, final_weight: float) -> torch.Tensor:
    """Weights over predicted frames, summing to 1: ``final_weight`` on the last frame, the
    rest rising linearly over the earlier ones (the end state matters most, the way there a bit)."""
    if horizon == 1:
        return torch.ones(1)
    ramp = torch.arange(1, horizon, dtype=torch.float32)
    return torch.cat([(1 - final_weight) * ramp / ramp.sum(), torch.tensor([final_weight])])


def goal_cost(frames: torch.Tensor, goal: torch.Tensor, kind: str = "l2", final_weight: float = 0.5) -> torch.Tensor:
    """frames (B, S, H, 3, h, w) and goal (3, h, w) in [0, 1] -> (B,) weighted over frames by
    :func:`frame_weights`, averaged over the S model samples. "l2" is the mean squared pixel
    error, "l1" the mean absolute one."""
    if kind not in COSTS:
        raise ValueError(f"cost must be one of {COSTS}, got {kind!r}")
    b, s, h = frames.shape[:3]
    difference = frames - goal.to(frames.device, frames.dtype)
    per_frame = (difference**2 if kind == "l2" else difference.abs()).flatten(3).mean(3)
    return (per_frame * frame_weights(h, final_weight).to(frames.device)).sum(2).mean(1)

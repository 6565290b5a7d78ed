"""Goal-image costs of predicted videos: lower is closer to the goal."""

from __future__ import annotations

import torch

COSTS = ("l2", "l1", "feature", "l2_sum")


def frame_weights(horizon: int, final_weight: float) -> torch.Tensor:
    """Weights over predicted frames, summing to 1: ``final_weight`` on the last frame, the
    rest rising linearly over the earlier ones (the end state matters most, the way there a bit)."""
    if horizon == 1:
        return torch.ones(1)
    ramp = torch.arange(1, horizon, dtype=torch.float32)
    return torch.cat([(1 - final_weight) * ramp / ramp.sum(), torch.tensor([final_weight])])


def goal_cost(frames: torch.Tensor, goal: torch.Tensor, kind: str = "l2", final_weight: float = 0.5,
              encoder: torch.nn.Module | None = None) -> torch.Tensor:
    """frames (B, S, H, 3, h, w) and goal (3, h, w) in [0, 1] -> (B,) weighted over frames,
    averaged over the S model samples. "l2" is the mean squared pixel error, "l1" the mean
    absolute one, "feature" the mean squared difference of ``encoder`` features (the
    model's own image encoder); those are weighted over frames by :func:`frame_weights`.
    "l2_sum" is VP2's: squared pixel error summed over pixels and over every predicted
    frame, equally (``final_weight`` unused)."""
    if kind not in COSTS:
        raise ValueError(f"cost must be one of {COSTS}, got {kind!r}")
    b, s, h = frames.shape[:3]
    goal = goal.to(frames.device, frames.dtype)
    if kind == "feature":
        if encoder is None:
            raise ValueError("the feature cost needs the model's encoder")
        with torch.no_grad():
            predicted = encoder(frames.flatten(0, 2))[0]
            target = encoder(goal[None])[0]
        per_frame = ((predicted - target) ** 2).flatten(1).mean(1).view(b, s, h)
    else:
        difference = frames - goal
        if kind == "l2_sum":
            return (difference**2).flatten(2).sum(2).mean(1)
        per_frame = (difference**2 if kind == "l2" else difference.abs()).flatten(3).mean(3)
    return (per_frame * frame_weights(h, final_weight).to(frames.device)).sum(2).mean(1)

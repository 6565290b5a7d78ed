"""Frame-quality metrics on images in [0, 1] (data range 1.0)."""

from __future__ import annotations

import torch


def psnr(prediction: torch.Tensor, target: torch.Tensor, eps: float = 1e-10) -> torch.Tensor:
    """PSNR (dB) per image over the last three dims (C, H, W)."""
    mse = ((prediction.float() - target.float()) ** 2).mean(dim=(-3, -2, -1))
    return 10 * torch.log10(1.0 / (mse + eps))

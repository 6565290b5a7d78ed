"""Per-frame quality on images in [0, 1] (data range 1.0), the protocol of FACTS section 4.

Each takes (..., C, H, W) tensors and returns one value per image (...).
"""

from __future__ import annotations

import torch

# Identical images have MSE 0 and infinite PSNR; the epsilon caps them at 100 dB.
PSNR_EPS = 1e-10
SSIM_WINDOW, SSIM_SIGMA, SSIM_K1, SSIM_K2 = 11, 1.5, 0.01, 0.03


def psnr(prediction: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """PSNR (dB) per image over (C, H, W), data range 1.0, at most 100 dB."""
    mse = ((prediction.float() - target.float()) ** 2).mean(dim=(-3, -2, -1))
    return 10 * torch.log10(1.0 / (mse + PSNR_EPS))


def masked_psnr(prediction: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """PSNR (dB) per image over the pixels where ``mask`` (..., H, W) is true, all channels;
    NaN where the mask is empty (no score rather than a made-up one)."""
    weight = mask.float().unsqueeze(-3)
    squared = ((prediction.float() - target.float()) ** 2 * weight).sum(dim=(-3, -2, -1))
    count = weight.sum(dim=(-3, -2, -1)) * prediction.shape[-3]
    value = 10 * torch.log10(1.0 / (squared / count.clamp(min=1) + PSNR_EPS))
    return torch.where(count > 0, value, torch.full_like(value, float("nan")))


def _valid_blur_matrix(size: int, device: torch.device) -> torch.Tensor:
    """(size, size - 10): right-multiplying by it applies the 11-tap Gaussian where it fits."""
    x = torch.arange(SSIM_WINDOW, dtype=torch.float64, device=device) - (SSIM_WINDOW - 1) / 2
    taps = torch.exp(-(x**2) / (2 * SSIM_SIGMA**2))
    taps = taps / taps.sum()
    out = size - SSIM_WINDOW + 1
    matrix = torch.zeros(size, out, dtype=torch.float64, device=device)
    for k in range(SSIM_WINDOW):
        matrix[torch.arange(out) + k, torch.arange(out)] = taps[k]
    return matrix


def ssim(prediction: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """SSIM per image: 11x11 Gaussian window (sigma 1.5), K1 0.01, K2 0.03, data range 1.0.

    Local statistics use population (not sample) variances, the map is taken where the
    window fits inside the image (no padding), then averaged over pixels and channels:
    scikit-image's ``gaussian_weights=True`` settings. The separable window is applied
    as two matrix products (fast for many small images), in float32 (1e-6 of float64).
    """
    shape = prediction.shape
    x = prediction.reshape(-1, *shape[-2:]).float()
    y = target.reshape(-1, *shape[-2:]).float()
    rows = _valid_blur_matrix(shape[-2], x.device).T.float()
    cols = _valid_blur_matrix(shape[-1], x.device).float()

    def blur(image: torch.Tensor) -> torch.Tensor:  # two large matrix products, not N small ones
        n, h, w = image.shape
        across = (image.reshape(n * h, w) @ cols).view(n, h, -1)
        down = rows @ across.transpose(0, 1).reshape(h, -1)
        return down.view(rows.shape[0], n, -1).transpose(0, 1)

    mu_x, mu_y = blur(x), blur(y)
    var_x = blur(x * x) - mu_x**2
    var_y = blur(y * y) - mu_y**2
    cov = blur(x * y) - mu_x * mu_y
    c1, c2 = SSIM_K1**2, SSIM_K2**2
    ssim_map = ((2 * mu_x * mu_y + c1) * (2 * cov + c2)) / ((mu_x**2 + mu_y**2 + c1) * (var_x + var_y + c2))
    return ssim_map.mean(dim=(-2, -1)).view(*shape[:-2]).mean(dim=-1).float()

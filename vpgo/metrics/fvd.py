"""Frechet Video Distance (Unterthiner et al. 2019) on I3D Kinetics-400 logits."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from vpgo.metrics.i3d import MIN_FRAMES, InceptionI3D

I3D_SIZE = 224
RESIZE_METHOD = "bilinear (align_corners=False) to 224x224, scaled to [-1, 1]"


@torch.no_grad()
def i3d_features(i3d: InceptionI3D, videos: torch.Tensor, batch_size: int = 8) -> np.ndarray:
    """(N, T, 3, H, W) in [0, 1] -> (N, 400) float64 logits averaged over time."""
    if videos.shape[1] < MIN_FRAMES:
        raise ValueError(f"FVD needs clips of at least {MIN_FRAMES} frames (context + horizon), "
                         f"got {videos.shape[1]}: use a longer --horizon")
    device = next(i3d.parameters()).device
    out = []
    for chunk in videos.split(batch_size):
        n, t = chunk.shape[:2]
        frames = F.interpolate(chunk.flatten(0, 1).to(device).float(), size=(I3D_SIZE, I3D_SIZE), mode="bilinear",
                               align_corners=False)
        clip = (frames * 2 - 1).view(n, t, 3, I3D_SIZE, I3D_SIZE).permute(0, 2, 1, 3, 4)
        out.append(i3d(clip).double().cpu())
    return torch.cat(out).numpy()


def trace_sqrt_product(sigma_a: np.ndarray, sigma_b: np.ndarray) -> float:
    """tr(sqrt(A B)) for symmetric PSD A, B: the eigenvalues of A B equal those of the
    symmetric PSD sqrt(A) B sqrt(A), so two symmetric eigendecompositions suffice (no
    complex parts, no iteration, stable for the rank-deficient covariances of few videos)."""
    values, vectors = np.linalg.eigh(sigma_a)
    root_a = (vectors * np.sqrt(np.clip(values, 0, None))) @ vectors.T
    middle = root_a @ sigma_b @ root_a
    return float(np.sqrt(np.clip(np.linalg.eigvalsh((middle + middle.T) / 2), 0, None)).sum())


def frechet_distance(features_a: np.ndarray, features_b: np.ndarray) -> float:
    """||mu_a - mu_b||^2 + tr(S_a) + tr(S_b) - 2 tr(sqrt(S_a S_b)) of the feature Gaussians."""
    if len(features_a) < 2 or len(features_b) < 2:
        raise ValueError("the Frechet distance needs at least 2 videos per set")
    mu_a, mu_b = features_a.mean(0), features_b.mean(0)
    sigma_a, sigma_b = np.cov(features_a, rowvar=False), np.cov(features_b, rowvar=False)
    distance = ((mu_a - mu_b) ** 2).sum() + np.trace(sigma_a) + np.trace(sigma_b) \
        - 2 * trace_sqrt_product(sigma_a, sigma_b)
    return max(float(distance), 0.0)

"""Video-prediction metrics: PSNR, SSIM, LPIPS and FVD, as the papers report them, and PSNR inside a mask."""

from vpgo.metrics.frame import masked_psnr, psnr, ssim
from vpgo.metrics.fvd import RESIZE_METHOD, frechet_distance, i3d_features
from vpgo.metrics.i3d import MIN_FRAMES, load_i3d
from vpgo.metrics.lpips import LPIPS, MetricUnavailable

__all__ = ["LPIPS", "MIN_FRAMES", "RESIZE_METHOD", "MetricUnavailable", "frechet_distance", "i3d_features",
           "load_i3d", "masked_psnr", "psnr", "ssim"]

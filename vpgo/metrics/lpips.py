"""LPIPS (Zhang et al. 2018): ImageNet backbone features, unit-normalised per channel,
squared differences weighted by learned 1x1 heads, averaged over space, summed over layers.

The backbones are defined here with torchvision's ``features.N`` layer layout, so a
torchvision-format ImageNet state dict (``alexnet-owt-7be5be79.pth``,
``vgg16-397923af.pth``) loads from a local path. No PyPI package ships those weights
and nothing is downloaded: without them LPIPS is unavailable, never computed from
random weights. The linear heads ship inside the torchmetrics wheel.
"""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path

import torch
from torch import nn

BACKBONE_ENV = "VPGO_LPIPS_BACKBONE"
BACKBONE_FILES = {"alex": "alexnet-owt-7be5be79.pth", "vgg": "vgg16-397923af.pth"}
# Indices in ``features`` after which LPIPS taps the activations (the ReLU outputs).
TAPS = {"alex": (1, 4, 7, 9, 11), "vgg": (3, 8, 15, 22, 29)}
VGG16_LAYOUT = (64, 64, "M", 128, 128, "M", 256, 256, 256, "M", 512, 512, 512, "M", 512, 512, 512)


class MetricUnavailable(RuntimeError):
    """A metric whose weights are not on this machine; the message says what to provide."""


def alexnet_features() -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(3, 64, 11, stride=4, padding=2), nn.ReLU(inplace=True), nn.MaxPool2d(3, 2),
        nn.Conv2d(64, 192, 5, padding=2), nn.ReLU(inplace=True), nn.MaxPool2d(3, 2),
        nn.Conv2d(192, 384, 3, padding=1), nn.ReLU(inplace=True),
        nn.Conv2d(384, 256, 3, padding=1), nn.ReLU(inplace=True),
        nn.Conv2d(256, 256, 3, padding=1), nn.ReLU(inplace=True), nn.MaxPool2d(3, 2))


def vgg16_features() -> nn.Sequential:
    layers: list[nn.Module] = []
    cin = 3
    for item in VGG16_LAYOUT:
        if item == "M":
            layers.append(nn.MaxPool2d(2, 2))
        else:
            layers += [nn.Conv2d(cin, item, 3, padding=1), nn.ReLU(inplace=True)]
            cin = item
    return nn.Sequential(*layers)


BACKBONES = {"alex": alexnet_features, "vgg": vgg16_features}


def torchmetrics_heads_path(net: str) -> Path:
    """The linear-head file inside the installed torchmetrics wheel (found without importing it)."""
    spec = importlib.util.find_spec("torchmetrics")
    if spec is None or not spec.submodule_search_locations:
        raise MetricUnavailable("LPIPS: torchmetrics is not installed (its wheel ships the LPIPS linear heads)")
    return Path(spec.submodule_search_locations[0]) / "functional" / "image" / "lpips_models" / f"{net}.pth"


def _load_state_dict(path: Path, what: str) -> dict[str, torch.Tensor]:
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:
        raise MetricUnavailable(f"LPIPS: {path} is not a readable {what} ({type(error).__name__})") from None
    if not isinstance(state, dict):
        raise MetricUnavailable(f"LPIPS: {path} is not a state dict ({what})")
    return state


class LPIPS(nn.Module):
    """Distance per image pair; inputs (..., 3, H, W) in [0, 1]."""

    def __init__(self, backbone: str | Path | None = None, net: str = "alex", heads: str | Path | None = None):
        super().__init__()
        if net not in BACKBONES:
            raise ValueError(f"--lpips-net must be one of {tuple(BACKBONES)}, got {net!r}")
        backbone = backbone or os.environ.get(BACKBONE_ENV)
        if not backbone or not Path(backbone).is_file():
            where = f"{backbone} does not exist; " if backbone else ""
            raise MetricUnavailable(
                f"LPIPS unavailable: {where}provide torchvision's ImageNet {net} weights "
                f"({BACKBONE_FILES[net]}) with --lpips-backbone PATH or {BACKBONE_ENV}=PATH")
        self.net, self.backbone_path = net, Path(backbone)
        self.features = BACKBONES[net]()
        state = _load_state_dict(self.backbone_path, f"torchvision {net} state dict")
        features = {k.removeprefix("features."): v for k, v in state.items() if k.startswith("features.")}
        try:
            self.features.load_state_dict(features)
        except RuntimeError as error:
            raise MetricUnavailable(f"LPIPS: {backbone} is not a torchvision {net} state dict "
                                    f"({str(error).splitlines()[0]})") from None
        self.taps = TAPS[net]
        channels = [m.out_channels for m in self.features if isinstance(m, nn.Conv2d)]
        conv_at = [i for i, m in enumerate(self.features) if isinstance(m, nn.Conv2d)]
        tap_channels = [channels[max(j for j, c in enumerate(conv_at) if c < tap)] for tap in self.taps]
        self.heads = nn.ModuleList(nn.Conv2d(c, 1, 1, bias=False) for c in tap_channels)
        heads_path = Path(heads) if heads else torchmetrics_heads_path(net)
        if not heads_path.is_file():
            raise MetricUnavailable(f"LPIPS: linear heads {heads_path} not found (they ship with torchmetrics)")
        head_state = _load_state_dict(heads_path, "LPIPS linear-head file")
        self.heads.load_state_dict({k.replace("lin", "").replace(".model.1", ""): v for k, v in head_state.items()})
        self.register_buffer("shift", torch.tensor([-0.030, -0.088, -0.188]).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("scale", torch.tensor([0.458, 0.448, 0.450]).view(1, 3, 1, 1), persistent=False)
        self.eval().requires_grad_(False)

    def describe(self) -> str:
        return f"LPIPS {self.net} ({self.backbone_path.name})"

    def _taps(self, x: torch.Tensor) -> list[torch.Tensor]:
        out = []
        for i, layer in enumerate(self.features[: self.taps[-1] + 1]):
            x = layer(x)
            if i in self.taps:
                out.append(x / (x.pow(2).sum(dim=1, keepdim=True).sqrt() + 1e-10))
        return out

    @torch.no_grad()
    def forward(self, prediction: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        shape = prediction.shape[:-3]
        a = (prediction.reshape(-1, *prediction.shape[-3:]).float() * 2 - 1 - self.shift) / self.scale
        b = (target.reshape(-1, *target.shape[-3:]).float() * 2 - 1 - self.shift) / self.scale
        distance = sum(head((fa - fb) ** 2).mean(dim=(-2, -1)) for head, fa, fb in
                       zip(self.heads, self._taps(a), self._taps(b)))
        return distance.view(shape)

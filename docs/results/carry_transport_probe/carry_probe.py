"""What the transport does on validation windows (teacher forcing): its translation against the
simulator's object flow at carried-object pixels (a pixel or more per step), and its carried
weight there and elsewhere; then train-vpgo's validation (rollouts from the prior)."""
import os, sys
os.environ.setdefault("MUJOCO_GL", "egl")
import torch
from torch.utils.data import DataLoader
from collect.dataset import EpisodeDataset
from vpgo.checkpoint import model_from_checkpoint
from vpgo.train import validate

ckpt, data = sys.argv[1], sys.argv[2]
model = model_from_checkpoint(ckpt).eval()
ds = EpisodeDataset([data], "val", 2, 43, model.cfg.image_size, object_flow=True, starts="action")
sums = {}
def add(k, v):
    s, n = sums.get(k, (0.0, 0)); sums[k] = (s + float(v.sum()), n + v.numel())
torch.manual_seed(0)
with torch.no_grad():
    for i in range(min(16, len(ds))):
        b = {k: v[None] for k, v in ds[i].items()}
        out = model(b["images"], b["actions"], b["states"], b["labels"], context=2)
        true = b["object_flow"][0]  # (T-1, 2, H, W)
        carried = true.norm(dim=1) > 1.0
        add("carried_pixels_fraction", carried.float())
        add("zero_translation_error_px", true.abs().sum(1)[carried])
        if "translation" in out:
            translation = out["translation"][0][..., None, None].expand_as(true)
            add("translation_error_px", (translation - true.nan_to_num()).abs().sum(1)[carried])
            weight = out["carried"][0]
            add("carried_weight_on_carried", weight[carried]); add("carried_weight_elsewhere", weight[~carried])
for k, (s, n) in sums.items():
    print(f"{k}: {s / max(n, 1):.3f}")
val = EpisodeDataset([data], "val", 2, 43, model.cfg.image_size, object_masks=True, starts="action")
print({k: round(v, 2) for k, v in validate(model, DataLoader(val, batch_size=8), 2, torch.device("cpu"), 64, 4).items()})

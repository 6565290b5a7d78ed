"""Contact sheet of one validation window: truth, rollout (prior mean), carried weight (teacher forcing)."""
import os, sys
os.environ.setdefault("MUJOCO_GL", "egl")
import numpy as np, torch
from PIL import Image
from collect.dataset import EpisodeDataset
from vpgo.checkpoint import model_from_checkpoint

ckpt, data, out, index = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
model = model_from_checkpoint(ckpt).eval()
ds = EpisodeDataset([data], "val", 2, 43, model.cfg.image_size, object_flow=True, starts="action")
b = {k: v[None] for k, v in ds[index].items()}
torch.manual_seed(0)
with torch.no_grad():
    pred = model.predict(b["images"][:, :2], b["actions"], temperature=0)[0, 0]  # (41, 3, H, W)
    tf = model(b["images"], b["actions"], b["states"], b["labels"], context=2)
rows = [b["images"][0, 2::4], pred[::4]]
if "carried" in tf:
    rows.append(tf["carried"][0, 1::4, None].expand(-1, 3, -1, -1))
    rows.append(tf["frames"][0, 1::4])
sheet = torch.cat([torch.cat(list(r), -1) for r in rows], -2)
Image.fromarray((sheet.permute(1, 2, 0).clamp(0, 1).numpy() * 255).astype(np.uint8)).resize((sheet.shape[-1] * 2, sheet.shape[-2] * 2), Image.NEAREST).save(out)
print(out, "translation per step (px):", tf.get("translation", torch.zeros(1, 1, 2))[0, ::4].numpy().round(1).tolist())

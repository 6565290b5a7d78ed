"""A contact sheet of one validation window, every 4th frame. Rows: truth, the rollout from the
prior's mean, the moved frame's weight under teacher forcing, the teacher-forced prediction.

    python docs/results/carry_transport_probe/carry_sheet.py CHECKPOINT DATA OUT.png INDEX
"""

import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402
from PIL import Image  # noqa: E402

from collect.dataset import EpisodeDataset  # noqa: E402
from vpgo.checkpoint import model_from_checkpoint  # noqa: E402


def main(checkpoint: str, data: str, out: str, index: int) -> None:
    model = model_from_checkpoint(checkpoint).eval()
    windows = EpisodeDataset([data], "val", 2, 43, model.cfg.image_size, starts="action")
    item = {k: v[None] for k, v in windows[index].items()}
    torch.manual_seed(0)
    with torch.no_grad():
        rollout = model.predict(item["images"][:, :2], item["actions"], temperature=0)[0, 0]
        forced = model(item["images"], item["actions"], item["states"], item["labels"], context=2)
    rows = [item["images"][0, 2::4], rollout[::4]]
    if "carried" in forced:
        rows += [forced["carried"][0, 1::4, None].expand(-1, 3, -1, -1), forced["frames"][0, 1::4]]
    sheet = torch.cat([torch.cat(list(row), -1) for row in rows], -2).permute(1, 2, 0)
    image = Image.fromarray((sheet.clamp(0, 1).numpy() * 255).astype(np.uint8))
    image.resize((image.width * 2, image.height * 2), Image.NEAREST).save(out)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4]))

"""Which of the transport's blend sources costs the frame: rollouts from the prior's mean on 16
validation windows of whole actions with the blend as trained, without the anchor as it is,
without the moved anchor, and with neither (the generated image alone), PSNR inside the moved
objects' masks and over the whole frame.

    python docs/results/anchored_transport_probe/sources_ablation.py CHECKPOINT DATA [WINDOWS]
"""

import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")

import torch  # noqa: E402

from collect.dataset import EpisodeDataset  # noqa: E402
from vpgo.checkpoint import model_from_checkpoint  # noqa: E402
from vpgo.metrics.frame import masked_psnr, psnr  # noqa: E402
from oracle_displacement import predict  # noqa: E402  (this folder)

# Logits switched off per variant: 1 the anchor as it is, 2 the moved anchor.
VARIANTS = {"full": (), "no still anchor": (1,), "no moved anchor": (2,), "generated only": (1, 2)}


def main(checkpoint: str, data: str, count: int = 16) -> None:
    model = model_from_checkpoint(checkpoint).eval()
    windows = EpisodeDataset([data], "val", 2, 43, model.cfg.image_size, object_flow=True, starts="action")
    bias = model.decoder.transport.sources[-1].bias
    base = bias.detach().clone()
    scores = {}
    with torch.no_grad():
        for index in range(min(count, len(windows))):
            item = windows[index]
            truth, mask = item["images"][2:], item["object_mask"][2:]
            displaced = (item["object_displacement"][1:].nan_to_num().norm(dim=1) > 1.0).flatten(1).any(1)
            for name, off in VARIANTS.items():
                bias.copy_(base)
                bias[list(off)] -= 1e4
                torch.manual_seed(0)
                frames = predict(model, item)
                obj = masked_psnr(frames, truth, mask)
                scores.setdefault(f"{name}: object, displaced frames", []).append(obj[displaced & obj.isfinite()])
                scores.setdefault(f"{name}: object, last frame", []).append(obj[-1:][obj[-1:].isfinite()])
                scores.setdefault(f"{name}: whole frame", []).append(psnr(frames, truth))
    for name, values in scores.items():
        print(f"{name}: {torch.cat(values).mean():.2f} dB")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], *map(int, sys.argv[3:4]))

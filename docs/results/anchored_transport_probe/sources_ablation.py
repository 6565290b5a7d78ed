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
from oracle_displacement import add_scores, predict, print_scores  # noqa: E402  (this folder)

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
            for name, off in VARIANTS.items():
                bias.copy_(base)
                bias[list(off)] -= 1e4
                torch.manual_seed(0)
                add_scores(scores, name, predict(model, item), item)
    print_scores(scores)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], *map(int, sys.argv[3:4]))

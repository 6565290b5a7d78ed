"""Where the object-mask error of the last predicted frame lies: where the moved objects were at
the last context frame and are no more (vacated), or where they are now (arrived). For the
windows evaluate-vpgo draws (seed 0, 2 context frames, 43 predicted), PSNR (dB) inside the
whole mask and inside each part, for copy-last-frame and the model (prior samples, averaged),
and with the true pixels put into one part: what a perfect eraser or a perfect drawer would score.

    python docs/results/final_goal_regions/final_goal_regions.py CHECKPOINT DATA SEQUENCES SAMPLES
"""

import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402

from collect.dataset import EpisodeDataset  # noqa: E402
from vpgo.checkpoint import model_from_checkpoint  # noqa: E402
from vpgo.evaluate import select_sequences  # noqa: E402
from vpgo.metrics.frame import masked_psnr  # noqa: E402

CONTEXT, HORIZON = 2, 43


def main(checkpoint: str, data: str, sequences: int, samples: int) -> None:
    model = model_from_checkpoint(checkpoint).eval()
    dataset = EpisodeDataset([data], "test", CONTEXT, HORIZON, model.cfg.image_size, object_masks=True)
    rows = []
    torch.manual_seed(0)
    for index in select_sequences(len(dataset), sequences, 0):
        item = dataset[int(index)]
        whole, arrived = item["object_mask"][-1], item["arrived_mask"][-1]
        parts = {"whole mask": whole, "vacated": whole & ~arrived, "arrived": arrived}
        if not parts["whole mask"].any():
            continue
        images = item["images"][None]
        predicted = model.predict(images[:, :CONTEXT], item["actions"][None], samples,
                                  item["states"][None, :CONTEXT], item["labels"][None])[0, :, -1]
        true = images[0, -1]

        def score(frames: torch.Tensor, region: torch.Tensor) -> float:
            if not region.any():
                return float("nan")
            return masked_psnr(frames, true.expand_as(frames), region.expand(len(frames), *region.shape)).mean().item()

        row = {"vacated pixels": int(parts["vacated"].sum()), "arrived pixels": int(parts["arrived"].sum())}
        for name, frames in (("copy", images[0, CONTEXT - 1][None]), ("model", predicted)):
            for part, region in parts.items():
                row[f"{name}, {part}"] = score(frames, region)
            for part in ("vacated", "arrived"):
                row[f"{name}, whole mask, {part} made true"] = score(torch.where(parts[part], true, frames),
                                                                    parts["whole mask"])
        rows.append(row)
    print(f"{len(rows)} windows with a moved object, {samples} samples")
    for key in rows[0]:
        print(f"{key:40s} {np.nanmean([r[key] for r in rows]):7.2f}")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]))

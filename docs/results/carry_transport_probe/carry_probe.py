"""What the transport does on validation windows of whole actions (teacher forcing, 16 windows):
its translation against the simulator's object flow at the pixels of objects moving a pixel or
more in the step, and the moved frame's weight there and elsewhere; then train-vpgo's
validation (rollouts from the prior, 64 windows, 4 samples).

    python docs/results/carry_transport_probe/carry_probe.py CHECKPOINT DATA
"""

import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")

import torch  # noqa: E402
from torch.utils.data import DataLoader  # noqa: E402

from collect.dataset import EpisodeDataset  # noqa: E402
from vpgo.checkpoint import model_from_checkpoint  # noqa: E402
from vpgo.train import validate  # noqa: E402


def main(checkpoint: str, data: str) -> None:
    model = model_from_checkpoint(checkpoint).eval()
    windows = EpisodeDataset([data], "val", 2, 43, model.cfg.image_size, object_flow=True, starts="action")
    sums: dict[str, list[float]] = {}

    def add(name: str, values: torch.Tensor) -> None:
        total = sums.setdefault(name, [0.0, 0])
        total[0], total[1] = total[0] + float(values.sum()), total[1] + values.numel()

    torch.manual_seed(0)
    with torch.no_grad():
        for index in range(min(16, len(windows))):
            item = {k: v[None] for k, v in windows[index].items()}
            out = model(item["images"], item["actions"], item["states"], item["labels"], context=2)
            true = item["object_flow"][0].nan_to_num()  # (T - 1, 2, H, W), pixels
            carried = true.norm(dim=1) > 1.0
            add("share of pixels carried", carried.float())
            add("no translation's error on carried pixels (px)", true.abs().sum(1)[carried])
            if "translation" in out:
                translation = out["translation"][0][..., None, None]
                add("translation's error on carried pixels (px)", (translation - true).abs().sum(1)[carried])
                add("moved frame's weight on carried pixels", out["carried"][0][carried])
                add("moved frame's weight elsewhere", out["carried"][0][~carried])
    for name, (total, count) in sums.items():
        print(f"{name}: {total / max(count, 1):.3f}")
    val = EpisodeDataset([data], "val", 2, 43, model.cfg.image_size, object_masks=True, starts="action")
    scores = validate(model, DataLoader(val, batch_size=8), 2, torch.device("cpu"), 64, 4)
    print({k: round(v, 2) for k, v in scores.items()})


if __name__ == "__main__":
    main(*sys.argv[1:3])

"""The anchored transport's displacement under teacher forcing, on 12 validation windows of whole
actions: its L1 error (pixels) against the simulator's (each object's centre back to the anchor) at
the pixels of objects displaced a pixel or more, beside no displacement's, over all frames and at
frames 5, 15, 25 and 35; the moved anchor's weight there and elsewhere; and a gripper path's
held gate in frames with displaced pixels and in others.

    python docs/results/anchored_transport_probe/displacement_probe.py CHECKPOINT DATA
"""

import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")

import torch  # noqa: E402

from collect.dataset import EpisodeDataset  # noqa: E402
from vpgo.checkpoint import model_from_checkpoint  # noqa: E402


def main(checkpoint: str, data: str) -> None:
    model = model_from_checkpoint(checkpoint).eval()
    windows = EpisodeDataset([data], "val", 2, 43, model.cfg.image_size, object_flow=True, starts="action")
    sums: dict[str, list[float]] = {}

    def add(name: str, values: torch.Tensor) -> None:
        total = sums.setdefault(name, [0.0, 0])
        total[0], total[1] = total[0] + float(values.sum()), total[1] + values.numel()

    torch.manual_seed(0)
    with torch.no_grad():
        for index in range(min(12, len(windows))):
            item = {k: v[None] for k, v in windows[index].items()}
            out = model(item["images"], item["actions"], item["states"], item["labels"], context=2)
            true = item["object_displacement"][0].nan_to_num()  # (T - 1, 2, H, W), pixels
            displaced = true.norm(dim=1) > 1.0
            error = (out["displacement"][0][..., None, None] - true).abs().sum(1)
            add("no displacement's error (px)", true.abs().sum(1)[displaced])
            add("displacement's error (px)", error[displaced])
            for frame in (5, 15, 25, 35):
                add(f"frame {frame}: no displacement's error (px)", true[frame].abs().sum(0)[displaced[frame]])
                add(f"frame {frame}: displacement's error (px)", error[frame][displaced[frame]])
            add("moved anchor's weight on displaced pixels", out["carried"][0][displaced])
            add("moved anchor's weight elsewhere", out["carried"][0][~displaced])
            if "held" in out:  # a gripper path's gate
                moving = displaced.flatten(1).any(1)
                add("held, frames with displaced pixels", out["held"][0][moving])
                add("held, other frames", out["held"][0][~moving])
    for name, (total, count) in sums.items():
        print(f"{name}: {total / max(count, 1):.2f} ({count} pixels)")


if __name__ == "__main__":
    main(*sys.argv[1:3])

"""What a transport head does on validation windows of whole actions (teacher forcing, 16 windows):
its flow against the simulator's object flow at the pixels of objects moving a pixel or more in
the step, its mask there and elsewhere; then train-vpgo's validation (64 windows, 4 samples).

    python docs/results/flow_supervision_probe/flow_probe.py CHECKPOINT DATA
"""

import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")

import torch  # noqa: E402
from torch.utils.data import DataLoader  # noqa: E402

from collect.dataset import EpisodeDataset  # noqa: E402
from vpgo.checkpoint import model_from_checkpoint  # noqa: E402
from vpgo.model import TRANSPORT_MASK_BIAS, TRANSPORT_PIXELS  # noqa: E402
from vpgo.train import validate  # noqa: E402


def main(checkpoint: str, data: str) -> None:
    model = model_from_checkpoint(checkpoint).eval()
    windows = EpisodeDataset([data], "val", 2, 43, model.cfg.image_size, object_flow=True, starts="action")
    heads: list[torch.Tensor] = []
    if model.decoder.transport is not None:
        model.decoder.transport.register_forward_hook(lambda module, inputs, output: heads.append(output))
    sums: dict[str, list[float]] = {}

    def add(name: str, values: torch.Tensor) -> None:
        total = sums.setdefault(name, [0.0, 0])
        total[0], total[1] = total[0] + float(values.sum()), total[1] + values.numel()

    torch.manual_seed(0)
    with torch.no_grad():
        for index in range(min(16, len(windows))):
            item = {k: v[None] for k, v in windows[index].items()}
            heads.clear()
            model(item["images"], item["actions"], item["states"], item["labels"], context=2)
            true = item["object_flow"][0]  # (T - 1, 2, H, W), pixels
            carried = true.nan_to_num().norm(dim=1) > 1.0
            add("share of pixels carried", carried.float())
            add("zero flow's error on carried pixels (px)", true.abs().sum(1)[carried])
            if heads:
                head = torch.cat(heads)
                flow, mask = TRANSPORT_PIXELS * torch.tanh(head[:, :2]), torch.sigmoid(head[:, 2] + TRANSPORT_MASK_BIAS)
                add("flow's error on carried pixels (px)", (flow - true.nan_to_num()).abs().sum(1)[carried])
                add("mask on carried pixels", mask[carried])
                add("mask elsewhere", mask[~carried])
                add("flow length elsewhere (px)", flow.norm(dim=1)[~carried])
    for name, (total, count) in sums.items():
        print(f"{name}: {total / max(count, 1):.3f}")
    val = EpisodeDataset([data], "val", 2, 43, model.cfg.image_size, object_masks=True, starts="action")
    scores = validate(model, DataLoader(val, batch_size=8), 2, torch.device("cpu"), 64, 4)
    print({k: round(v, 2) for k, v in scores.items()})


if __name__ == "__main__":
    main(*sys.argv[1:3])

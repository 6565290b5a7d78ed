"""bf16 autocast against fp32 for VP-GO training on this machine, both in one run.

For each window length (12 frames: the paper's; 42: a whole grasp-and-move): seconds
per full training step (forward, backward, Adam) in fp32 and under bf16 autocast, their
ratio, and how far bf16 is from fp32 on the same weights and batch: the relative
difference of the loss and of the gradient norm, and the PSNR between the two
precisions' predicted frames (higher is closer; fp32 against itself would be 100 dB).

Run: .venv/bin/python benchmarks/bf16_vs_fp32.py [--config small] [--batch 16] [--json PATH]
"""

from __future__ import annotations

import argparse
import copy
import json
import time
from pathlib import Path

import torch

from benchmarks.machine import invocation, machine_record
from vpgo.metrics import psnr
from vpgo.model import CONFIGS, VPGO


def training_step(model: VPGO, optimizer: torch.optim.Optimizer, images, actions, dtype) -> tuple[float, float]:
    with torch.autocast("cpu", dtype=dtype, enabled=dtype is not None):
        out = model(images, actions)
        loss = (out["frames"].float() - images[:, 1:]).abs().mean() + out["kl"].float().mean() / images[0, 0].numel()
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    grad = torch.nn.utils.clip_grad_norm_(model.parameters(), 1e9)
    optimizer.step()
    return loss.item(), grad.item()


def measure(config: str, batch: int, frames: int, repeats: int) -> dict:
    torch.manual_seed(0)
    base = VPGO(CONFIGS[config])
    images = torch.rand(batch, frames, 3, *base.cfg.image_size)
    actions = torch.randn(batch, frames - 1, 5) * 0.01
    row = {"config": config, "batch": batch, "frames": frames}
    first = {}
    for name, dtype in (("fp32", None), ("bf16", torch.bfloat16)):
        model = copy.deepcopy(base)
        optimizer = torch.optim.Adam(model.parameters(), lr=1e-4)
        torch.manual_seed(1)
        first[name] = training_step(model, optimizer, images, actions, dtype)  # same weights, batch and z noise
        with torch.no_grad(), torch.autocast("cpu", dtype=dtype, enabled=dtype is not None):
            torch.manual_seed(2)
            first[name + "_frames"] = model.predict(images[:, :2], actions, 1).float()
        start = time.perf_counter()
        for _ in range(repeats):
            training_step(model, optimizer, images, actions, dtype)
        row[f"{name}_seconds_per_step"] = (time.perf_counter() - start) / repeats
    row["bf16_speedup"] = row["fp32_seconds_per_step"] / row["bf16_seconds_per_step"]
    row["loss_relative_difference"] = abs(first["bf16"][0] - first["fp32"][0]) / first["fp32"][0]
    row["grad_norm_relative_difference"] = abs(first["bf16"][1] - first["fp32"][1]) / first["fp32"][1]
    row["prediction_psnr_bf16_vs_fp32_db"] = float(psnr(first["bf16_frames"], first["fp32_frames"]).mean())
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="small", choices=sorted(CONFIGS))
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--frames", type=int, nargs="+", default=[12, 42])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    rows = [measure(args.config, args.batch, f, args.repeats) for f in args.frames]
    for r in rows:
        print(f"{r['config']} B={r['batch']} {r['frames']} frames: fp32 {r['fp32_seconds_per_step']:.2f} s/step, "
              f"bf16 {r['bf16_seconds_per_step']:.2f} s/step, bf16 {r['bf16_speedup']:.2f}x faster; loss differs "
              f"{r['loss_relative_difference']:.1e}, grad norm {r['grad_norm_relative_difference']:.1e} (relative), "
              f"predictions {r['prediction_psnr_bf16_vs_fp32_db']:.1f} dB apart")
    result = {"rows": rows, "machine": machine_record(), "threads": torch.get_num_threads(),
              "command": invocation()}
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()

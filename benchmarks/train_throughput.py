"""VP-GO training throughput on this machine, next to a plain conv net of the same FLOPs.

For each config: samples/s of a full training step (forward, backward, Adam) on
12-frame windows, achieved GFLOP/s (FLOPs counted by torch's FlopCounterMode),
peak resident memory of the process, and the same for a plain stack of 3x3
convolutions sized to the same FLOPs per sample, measured in the same run. The
ratio of achieved FLOP rates says how much speed the recurrent, multi-scale
model leaves on the table against the simplest possible net. ``paper`` is
timed at batch 2 (forward + backward).

Run: .venv/bin/python benchmarks/train_throughput.py [--configs tiny small paper]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import resource
import time

import torch
from torch import nn
from torch.utils.flop_counter import FlopCounterMode

from benchmarks.machine import invocation, machine
from vpgo.model import CONFIGS, VPGO


def step_flops(fn) -> int:
    with FlopCounterMode(display=False) as counter:
        fn()
    return counter.get_total_flops()


def timed(fn, repeats: int) -> float:
    fn()  # warm-up
    start = time.perf_counter()
    for _ in range(repeats):
        fn()
    return (time.perf_counter() - start) / repeats


def vpgo_step(name: str, batch: int):
    cfg = CONFIGS[name]
    model = VPGO(cfg)
    optimizer = torch.optim.Adam(model.parameters(), 1e-4)
    images = torch.rand(batch, 12, 3, *cfg.image_size)
    actions = torch.randn(batch, 11, 5)

    def step():
        out = model(images, actions)
        loss = (out["frames"] - images[:, 1:]).abs().mean() + out["kl"].mean() * 1e-4
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    return step


def plain_conv_step(flops_per_sample: float, batch: int, frames: int = 11, layers: int = 8):
    """Eight 3x3 convs at 24x32 over ``frames`` images, channels chosen to match the FLOPs."""
    h, w = 24, 32
    # forward + backward ~ 3x forward; forward = 2 * 9 * C^2 * H * W per layer and frame
    channels = max(8, int((flops_per_sample / (3 * 2 * 9 * h * w * layers * frames)) ** 0.5))
    net = nn.Sequential(*[nn.Sequential(nn.Conv2d(channels, channels, 3, padding=1), nn.ReLU())
                          for _ in range(layers)])
    optimizer = torch.optim.Adam(net.parameters(), 1e-4)
    x = torch.randn(batch * frames, channels, h, w)

    def step():
        loss = net(x).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    return step


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--configs", nargs="+", default=["tiny", "small", "paper"])
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--json", type=Path, default=None, help="also write the numbers here")
    args = parser.parse_args()
    rows = []
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    print(f"{'config':8} {'batch':>5} {'s/step':>8} {'samples/s':>10} {'GFLOP/s':>8} | "
          f"{'plain conv GFLOP/s':>18} {'ratio':>6} | peak RSS so far, GiB")
    for name in args.configs:
        batch = 2 if name == "paper" else args.batch
        step = vpgo_step(name, batch)
        flops = step_flops(step)
        seconds = timed(step, 2 if name == "paper" else args.repeats)
        base = plain_conv_step(flops / batch, batch)
        base_flops = step_flops(base)
        base_seconds = timed(base, 2 if name == "paper" else args.repeats)
        rate, base_rate = flops / seconds / 1e9, base_flops / base_seconds / 1e9
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
        print(f"{name:8} {batch:5d} {seconds:8.3f} {batch / seconds:10.1f} {rate:8.1f} | "
              f"{base_rate:18.1f} {rate / base_rate:6.2f} | {peak:.2f}")
        rows.append({"config": name, "batch": batch, "seconds_per_step": seconds, "samples_per_s": batch / seconds,
                     "gflops_per_s": rate, "plain_conv_gflops_per_s": base_rate, "ratio": rate / base_rate,
                     "peak_rss_gib": peak})
    if args.json:
        args.json.write_text(json.dumps({"rows": rows, "machine": machine(), "command": invocation(),
                                         "threads": torch.get_num_threads()}, indent=1))


if __name__ == "__main__":
    main()

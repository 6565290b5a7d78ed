"""Can a model draw the carried object where it arrives, even when shown the true frames?

    python -m benchmarks.carry_capacity --data DATA [--checkpoint CKPT] [--windows 48] [--json PATH]

On whole-action windows of the test split (2 context frames, then the checkpoint's training
horizon), at the last predicted frame: PSNR where the moved object arrived (``arrived_psnr``)
and where it left (``left_psnr``), for the model fed the true previous frames with the
posterior latent (teacher forcing, ``own_frames=0``: what it could draw with everything
known), the model's own rollout from the prior's mean (what planning sees), and copy-last-
frame. A mechanism that cannot draw the arrived part when teacher-forced will not draw it
in rollouts. For a carry model also ``pasted_along_path``: no model, the last context frame
with its own pixels pasted along the carry path (:mod:`vpgo.carry`) in a window of
``--paste-radius``, as if held; what the path's geometry alone allows; and ``rollout_pasted``,
the same paste over the rollout's frame instead (the model where nothing is carried).
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader, Subset

from benchmarks.machine import invocation, machine_record
from collect.dataset import EpisodeDataset
from collect.files import recorded_path
from vpgo.carry import carry_path, shift, window
from vpgo.checkpoint import load_checkpoint, model_from_checkpoint, resolve_checkpoint
from vpgo.evaluate import select_sequences
from vpgo.metrics import masked_psnr
from vpgo.model import CONTEXT_FRAMES


def pasted_along_path(model, images: torch.Tensor, actions: torch.Tensor, states: torch.Tensor, context: int,
                      radius: float, centring: torch.Tensor | None = None,
                      base: torch.Tensor | None = None) -> torch.Tensor:
    """``base`` (B, 3, H, W; default the last context frame) with the last context frame's pixels
    moved along the carry path to the last predicted frame blended in by a Gaussian window of
    ``radius`` pixels at the carry point."""
    cfg = model.cfg
    path = carry_path(states[:, context - 1, :3], actions[:, context - 1:], cfg.camera, cfg.carry_lag, cfg.carry_sag,
                      centring)
    last = images[:, context - 1]
    base = last if base is None else base
    near = window(path["position"][:, -1], last.shape[-2:], radius) * path["carrying"][:, -1, None, None, None]
    return base + near * (shift(last, path["displacement"][:, -1]) - base)


@torch.no_grad()
def last_frame_scores(model, loader: DataLoader, context: int, paste_radius: float) -> dict[str, dict[str, float]]:
    """{variant: {region: mean PSNR}} at the last frame, over windows where the region is seen."""
    values: dict[str, dict[str, list]] = defaultdict(lambda: {"arrived": [], "left": []})
    for batch in loader:
        images, actions, states, centring = batch["images"], batch["actions"], batch["states"], batch["centring"]
        torch.manual_seed(0)
        forced = model(images, actions, states, context=context, centring=centring)["frames"][:, -1]
        rollout = model.predict(images[:, :context], actions, 1, states[:, :context], temperature=0.0,
                                centring=centring)[:, 0, -1]
        truth = images[:, -1]
        arrived = batch["arrived_mask"][:, -1]
        regions = {"arrived": arrived, "left": batch["object_mask"][:, -1] & ~arrived}
        frames = {"teacher_forced": forced, "rollout": rollout, "copy_last_frame": images[:, context - 1]}
        if model.cfg.camera:
            frames["pasted_along_path"] = pasted_along_path(model, images, actions, states, context, paste_radius, centring)
            frames["rollout_pasted"] = pasted_along_path(model, images, actions, states, context, paste_radius, centring,
                                                         rollout)
        for variant, frame in frames.items():
            for region, mask in regions.items():
                values[variant][region] += masked_psnr(frame, truth, mask).tolist()
    return {v: {r: float(np.nanmean(x)) for r, x in regions.items()} for v, regions in values.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", nargs="+", required=True)
    parser.add_argument("--checkpoint", default=None, help="default: the shipped model")
    parser.add_argument("--split", default="test", choices=("train", "val", "test"))
    parser.add_argument("--windows", type=int, default=48, help="whole-action windows, drawn with seed 0")
    parser.add_argument("--paste-radius", type=float, default=4.0, help="pixels: pasted_along_path's window")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    path = resolve_checkpoint(args.checkpoint)
    train_config = load_checkpoint(path).get("train_config", {})
    context, horizon = train_config.get("context", CONTEXT_FRAMES), train_config.get("horizon", 43)
    model = model_from_checkpoint(path).eval()
    dataset = EpisodeDataset(args.data, args.split, context, horizon, model.cfg.image_size, object_masks=True,
                             starts="action")
    chosen = select_sequences(len(dataset), args.windows, 0)
    scores = last_frame_scores(model, DataLoader(Subset(dataset, chosen.tolist()), batch_size=8), context,
                               args.paste_radius)
    result = {"checkpoint": recorded_path(path), "windows": len(chosen), "split": args.split, "context": context,
              "horizon": horizon, "paste_radius": args.paste_radius, "last_frame_psnr": scores,
              "machine": machine_record(), "command": invocation()}
    print(f"{recorded_path(path)}, {len(chosen)} {args.split} windows, last of {horizon} frames (dB):")
    for variant, regions in scores.items():
        print(f"  {variant:17s} arrived {regions['arrived']:5.2f}  left {regions['left']:5.2f}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()

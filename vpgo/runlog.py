"""A training run's log: ``metrics.jsonl`` (one JSON line per logged step) and TensorBoard
event files, both in the run directory, both cut back to a checkpoint's step on resume."""

from __future__ import annotations

import json
from pathlib import Path

import torch
from torch.utils.tensorboard import SummaryWriter

from collect.files import atomic_write


class RunLog:
    def __init__(self, out: Path, step: int):
        """Open the logs of the run in ``out`` for appending after ``step``: a fresh run (step 0)
        starts empty, a resumed one drops what was logged after its checkpoint, so no step
        appears twice."""
        path = out / "metrics.jsonl"
        kept = []
        for line in path.read_text().splitlines() if path.exists() else []:
            try:
                if json.loads(line)["step"] <= step:
                    kept.append(line)
            except json.JSONDecodeError:  # the last line of a run killed while writing it
                break
        with atomic_write(path) as tmp:
            tmp.write_text("".join(line + "\n" for line in kept))
        self.lines = open(path, "a")
        self.board = SummaryWriter(str(out), purge_step=step + 1)

    def scalars(self, metrics: dict) -> None:
        """``metrics`` with its ``step``: validation ones (``val_*``) and training ones apart."""
        self.lines.write(json.dumps(metrics) + "\n")
        self.lines.flush()
        for key, value in metrics.items():
            if key != "step":
                self.board.add_scalar(f"{'validation' if key.startswith('val_') else 'train'}/{key}", value,
                                      metrics["step"])
        self.board.flush()

    def image(self, name: str, picture: torch.Tensor, step: int) -> None:
        """``picture`` (3, H, W) in [0, 1]."""
        self.board.add_image(name, picture, step)

    def close(self) -> None:
        self.lines.close()
        self.board.close()

"""Shared by the experiment scripts: scales, data, train-then-evaluate, and the paper's tables.

Every run is the commands a user types (collect-episodes, train-vpgo, evaluate-vpgo);
finished runs are reused, so an interrupted experiment continues where it stopped, and
experiments sharing one OUT share their common runs (all four use the BASELINE model).
A run whose OUT/<run>/evaluation/metrics.json exists is not trained again: copying a
committed evaluation there (docs/results/experiments/runs/) rebuilds a table without
its models. Each writes OUT/<script name>.md.
"""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

from benchmarks.machine import invocation, machine
from scripts.scales import SCALES
from vpgo.report import cell

BIN = Path(sys.executable).parent
# The default model (actions only, the config's own encoder, grasp data, the scale's steps):
# A2's vgg19_conv4_4 row, A3's actions row, A4's model and A5's from-scratch row.
BASELINE = "scratch"


def parser(description: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--scale", choices=sorted(SCALES), default="cpu")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--grasp-data", default=None, help="grasp episodes (default: collected into OUT/data)")
    p.add_argument("--random-data", default=None, help="random-exploration or RoboNet episodes, for A5")
    return p


def run(command: list[str]) -> None:
    print(f"$ {shlex.join(command)}", flush=True)
    subprocess.run(command, check=True)


def data(args, policy: str) -> str:
    given = args.grasp_data if policy == "grasp" else args.random_data
    if given:
        return given
    folder = args.out / "data" / policy
    if not (folder / "summary.json").is_file():
        scale = SCALES[args.scale]
        n = scale.grasp_episodes if policy == "grasp" else scale.random_episodes
        run([str(BIN / "collect-episodes"), "--n", str(n), "--policy", policy,
             "--out", str(folder), "--seed", "0", "--quiet"])
    return str(folder)


def train(args, name: str, data_dir: str | Callable[[], str], extra: list[str] = (),
          steps: int | None = None) -> Path:
    """A model trained at the scale (``extra`` flags come last, so they override); reused when done
    (a callable ``data_dir`` is called, collecting the data, only when the model is not there yet)."""
    scale, run_dir = SCALES[args.scale], args.out / name
    final = run_dir / "final.pt"
    if not final.is_file():
        data_dir = data_dir() if callable(data_dir) else data_dir
        resume = ["--resume"] if (run_dir / "checkpoint.pt").is_file() else []
        run([str(BIN / "train-vpgo"), "--data", data_dir, "--out", str(run_dir), "--config", scale.config,
             "--steps", str(steps or scale.pretrain_steps), "--batch-size", str(scale.batch_size), "--seed", "0",
             "--cache", *extra, *resume])
    return final


def evaluate(args, name: str, checkpoint: Path | Callable[[], Path], data_dir: str, extra: list[str] = ()) -> dict:
    """The scale's evaluation of ``checkpoint`` (a callable is called, training it, only when the
    evaluation is not there yet); ``extra`` flags come last, so they override."""
    scale, report = SCALES[args.scale], args.out / name / "evaluation"
    if not (report / "metrics.json").is_file():
        split = "all" if scale.grasp_episodes < 100 else "test"
        checkpoint = checkpoint() if callable(checkpoint) else checkpoint
        run([str(BIN / "evaluate-vpgo"), "--checkpoint", str(checkpoint), "--data", data_dir, "--split", split,
             *scale.evaluation(), "--seed", "0", "--out", str(report), *extra])
    return json.loads((report / "metrics.json").read_text())


def table(rows: dict[str, dict]) -> str:
    """The paper's A1-A3 layout: one row per variant, best / average of N per metric (and object
    PSNR, inside the moving objects' masks), FVD."""
    lines = ["| variant | PSNR best | PSNR average | SSIM best | SSIM average | object PSNR best | object PSNR average "
             "| LPIPS best | LPIPS average | FVD |", "|---" * 10 + "|"]
    for name, metrics in rows.items():
        model = metrics["results"]["model"]
        cells = []
        for metric in ("psnr", "ssim", "object_psnr", "lpips"):
            entry = model.get(metric)
            cells += [cell(entry and entry["best"], metric), cell(entry and entry["average"], metric)]
        cells.append(cell(model.get("fvd"), "fvd"))
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def write(args, title: str, body: str) -> None:
    text = f"# {title}\n\nMade by `{invocation()}` (scale {args.scale}) on {machine()}.\n\n{body}\n"
    (args.out / f"{Path(sys.argv[0]).stem}.md").write_text(text)
    print(text)

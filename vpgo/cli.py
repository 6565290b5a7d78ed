"""Command line: ``train-vpgo`` (a thin wrapper around :func:`vpgo.train.train`)."""

from __future__ import annotations

import argparse
import sys

from vpgo.model import CONFIGS, ENCODERS


def train_main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="train-vpgo", description="Train VP-GO (also under torchrun).")
    parser.add_argument("--data", nargs="+", required=True, help="episode directories or files (ours, RoboNet)")
    parser.add_argument("--out", required=True, help="run directory: checkpoints, metrics.jsonl, config.json")
    parser.add_argument("--config", choices=sorted(CONFIGS), default="small")
    parser.add_argument("--encoder", choices=sorted(ENCODERS), default=None, help="override the config's encoder")
    parser.add_argument("--steps", type=int, default=10_000)
    parser.add_argument("--batch-size", type=int, default=16, help="per process")
    parser.add_argument("--lr", type=float, default=1e-3)
    parser.add_argument("--beta", type=float, default=1.0, help="KL weight (per-pixel normalised, see docs)")
    parser.add_argument("--context", type=int, default=2)
    parser.add_argument("--horizon", type=int, default=10)
    parser.add_argument("--init", default=None, help="checkpoint to fine-tune from")
    parser.add_argument("--resume", action="store_true", help="continue the run in --out exactly")
    parser.add_argument("--device", choices=("auto", "cpu", "cuda"), default="auto")
    parser.add_argument("--precision", choices=("fp32", "bf16", "fp16"), default="fp32")
    parser.add_argument("--compile", action="store_true")
    parser.add_argument("--workers", type=int, default=0, help="DataLoader worker processes")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--use-state", action="store_true", help="robot state as input (ablation A3)")
    parser.add_argument("--use-labels", action="store_true", help="action-element labels as input")
    parser.add_argument("--checkpoint-every", type=int, default=500)
    parser.add_argument("--val-every", type=int, default=500)
    parser.add_argument("--val-windows", type=int, default=64, help="validation windows per evaluation")
    parser.add_argument("--cache", action="store_true", help="keep decoded episodes in memory")
    args = parser.parse_args(argv)
    if args.steps < 1 or args.batch_size < 1 or args.context < 1 or args.horizon < 1:
        parser.error("--steps, --batch-size, --context and --horizon must be at least 1")

    from collect.episode_file import EpisodeFileError
    from vpgo.checkpoint import CheckpointError
    from vpgo.train import TrainConfig, TrainingDiverged, train

    cfg = TrainConfig(data=tuple(args.data), out=args.out, config=args.config, encoder=args.encoder,
                      steps=args.steps, batch_size=args.batch_size, lr=args.lr, beta=args.beta,
                      context=args.context, horizon=args.horizon, init=args.init, resume=args.resume,
                      device=args.device, precision=args.precision, compile=args.compile, workers=args.workers,
                      seed=args.seed, use_state=args.use_state, use_labels=args.use_labels,
                      checkpoint_every=args.checkpoint_every, val_every=args.val_every,
                      val_windows=args.val_windows, cache=args.cache)
    try:
        metrics = train(cfg)
    except (CheckpointError, EpisodeFileError, TrainingDiverged, FileNotFoundError, ValueError) as error:
        sys.exit(f"train-vpgo: {error}")
    if metrics:
        print("last: " + ", ".join(f"{k} {v:.4g}" for k, v in metrics.items() if isinstance(v, float)))

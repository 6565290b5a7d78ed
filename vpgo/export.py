"""``python -m vpgo.export CHECKPOINT OUT [--carry-paste PX]``: strip a training checkpoint to weights and
provenance."""

import argparse
import sys

from vpgo.checkpoint import CheckpointError, export_weights

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("checkpoint")
    parser.add_argument("out")
    parser.add_argument("--carry-paste", type=float, metavar="PX",
                        help="switch on the carry model's pixel paste (VPGOConfig.carry_paste, pixels) in the copy")
    args = parser.parse_args()
    try:
        path = export_weights(args.checkpoint, args.out, args.carry_paste)
    except (CheckpointError, ValueError) as error:
        sys.exit(f"vpgo.export: {error}")
    print(f"{path}: {path.stat().st_size / 1e6:.1f} MB")

"""``python -m vpgo.export CHECKPOINT OUT``: strip a training checkpoint to weights and provenance."""

import argparse
import sys

from vpgo.checkpoint import CheckpointError, export_weights

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("checkpoint")
    parser.add_argument("out")
    args = parser.parse_args()
    try:
        path = export_weights(args.checkpoint, args.out)
    except CheckpointError as error:
        sys.exit(f"vpgo.export: {error}")
    print(f"{path}: {path.stat().st_size / 1e6:.1f} MB")

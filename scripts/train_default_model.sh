#!/bin/bash
# Reproduce the shipped default model (vpgo/weights/vpgo_small_grasp.pt) from scratch,
# and the example goal and sequences shipped beside it. About 35 min on 2 cores:
# collection 6 min, training 2000 steps about 28 min. See docs/model-card.md.
set -euo pipefail
BIN=${BIN:-.venv/bin}
OUT=${OUT:-outputs/default_model}
"$BIN/collect-episodes" --n 500 --out "$OUT/grasp500" --workers 2 --seed 0
"$BIN/train-vpgo" --data "$OUT/grasp500" --config small --steps 2000 --batch-size 16 --lr 1e-3 \
    --checkpoint-every 250 --val-every 500 --val-windows 256 --cache --out "$OUT/train"
"$BIN/python" -m vpgo.export "$OUT/train/final.pt" vpgo/weights/vpgo_small_grasp.pt
"$BIN/make-goal" --seed 1000 --out examples/goal.png
mkdir -p examples/sequences
for name in episode_000043 episode_000048 episode_000068 episode_000071; do  # test split: never trained on
    cp "$OUT/grasp500/$name.hdf5" examples/sequences/
done

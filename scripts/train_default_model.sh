#!/bin/bash
# Reproduce the shipped default model (vpgo/weights/vpgo_small_grasp.pt) from scratch,
# and the example goal and sequences shipped beside it. About 65 min on 2 cores: two
# collections of 6 and 13 min, 2000 steps at horizon 10 (30 min), then 800 steps at
# horizon 20 on grasp + random-exploration data (15 min). See docs/model-card.md.
set -euo pipefail
BIN=${BIN:-.venv/bin}
OUT=${OUT:-outputs/default_model}
"$BIN/collect-episodes" --n 500 --out "$OUT/grasp500" --workers 2 --seed 0
"$BIN/collect-episodes" --n 500 --out "$OUT/random500" --policy random --workers 1 --seed 0
"$BIN/train-vpgo" --data "$OUT/grasp500" --config small --steps 2000 --batch-size 16 --lr 1e-3 \
    --checkpoint-every 250 --val-every 500 --val-windows 256 --cache --out "$OUT/train"
# Planning predicts a whole grasp-and-move (about 30 frames): continue at a longer horizon,
# with random exploration mixed in so that every action's effect has to be predicted.
"$BIN/train-vpgo" --data "$OUT/grasp500" "$OUT/random500" --config small --steps 800 --batch-size 8 \
    --horizon 20 --lr 5e-4 --init "$OUT/train/final.pt" --checkpoint-every 200 --val-every 400 \
    --val-windows 128 --cache --out "$OUT/train_long"
"$BIN/python" -m vpgo.export "$OUT/train_long/final.pt" vpgo/weights/vpgo_small_grasp.pt
"$BIN/make-goal" --seed 1000 --out examples/goal.png
mkdir -p examples/sequences
for name in episode_000043 episode_000048 episode_000068 episode_000071; do  # test split: never trained on
    cp "$OUT/grasp500/$name.hdf5" examples/sequences/
done

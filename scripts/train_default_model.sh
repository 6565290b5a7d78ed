#!/bin/bash
# Reproduce the shipped default model (vpgo/weights/vpgo_small_grasp.pt) from scratch,
# and the example sequences shipped beside it. See docs/model-card.md. On 2 cores: the
# collection about 75 min alone, stage 1 about 10 min, stage 2 about 60 min (4.5 s per step
# at 43 frames with scheduled sampling), stage 3 about 45 min, stage 4 about 50 min, stage 5 about 17 min.
set -euo pipefail
BIN=${BIN:-.venv/bin}
OUT=${OUT:-outputs/default_model}
# The first 1595 episodes of the 5000-episode collection (episode i's seed depends only
# on --seed and i, so this is a prefix of collect-episodes --n 5000 --seed 0); stage 3
# adds the next 51.
"$BIN/collect-episodes" --n 1595 --out "$OUT/grasp" --seed 0
# Stage 1: whole-action windows (2 context frames, 43 predicted; the horizon grows from
# 10 frames over 800 steps), teacher forcing, change-weighted L1, 1 free nat per frame.
# It was stopped by SIGINT at step 426; the learning rate is constant after warm-up and
# the curriculum depends on the step only, so --steps 426 gives the same state.
"$BIN/train-vpgo" --data "$OUT/grasp" --config small --windows action --horizon 43 --curriculum 800 \
    --change-weight 4 --free-bits 1 --precision auto --batch-size 8 --steps 426 \
    --checkpoint-every 50 --val-every 200 --cache --out "$OUT/stage1"
# Stage 2: scheduled sampling (the model's own frame fed back with probability 0.7 after
# the context, ramped over 200 steps), so the arm's motion has to come from the actions.
# Stopped by SIGINT at step 802 (same argument as above).
"$BIN/train-vpgo" --data "$OUT/grasp" --config small --init "$OUT/stage1/final.pt" --windows action \
    --horizon 43 --curriculum 300 --own-frames 0.7 --own-frames-ramp 200 \
    --change-weight 4 --free-bits 1 --precision auto --batch-size 8 --steps 802 --checkpoint-every 50 \
    --val-every 200 --cache --out "$OUT/stage2"
# Stage 3, on the first 1646 episodes (the collection resumed): the own frame fed back with
# probability 0.9 from the start, and the learning rate warmed up again over 200 steps,
# then cosine-decayed from 1e-3 to 1e-4 at step 600. (The run was started with --steps 1100
# and shortened to 600 at step 236, when the shared machine slowed; up to there the two
# schedules differ by under 1 %.) This stage took validation PSNR from 19.0 to 22.6 dB.
"$BIN/collect-episodes" --n 1646 --out "$OUT/grasp" --seed 0
"$BIN/train-vpgo" --data "$OUT/grasp" --config small --init "$OUT/stage2/final.pt" --windows action \
    --horizon 43 --curriculum 0 --own-frames 0.9 --own-frames-ramp 0 \
    --change-weight 4 --free-bits 1 --precision auto --batch-size 8 --steps 600 --min-lr 1e-4 \
    --checkpoint-every 50 --val-every 250 --cache --out "$OUT/stage3"
# Stage 4, on the first 1555 episodes: the carry path (--carry) added to stage 3's weights;
# the own frame fed back with probability 0.9, ramped from teacher forcing over 300 steps, so
# that the frames the carry path moves first show the object where it is; lr 3e-4 warmed up
# over 200 steps, cosine-decayed to 1e-5. About 50 min on 2 cores in fp32.
mkdir -p "$OUT/grasp1555" && ln -sf ../grasp/episode_00{0000..1554}.hdf5 "$OUT/grasp1555/"
"$BIN/train-vpgo" --data "$OUT/grasp1555" --config small --init "$OUT/stage3/final.pt" \
    --carry --windows action --horizon 43 --curriculum 0 --own-frames 0.9 --own-frames-ramp 300 \
    --change-weight 4 --free-bits 1 --precision auto --batch-size 8 --steps 600 --lr 3e-4 --min-lr 1e-5 \
    --checkpoint-every 50 --val-every 200 --val-windows 32 --cache --out "$OUT/stage4"
# Stage 5, on the first 1843 episodes: a quarter of the steps (evenly spread) on the paper's
# windows (2 context frames, 10 predicted, starting anywhere, so the context can show the object
# already held), the rest on whole actions as before; the own frame fed back with probability
# 0.9, lr 1e-4 warmed up over 50 steps, cosine-decayed to 1e-5. About 17 min on 2 cores in fp32.
"$BIN/collect-episodes" --n 1843 --out "$OUT/grasp" --seed 0
"$BIN/train-vpgo" --data "$OUT/grasp" --config small --init "$OUT/stage4/final.pt" \
    --carry --windows action --horizon 43 --any-windows 0.25 --curriculum 0 --own-frames 0.9 --own-frames-ramp 0 \
    --change-weight 4 --free-bits 1 --precision auto --batch-size 8 --steps 300 --lr 1e-4 --warmup 50 --min-lr 1e-5 \
    --checkpoint-every 50 --val-every 150 --val-windows 32 --cache --out "$OUT/stage5"
# Then, with no training, the pixel paste (a field without weights): within 2.5 px of the carry
# point, whose source is the middle of what the fingers close on, the last context frame's own
# pixels moved along the carry path take the decoder's place while the object is held
# (docs/results/evaluation/carry_paste/).
"$BIN/python" -m vpgo.export "$OUT/stage5/final.pt" vpgo/weights/vpgo_small_grasp.pt --carry-paste 2.5
mkdir -p examples/sequences
for name in episode_000043 episode_000048 episode_000068 episode_000071; do  # test split: never trained on
    cp "$OUT/grasp/$name.hdf5" examples/sequences/
done

#!/bin/bash
# Collect 5000 grasp episodes as a 50-task array job: task K writes episodes i % 50 == K
# into the shared folder. Tasks are independent and resumable (re-submit failed ones);
# when all are done the folder is the same dataset an unsharded run writes, byte for byte.
#SBATCH --job-name=vpgo-collect
#SBATCH --array=0-49
#SBATCH --cpus-per-task=4
#SBATCH --mem=8G
#SBATCH --time=01:00:00
#SBATCH --output=logs/collect_%A_%a.out
set -euo pipefail
collect-episodes --n 5000 --out "${DATA:-$SCRATCH/pandagrasp}" --seed 0 \
    --shard "${SLURM_ARRAY_TASK_ID}/${SLURM_ARRAY_TASK_COUNT}" --workers "${SLURM_CPUS_PER_TASK}" --quiet

#!/bin/bash
# The paper's training run: `paper` config, 400k steps, DDP over every GPU of every node
# (NCCL). Batch 16 per GPU. Re-submitting the same script resumes from checkpoint.pt.
#SBATCH --job-name=vpgo-train
#SBATCH --nodes=2
#SBATCH --ntasks-per-node=1
#SBATCH --gpus-per-node=4
#SBATCH --cpus-per-task=32
#SBATCH --time=48:00:00
#SBATCH --output=logs/train_%j.out
set -euo pipefail
RUN="${RUN:-$SCRATCH/vpgo_paper}"
RESUME=$([ -f "$RUN/checkpoint.pt" ] && echo --resume || true)
HEAD=$(scontrol show hostnames "$SLURM_JOB_NODELIST" | head -n 1)
srun torchrun --nnodes "$SLURM_NNODES" --nproc_per_node gpu --rdzv_backend c10d \
    --rdzv_endpoint "$HEAD:29500" --rdzv_id "$SLURM_JOB_ID" "$(which train-vpgo)" \
    --data "${DATA:-$SCRATCH/pandagrasp}" --out "$RUN" --config paper --steps 400000 --batch-size 16 \
    --precision bf16 --workers 8 --cache $RESUME

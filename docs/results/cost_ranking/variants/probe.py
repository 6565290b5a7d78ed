"""The probe behind this folder: the ranking probe's candidates predicted again with the shipped
model and scored with other goal costs; their executed outcomes are read from the probe's file.

    PYTHONPATH=. python docs/results/cost_ranking/variants/probe.py \
        docs/results/cost_ranking/stage4_model/candidates.jsonl GOALS costs_1000.jsonl [--samples 4]
    PYTHONPATH=. python docs/results/cost_ranking/variants/replay.py costs_1000.jsonl

GOALS is a folder for (or with) the tasks' goals (benchmarks.visual_mpc.goals). The candidates
are drawn as the probe drew them, with target proposals 3 px wide (the default then).
``--samples 4`` scores 4 latent samples at temperature 1 instead of the prior's mean.
"""
import argparse
import json
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from scipy import ndimage

from benchmarks.visual_mpc import goals
from collect.grasp_sampler import heap_points
from collect.hierarchy import elementary_movements
from planner.goals import read_goal_image, start_episode
from planner.mpc import MPCConfig, VisualMPC
from planner.proposals import ProposalConfig, _differing
from planner.run import load_planning_model
from planner.semantic import SemanticPlanner, movement_batch
from sim.env import PandaHeapEnv


def blur(x: torch.Tensor, sigma: float) -> torch.Tensor:
    """(N, 3, H, W) images under a separable Gaussian of ``sigma`` px, edges replicated."""
    if sigma == 0:
        return x
    k = int(3 * sigma) * 2 + 1
    g = torch.exp(-(torch.arange(k) - k // 2) ** 2 / (2 * sigma**2))
    g = g / g.sum()
    x = F.pad(x, (k // 2,) * 4, mode="replicate")
    x = F.conv2d(x, g.view(1, 1, 1, k).expand(3, 1, 1, k), groups=3)
    return F.conv2d(x, g.view(1, 1, k, 1).expand(3, 1, k, 1), groups=3)


def mean_costs(video: torch.Tensor, goal: torch.Tensor, difference: np.ndarray) -> dict[str, torch.Tensor]:
    """Cost variants of predicted videos (N, T, 3, H, W), mostly of their last frame, against the goal (1, 3, H, W)."""
    last = video[:, -1]
    costs = {"l2_meanlast5": ((video[:, -5:] - goal[:, None]) ** 2).flatten(2).mean(2).mean(1)}
    for sigma in (0, 0.5, 1, 2):
        error = blur(last, sigma) - blur(goal, sigma)
        costs[f"l2_blur{sigma}"] = (error**2).flatten(1).mean(1)
        costs[f"l1_blur{sigma}"] = error.abs().flatten(1).mean(1)
    for pool in (2, 4):
        costs[f"l2_pool{pool}"] = ((F.avg_pool2d(last, pool) - F.avg_pool2d(goal, pool)) ** 2).flatten(1).mean(1)
    for dilation in (2, 4):
        mask = torch.from_numpy(ndimage.binary_dilation(difference, iterations=dilation)).float()
        costs[f"l2_diffmask{dilation}"] = (((last - goal) ** 2).mean(1) * mask).flatten(1).sum(1) / mask.sum().clamp(min=1)
    costs["l2_goalblur1"] = ((last - blur(goal, 1)) ** 2).flatten(1).mean(1)
    shifted = [((torch.roll(last, (dy, dx), (2, 3)) - goal) ** 2).mean(1) for dx in (-1, 0, 1) for dy in (-1, 0, 1)]
    costs["l2_shift1"] = torch.stack(shifted).min(0).values.flatten(1).mean(1)
    return costs


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("candidates", type=Path)
    parser.add_argument("goals", type=Path)
    parser.add_argument("out", type=Path)
    parser.add_argument("--samples", type=int, default=1)
    args = parser.parse_args()
    by_seed: dict[int, list[dict]] = {}
    for line in args.candidates.read_text().splitlines():
        row = json.loads(line)
        by_seed.setdefault(row["seed"], []).append(row)
    env = PandaHeapEnv()
    model, _, context = load_planning_model(None, "cpu", env.config.image_size)
    sampled = args.samples > 1
    cfg = MPCConfig(precision="fp32", context=context, samples=args.samples, temperature=1.0 if sampled else 0.0)
    tasks = goals(env, args.goals, sorted(by_seed))
    with open(args.out, "w") as out:
        for seed, rows in sorted(by_seed.items()):
            rows = sorted(rows, key=lambda r: r["candidate"])
            image = read_goal_image(tasks[seed][0], env.config.image_size)
            mpc = VisualMPC(env, model, image, cfg)
            planner = SemanticPlanner(mpc.imagination, mpc.cost, cfg.semantic, goal_image=image,
                                      proposal_cfg=ProposalConfig(target_opening=3))
            rng = np.random.default_rng(seed)
            torch.manual_seed(seed)
            frames, actions = start_episode(env, seed)
            points = heap_points(env, planner.sampler)
            thetas = planner.first_thetas(env, points, planner.read_goal(env, points, frames[-1]), rng)
            movements = [elementary_movements(env, planner.candidate(env, points, t)) for t in thetas]
            predicted = mpc.imagination.rollouts(np.stack(frames), np.stack(actions), movement_batch(movements),
                                                 env.ee_state())
            if sampled:
                per_sample = ((predicted[:, :, -1] - mpc.goal) ** 2).flatten(2).mean(2)
                costs = {f"l2_s{args.samples}_mean": per_sample.mean(1), f"l2_s{args.samples}_min": per_sample.min(1).values,
                         "l2_s1": per_sample[:, 0],
                         f"l2_s{args.samples}_meanimg": ((predicted[:, :, -1].mean(1) - mpc.goal) ** 2).flatten(1).mean(1)}
            else:
                costs = mean_costs(predicted[:, 0], mpc.goal[None], _differing(frames[-1], image, 0.1))
            same = bool(np.allclose(thetas, [r["theta"] for r in rows]))
            for i, row in enumerate(rows):
                out.write(json.dumps({"seed": seed, "candidate": i, "same_theta": same, "theta": thetas[i].tolist(),
                                      **{k: row[k] for k in ("success", "moved_object_error", "max_other_error")},
                                      "orig_l2": row["predicted"]["l2"], "real_l2": row["real"]["l2"],
                                      **{k: float(v[i]) for k, v in costs.items()}}) + "\n")
            print(seed, "same candidates" if same else "OTHER CANDIDATES", flush=True)


if __name__ == "__main__":
    main()

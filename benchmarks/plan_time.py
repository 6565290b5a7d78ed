"""Seconds per semantic plan, bf16 against fp32 predictions in the same run.

    python -m benchmarks.plan_time [--checkpoint CKPT] [--repeats 3] [--json docs/results/plan_time.json]

Plans the first grasp-and-move of the example goal (seed 1000) with the default
semantic planner, ``--repeats`` times per precision, alternating, from the same scene;
prints the median seconds, the ratio, and how far apart the two precisions' best
candidates' predicted costs are. Run it on an otherwise idle machine.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from benchmarks.machine import invocation, machine
from planner.demo import EXAMPLE_GOAL
from planner.goals import read_goal_image, start_episode
from planner.mpc import MPCConfig, VisualMPC
from planner.run import load_planning_model
from planner.semantic import SemanticPlanner
from sim.env import PandaHeapEnv


def plan_seconds(env: PandaHeapEnv, model, goal: np.ndarray, cfg: MPCConfig) -> tuple[float, float, int]:
    """(seconds, predicted cost, rollouts) of one semantic plan from the example scene."""
    mpc = VisualMPC(env, model, goal, cfg)
    planner = SemanticPlanner(mpc.imagination, mpc.cost, cfg.semantic, goal_image=goal)
    frames, actions = start_episode(env, 1000)
    started = time.perf_counter()
    plan = planner.plan(env, frames, actions, np.random.default_rng(0))
    return time.perf_counter() - started, plan.cost, plan.rollouts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", default=None, help="VP-GO checkpoint (default: the shipped model)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    env = PandaHeapEnv()
    model, checkpoint = load_planning_model(args.checkpoint, "cpu", env.config.image_size)
    goal = read_goal_image(EXAMPLE_GOAL, env.config.image_size)
    runs: dict[str, list[tuple[float, float, int]]] = {"bf16": [], "fp32": []}
    for _ in range(args.repeats):
        for precision in runs:
            runs[precision].append(plan_seconds(env, model, goal, replace(MPCConfig(), precision=precision)))
    env.close()
    seconds = {p: float(np.median([r[0] for r in rows])) for p, rows in runs.items()}
    costs = {p: rows[0][1] for p, rows in runs.items()}
    semantic = MPCConfig().semantic
    result = {"seconds_per_plan": seconds, "fp32_over_bf16": seconds["fp32"] / seconds["bf16"],
              "predicted_cost": costs, "rollouts": runs["bf16"][0][2],
              "planner": f"{semantic.iterations} iterations x {semantic.candidates} candidates",
              "checkpoint": str(checkpoint.name), "machine": machine(), "command": invocation()}
    print(f"semantic plan ({result['planner']}, {result['rollouts']} rollouts): bf16 {seconds['bf16']:.1f} s, "
          f"fp32 {seconds['fp32']:.1f} s (fp32 / bf16 = {result['fp32_over_bf16']:.2f}); best predicted cost "
          f"bf16 {costs['bf16']:.5f}, fp32 {costs['fp32']:.5f}; {result['machine']}")
    if args.json:
        args.json.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()

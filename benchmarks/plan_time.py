"""Seconds per semantic plan: the default precision against fp32 and bf16, in the same run.

    python -m benchmarks.plan_time [--checkpoint CKPT] [--baseline CKPT] [--repeats 3]
                                   [--precisions auto,fp32,bf16] [--json docs/results/plan_time.json]

Plans the first grasp-and-move of the example goal (seed 1000) with the default semantic
planner, ``--repeats`` times per variant, alternating, from the same scene; prints the
median seconds, each variant's ratio to the default (``auto``, which resolves to bf16 or
fp32 by the hardware) and how far apart the variants' best predicted costs are. The
variant ``fp32-contiguous`` is fp32 with the weights in PyTorch's default memory format
instead of channels-last (the planner's), to keep that lever measured. ``--baseline`` plans
with a second checkpoint too (``auto``), alternating with the variants in the same process:
the ratio is what the first costs over it (separate runs of one model each differed by up to
40 % on the shared machine). bf16 on a CPU
without native bf16 is emulated: one plan takes minutes there. Run it on an otherwise
idle machine: with another process busy on the same cores a plan took 25x longer.
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from benchmarks.machine import invocation, machine, machine_record
from planner.demo import EXAMPLE_GOAL
from planner.goals import read_goal_image, start_episode
from planner.mpc import MPCConfig, VisualMPC
from planner.run import load_planning_model
from planner.semantic import SemanticPlanner
from sim.env import PandaHeapEnv

VARIANTS = ("auto", "fp32", "bf16", "fp32-contiguous")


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
    parser.add_argument("--precisions", default=",".join(VARIANTS), help=f"comma-separated subset of {VARIANTS}")
    parser.add_argument("--baseline", default=None, help="a second checkpoint, planned in auto between the variants")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    variants = [v for v in args.precisions.split(",") if v]
    if not set(variants) <= set(VARIANTS) or "auto" not in variants:
        parser.error(f"--precisions: a comma-separated subset of {','.join(VARIANTS)} that includes auto")
    env = PandaHeapEnv()
    model, checkpoint, context = load_planning_model(args.checkpoint, "cpu", env.config.image_size)
    contiguous = load_planning_model(args.checkpoint, "cpu", env.config.image_size)[0].to(
        memory_format=torch.contiguous_format)
    goal = read_goal_image(EXAMPLE_GOAL, env.config.image_size)
    default = replace(MPCConfig(), device="cpu", context=context)
    resolved = VisualMPC(env, model, goal, default).imagination.precision
    baseline = args.baseline and load_planning_model(args.baseline, "cpu", env.config.image_size)
    runs: dict[str, list[tuple[float, float, int]]] = {v: [] for v in variants}
    baseline_runs: list[tuple[float, float, int]] = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # bf16's emulation warning: the point of the comparison
        for _ in range(args.repeats):
            for variant in variants:
                cfg = replace(default, precision=variant.removesuffix("-contiguous"))
                runs[variant].append(plan_seconds(env, contiguous if variant.endswith("contiguous") else model,
                                                  goal, cfg))
            if baseline:
                baseline_runs.append(plan_seconds(env, baseline[0], goal, replace(default, context=baseline[2])))
    env.close()
    seconds = {v: float(np.median([r[0] for r in rows])) for v, rows in runs.items()}
    costs = {v: rows[0][1] for v, rows in runs.items()}
    semantic = default.semantic
    result = {"seconds_per_plan": seconds, "auto_resolves_to": {"name": resolved.name, "reason": resolved.reason},
              "auto_over": {v: seconds["auto"] / s for v, s in seconds.items() if v != "auto"},
              "predicted_cost": costs,
              "cost_relative_to_fp32": {v: c / costs["fp32"] - 1 for v, c in costs.items()} if "fp32" in costs else {},
              "rollouts": runs["auto"][0][2], "repeats": args.repeats,
              "planner": f"{semantic.iterations} iterations x {semantic.candidates} candidates",
              "checkpoint": str(checkpoint.name), "machine": machine_record(), "command": invocation()}
    if baseline:
        base_seconds = float(np.median([r[0] for r in baseline_runs]))
        result["baseline"] = {"checkpoint": str(baseline[1].name), "seconds_per_plan": base_seconds,
                              "auto_over_baseline": seconds["auto"] / base_seconds,
                              "predicted_cost": baseline_runs[0][1]}
    print(f"semantic plan ({result['planner']}, {result['rollouts']} rollouts) on {machine()}; auto = "
          f"{resolved.name} ({resolved.reason})")
    for variant in variants:
        ratio = "" if variant == "auto" else f", auto / this = {result['auto_over'][variant]:.2f}"
        print(f"  {variant:16s} {seconds[variant]:6.1f} s{ratio}; best predicted cost {costs[variant]:.5f}")
    if baseline:
        b = result["baseline"]
        print(f"  baseline {b['checkpoint']} (auto) {b['seconds_per_plan']:6.1f} s, auto / baseline = "
              f"{b['auto_over_baseline']:.2f}; best predicted cost {b['predicted_cost']:.5f}")
    if args.json:
        args.json.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()

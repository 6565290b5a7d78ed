"""How well does the goal image say what to move and where? Reading it needs no model.

    python -m benchmarks.proposal_accuracy --out outputs/proposal_accuracy --first-seed 2000 --tasks 40

On make-goal tasks it reads the goal image from the start frame (:func:`planner.proposals.propose`)
and measures the proposals' centre, what the no-model baseline executes and where the
semantic planner's search starts, against simulator truth: the grasp centre's distance from
the moved object's start position and the target centre's from its goal position (m,
horizontal). Each ``--target-openings`` width (``ProposalConfig.target_opening``, px) is
measured on the same tasks, so the table compares them: how many tasks have a centre within
``--radius`` (the success radius) and how many propose no target at all.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from tqdm import tqdm

from benchmarks.machine import invocation, machine as describe_machine
from benchmarks.visual_mpc import goals
from collect.grasp_sampler import SamplerConfig, heap_points
from planner.goals import SUCCESS_RADIUS, read_goal_image, start_episode
from planner.proposals import ProposalConfig, propose
from planner.semantic import SemanticPlanner
from sim.env import PandaHeapEnv


def centre_errors(env: PandaHeapEnv, goal_path: Path, goal: dict, openings: list[int]) -> list[dict]:
    """The proposals' centre against the goal's truth, from the start of ``goal``'s task, per target opening."""
    frames, _ = start_episode(env, goal["seed"])
    points = heap_points(env, SamplerConfig())
    image = read_goal_image(goal_path, env.config.image_size)
    moved = goal["moved_object"]
    rows = []
    for opening in openings:
        proposals = propose(env, points, frames[-1], image, ProposalConfig(target_opening=opening))
        centre = SemanticPlanner.central_theta(env, points, proposals)
        target_error = np.linalg.norm(centre[2:4] - goal["object_positions"][moved][:2])
        rows.append({"seed": goal["seed"], "target_opening": opening, "targets": len(proposals.target_points),
                     "grasps": len(proposals.grasp_points),
                     "grasp_centre_error": float(np.linalg.norm(centre[:2] - goal["start_positions"][moved][:2])),
                     "target_centre_error": float(target_error) if len(proposals.target_points) else None})
    return rows


def table(rows: list[dict], radius: float) -> str:
    lines = [f"| target opening (px) | tasks | grasp centre within {radius * 100:.0f} cm | "
             f"target centre within {radius * 100:.0f} cm | no target | target centre 10 cm or more off |",
             "|---|---|---|---|---|---|"]
    for opening in sorted({r["target_opening"] for r in rows}):
        mine = [r for r in rows if r["target_opening"] == opening]
        errors = [r["target_centre_error"] for r in mine]
        far = [r["seed"] for r, e in zip(mine, errors) if e is not None and e >= 0.1]
        lines.append(f"| {opening} | {len(mine)} | {sum(r['grasp_centre_error'] < radius for r in mine)} | "
                     f"{sum(e is not None and e < radius for e in errors)} | "
                     f"{sum(e is None for e in errors)} | {len(far)}{f' {far}' if far else ''} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="outputs/proposal_accuracy")
    parser.add_argument("--first-seed", type=int, default=2000, help="the first task's seed")
    parser.add_argument("--tasks", type=int, default=40, help="goal tasks, seeds FIRST_SEED ..")
    parser.add_argument("--target-openings", default=f"{ProposalConfig.target_opening},{ProposalConfig.opening}",
                        help="comma-separated ProposalConfig.target_opening widths to compare (px)")
    parser.add_argument("--radius", type=float, default=SUCCESS_RADIUS, help="m")
    args = parser.parse_args()
    out = Path(args.out)
    openings = [int(o) for o in args.target_openings.split(",")]
    env = PandaHeapEnv()
    tasks = goals(env, out, list(range(args.first_seed, args.first_seed + args.tasks)))
    rows = [row for seed in tqdm(tasks, desc="tasks", unit="task")
            for row in centre_errors(env, *tasks[seed], openings)]
    env.close()
    with open(out / "centres.jsonl", "w") as log:
        log.writelines(json.dumps(r) + "\n" for r in rows)
    text = (f"Goal-image proposals on {len(tasks)} tasks (seeds {args.first_seed}-{args.first_seed + args.tasks - 1}), "
            f"{describe_machine()}. Command: `{invocation()}`\n\n{table(rows, args.radius)}")
    print(text)
    (out / "summary.md").write_text(text + "\n")


if __name__ == "__main__":
    main()

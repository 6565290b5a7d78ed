"""Does "the scene looks like the goal image" recognise a reached goal? Calibrates ``done_pixels``.

    python -m benchmarks.goal_reached --out outputs/goal_reached [--tasks 30]

Semantic MPC stops acting when fewer than ``MPCConfig.done_pixels`` pixels differ from the
goal image (:func:`planner.proposals.difference_mask`); acting on after a success risks
undoing it. On make-goal tasks from seeds 2000.. (not the visual-MPC benchmark's 1000..)
it executes the scripted action with its grasp point and target moved 0-3 cm
(:func:`planner.goals.perturbed_action`), which lands near and far, and records how many
pixels of the settled final frame differ from the goal and whether the judge calls it a
success. For each threshold it prints how many successes would stop (wanted) and how many
failures would (a chance to correct lost), and plots differing pixels against the moved
object's error (OUT/goal_reached.png). Runs are read back from OUT/runs.jsonl on resume.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from tqdm import tqdm

from benchmarks.machine import invocation, machine as describe_machine
from benchmarks.visual_mpc import goals
from collect.hierarchy import SemanticAction
from planner.goals import judge, perturbed_action, read_goal_image, run_semantic_action, start_episode
from planner.proposals import difference_mask
from sim.env import PandaHeapEnv

DISTANCES = (0.0, 0.01, 0.02, 0.03)  # m
THRESHOLDS = (10, 20, 30, 40, 60, 80, 120)  # differing pixels


def run(env: PandaHeapEnv, goal_path: Path, goal: dict, distance: float) -> dict:
    action = perturbed_action(SemanticAction.from_json(goal["action"]), goal["seed"], distance)
    start_episode(env, goal["seed"])
    frames = run_semantic_action(env, action)
    image = read_goal_image(goal_path, env.config.image_size)
    verdict = judge(env, goal)
    return {"seed": goal["seed"], "distance": distance, "success": verdict["success"],
            "moved_object_error": verdict["moved_object_error"], "max_other_error": verdict["max_other_error"],
            "differing_pixels": int(difference_mask(frames[-1], image).sum())}


def table(rows: list[dict]) -> str:
    successes = sum(r["success"] for r in rows)
    lines = [f"{len(rows)} runs, {successes} successes.", "",
             "| stop below (differing pixels) | successes that stop | failures that stop |", "|---|---|---|"]
    for threshold in THRESHOLDS:
        stop = [r for r in rows if r["differing_pixels"] < threshold]
        won = sum(r["success"] for r in stop)
        lines.append(f"| {threshold} | {won}/{successes} | {len(stop) - won}/{len(rows) - successes} |")
    return "\n".join(lines)


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for success, colour, label in ((True, "tab:green", "success"), (False, "tab:red", "failure")):
        mine = [r for r in rows if r["success"] == success]
        ax.scatter([100 * r["moved_object_error"] for r in mine], [r["differing_pixels"] for r in mine],
                   c=colour, label=label, s=14)
    ax.set_xlabel("moved object's final error (cm)")
    ax.set_ylabel("pixels differing from the goal image")
    ax.set_yscale("symlog", linthresh=10)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="outputs/goal_reached")
    parser.add_argument("--tasks", type=int, default=30, help="goal tasks, seeds 2000 ..")
    args = parser.parse_args()
    out = Path(args.out)
    env = PandaHeapEnv()
    tasks = goals(env, out, list(range(2000, 2000 + args.tasks)), skip_unusable=True)
    runs_path = out / "runs.jsonl"
    done = {}
    if runs_path.is_file():
        done = {(r["seed"], r["distance"]): r for r in map(json.loads, runs_path.read_text().splitlines())}
    rows = []
    with open(runs_path, "a") as log:
        for seed, distance in tqdm([(s, d) for s in tasks for d in DISTANCES], desc="runs", unit="run"):
            if (seed, distance) not in done:
                done[(seed, distance)] = run(env, *tasks[seed], distance)
                log.write(json.dumps(done[(seed, distance)]) + "\n")
                log.flush()
            rows.append(done[(seed, distance)])
    env.close()
    text = f"Goal recognition on {args.tasks} tasks, {describe_machine()}. Command: `{invocation()}`\n\n{table(rows)}"
    print(text)
    (out / "summary.md").write_text(text + "\n")
    plot(rows, out / "goal_reached.png")


if __name__ == "__main__":
    main()

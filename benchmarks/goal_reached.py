"""Does "the scene looks like the goal image" recognise a reached goal? Calibrates ``done_fraction``.

    python -m benchmarks.goal_reached --out outputs/goal_reached [--tasks 30]

Semantic MPC stops acting when the pixels that differ from the goal image
(:func:`planner.proposals.difference_mask`) are fewer than ``MPCConfig.done_fraction``
of those that differed at the start; acting on after a success risks undoing it. On
make-goal tasks from seeds 2000.. (not the visual-MPC benchmark's 1000..) it executes
the scripted action with its grasp point and target moved 0-3 cm
(:func:`planner.goals.perturbed_action`), which lands near and far, and records how many
pixels of the settled final frame differ from the goal (and of the start frame) and
whether the judge calls it a success. For each threshold, as a pixel count and as a
fraction of the start's, it prints how many successes would stop (wanted) and how many
failures would (a chance to correct lost), and plots differing pixels against the moved
object's error (OUT/goal_reached.png). Runs are read back from OUT/runs.jsonl on resume.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from tqdm import tqdm

from benchmarks.machine import invocation, machine as describe_machine
from benchmarks.visual_mpc import goals
from collect.hierarchy import SemanticAction
from planner.goals import judge, perturbed_action, read_goal_image, run_semantic_action, start_episode
from planner.mpc import MPCConfig
from planner.proposals import difference_mask
from sim.env import PandaHeapEnv

DISTANCES = (0.0, 0.01, 0.02, 0.03)  # m
THRESHOLDS = {"differing_pixels": (10, 20, 30, 40, 60), "fraction_of_start": (0.2, 0.3, 0.35, 0.4, 0.5)}


def fraction_of_start(row: dict) -> float:
    """The final frame's differing pixels over the start frame's: what ``done_fraction`` bounds."""
    return row["differing_pixels"] / max(1, row["start_differing_pixels"])


def run(env: PandaHeapEnv, goal_path: Path, goal: dict, distance: float) -> dict:
    action = perturbed_action(SemanticAction.from_json(goal["action"]), goal["seed"], distance)
    image = read_goal_image(goal_path, env.config.image_size)
    start = start_episode(env, goal["seed"])[0][-1]
    frames = run_semantic_action(env, action)
    verdict = judge(env, goal)
    return {"seed": goal["seed"], "distance": distance, "success": verdict["success"],
            "moved_object_error": verdict["moved_object_error"], "max_other_error": verdict["max_other_error"],
            "differing_pixels": int(difference_mask(frames[-1], image).sum()),
            "start_differing_pixels": int(difference_mask(start, image).sum())}


def table(rows: list[dict]) -> str:
    successes = sum(r["success"] for r in rows)
    lines = [f"{len(rows)} runs, {successes} successes.", "",
             "| stop below | successes that stop | failures that stop |", "|---|---|---|"]
    measures = {"differing_pixels": lambda r: r["differing_pixels"], "fraction_of_start": fraction_of_start}
    for name, thresholds in THRESHOLDS.items():
        for threshold in thresholds:
            stop = [r for r in rows if measures[name](r) < threshold]
            won = sum(r["success"] for r in stop)
            label = f"{threshold} pixels" if name == "differing_pixels" else f"{threshold:.0%} of the start's"
            lines.append(f"| {label} | {won}/{successes} | {len(stop) - won}/{len(rows) - successes} |")
    return "\n".join(lines)


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for success, colour, label in ((True, "tab:green", "success"), (False, "tab:red", "failure")):
        mine = [r for r in rows if r["success"] == success]
        ax.scatter([100 * r["moved_object_error"] for r in mine], [fraction_of_start(r) for r in mine],
                   c=colour, label=label, s=14)
    ax.axhline(MPCConfig.done_fraction, color="grey", linestyle="--", label="done_fraction: stop below")
    ax.set_xlabel("moved object's final error (cm)")
    ax.set_ylabel("differing pixels, as a fraction of the start's")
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

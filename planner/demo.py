"""The demo: visual MPC with the shipped VP-GO model towards the example goal image.

Plans grasp-and-moves in the semantic action space from the example scene and executes
them in the simulator (the next planned from what still differs, up to three), judges
success against the goal's true object positions, and prints where the video
(camera | model's prediction | goal) and result.json are.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from planner.mpc import MPCConfig
from planner.run import run_visual_mpc

EXAMPLE_GOAL = Path(__file__).resolve().parents[1] / "examples" / "goal.png"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("outputs/demo"), help="output folder")
    parser.add_argument("--goal", type=Path, default=EXAMPLE_GOAL, help="goal image (with its goal.json)")
    args = parser.parse_args(argv)
    semantic = MPCConfig().semantic
    print(f"planning towards {args.goal} with the shipped VP-GO model (semantic CEM, {semantic.iterations} x "
          f"{semantic.candidates} candidates) ...")
    result = run_visual_mpc(args.goal, args.out)
    detail = result["success_detail"]
    verdict = "SUCCESS" if result["success"] else "failure"
    precision = result["precision"]
    print(f"{verdict}: {detail['moved_object']} ended {100 * detail['moved_object_error']:.1f} cm from its goal "
          f"position (success radius {100 * detail['radius']:.0f} cm); {result['steps']} steps, planning "
          f"{sum(result['planning_seconds_per_replan']):.0f} s in {precision['name']} ({precision['reason']})")
    for name, path in result["outputs"].items():
        print(f"{name + ':':13s}{path}")


if __name__ == "__main__":
    main()

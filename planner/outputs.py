"""What ``run-visual-mpc`` writes: the video (real | predicted | goal), the final frame, result.json."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from collect.files import atomic_write, recorded_path
from planner.mpc import Trajectory
from vpgo.device import Precision
from sim.media import contact_sheet, upscale, write_gif, write_png


def side_by_side(trajectory: Trajectory, goal: np.ndarray, factor: int = 3) -> list[np.ndarray]:
    """Per step: what the camera saw, what the model had predicted for it (grey if nothing), the goal."""
    blank = np.full_like(goal, 128)
    return [upscale(contact_sheet([frame, blank if predicted is None else predicted, goal], columns=3), factor)
            for frame, predicted in zip(trajectory.frames, trajectory.predicted)]


def write_run(out: str | Path, trajectory: Trajectory, goal: np.ndarray, result: dict) -> dict[str, Path]:
    out = Path(out)
    paths = {"video": write_gif(out / "video.gif", side_by_side(trajectory, goal), fps=5),
             "final_frame": write_png(out / "final.png", trajectory.frames[-1])}
    with atomic_write(out / "result.json") as tmp:
        tmp.write_text(json.dumps(result, indent=1))
    paths["result"] = out / "result.json"
    return paths


def summary(trajectory: Trajectory, planner: str, seed: int, checkpoint: str | None, success: dict | None,
            precision: Precision | None = None) -> dict:
    """What result.json records; ``precision``: the model's, and why (None without a model)."""
    return {"planner": planner, "seed": seed, "checkpoint": recorded_path(checkpoint),
            "precision": None if precision is None else {"name": precision.name, "reason": precision.reason},
            "steps": len(trajectory.actions) - 1,
            "stop_reason": trajectory.stop_reason, "cost_per_step": trajectory.costs,
            "initial_cost": trajectory.costs[0], "final_cost": trajectory.costs[-1],
            "planning_seconds_per_replan": trajectory.plan_seconds, "rollouts_per_replan": trajectory.rollouts,
            "semantic_actions": trajectory.semantic_actions,
            "success": None if success is None else success["success"], "success_detail": success}

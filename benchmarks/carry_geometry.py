"""Does the gripper's commanded path, through the camera, say where the grasped object goes?

    python -m benchmarks.carry_geometry --data DATA [--split test] [--json docs/results/carry/geometry.json]

For each episode's first semantic action whose grasp succeeded, from its last context frame
(the frame before its first movement) to the episode's end: the true image displacement of
the grasped object's centre (the simulator's position, projected through the episode's
camera) against the carry path's (:func:`vpgo.carry.carry_path`: the TCP's path while the
gripper is closed, lagging the commanded one by ``--lag``, less a lifted object's ``--sag``,
then the floor-plane point below where it opened). Prints the median error in pixels (48x64)
at the last frame and over the frames while the object is held, beside the error of
predicting no motion, and how far (cm, horizontally) the object came to rest from the
path's drop point: the roll and bounce after the release, which no gripper path tells.
``--lag`` and ``--sag`` are chosen on the train split; report the test split.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from benchmarks.machine import invocation
from collect.dataset import EpisodeDataset
from collect.episode_file import open_episode, read_camera
from collect.files import recorded_path
from vpgo.carry import LAG, SAG, camera_numbers, carry_path, project

CONTEXT = 2


def episode_errors(path: Path, start: int, image_size: tuple[int, int], lag: float, sag: float) -> dict | None:
    """Pixel errors of one episode's action window starting at frame ``start``; None unless its
    first grasp succeeded."""
    with open_episode(path) as f:
        if not f["misc/grasps/success"][0]:
            return None
        camera = camera_numbers(*read_camera(f, path, image_size))
        last = start + CONTEXT - 1
        states = torch.from_numpy(f["env/state"][last:]).float()
        actions = torch.from_numpy(f["policy/actions"][last:]).float()
        objects = torch.from_numpy(f["misc/object_positions"][last:]).float()  # (T + 1, n, 3)
    carried = int((objects - objects[0]).norm(dim=-1).amax(0).argmax())
    truth = project(objects[:, carried], camera)
    true_shift = truth[1:] - truth[0]  # (T, 2): after each action
    path_ = carry_path(states[:1, :3], actions[None], camera, lag, sag)
    error = (path_["displacement"][0] - true_shift).norm(dim=-1)
    still = true_shift.norm(dim=-1)
    closed = actions[:, -1] > 0.99
    held = closed & (path_["carrying"][0] > 0)
    landing = float((objects[-1, carried, :2] - path_["point"][0, -1, :2]).norm()) * 100  # from the drop point
    return {"episode": path.name, "frames": len(actions), "last_error_px": float(error[-1]),
            "landing_offset_cm": landing, "last_no_motion_px": float(still[-1]),
            "held_error_px": float(error[held].median()), "held_no_motion_px": float(still[held].median()),
            "max_true_shift_px": float(still.max())}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", nargs="+", required=True, help="episode directories or files (ours)")
    parser.add_argument("--split", default="test", choices=("train", "val", "test", "all"))
    parser.add_argument("--lag", type=float, default=LAG, help="fraction of its gap the TCP closes per step")
    parser.add_argument("--sag", type=float, default=SAG, help="m a lifted object hangs below its grasp")
    parser.add_argument("--windows", type=int, default=None, help="at most this many episodes (the first)")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    windows = EpisodeDataset(args.data, args.split, CONTEXT, 10, starts="action")
    first = {}
    for episode, start in windows.windows:  # the first action window of each episode
        first.setdefault(episode, start)
    first = dict(list(first.items())[: args.windows])
    rows = [r for episode, start in first.items()
            if (r := episode_errors(windows.episodes[episode].path, start, windows.image_size, args.lag, args.sag))
            is not None]
    if not rows:
        parser.error(f"--data {' '.join(args.data)} --split {args.split}: no episode with a successful grasp")
    median = {key: float(np.median([r[key] for r in rows])) for key in rows[0] if key.endswith(("_px", "_cm"))}
    result = {"episodes_with_successful_grasps": len(rows), "episodes": len(first), "lag": args.lag, "sag": args.sag,
              "median": median,
              "data": [recorded_path(d) for d in args.data], "split": args.split, "command": invocation(),
              "rows": rows}
    print(f"{len(rows)} of {len(first)} {args.split} episodes grasped their object. Median over them (pixels at "
          f"{windows.image_size[0]}x{windows.image_size[1]}): last frame, carry path {median['last_error_px']:.2f} "
          f"against no motion {median['last_no_motion_px']:.2f}; while held, {median['held_error_px']:.2f} "
          f"against {median['held_no_motion_px']:.2f}; at rest {median['landing_offset_cm']:.1f} cm from the drop "
          "point")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()

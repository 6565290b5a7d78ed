"""Could the displacement come from geometry? On validation windows of whole actions, the
gripper's image motion (its position projected through the episode's camera) summed over the
steps labelled as holding the object (lift, move, lower, hold), against the objects' true
displacement back to the anchor at the pixels displaced a pixel or more; the gripper's position
either measured (the episode's states) or commanded (the last context state plus the actions
summed, what a planner knows). No model involved.

    python docs/results/anchored_transport_probe/geometric_displacement.py DATA [WINDOWS]
"""

import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from collect.dataset import EpisodeDataset  # noqa: E402
from collect.episode import ELEMENT_VOCABULARY  # noqa: E402
from collect.episode_file import open_episode, read_camera  # noqa: E402
from sim.camera import project_points  # noqa: E402

HOLDING = [ELEMENT_VOCABULARY.index(name) for name in ("lift", "move", "lower", "hold")]


def camera_of(path, image_size: tuple[int, int]):
    with open_episode(path) as f:
        camera = read_camera(f, path, image_size)
    return lambda points: project_points(points, *camera)


def held_displacement(pixels: np.ndarray, labels: np.ndarray, context: int) -> np.ndarray:
    """(T - 1, 2): minus the gripper's image motion summed over holding steps since the anchor
    (frame t's: t - 1 within the context, the last context frame after it)."""
    motion = np.diff(pixels, axis=0) * np.isin(labels, HOLDING)[:, None]  # step t -> t + 1
    since = np.cumsum(motion, axis=0)
    out = -since.copy()
    out[context:] = -(since[context:] - since[context - 2])  # the anchor is frame context - 1
    out[:context] = -motion[:context]
    return out


def main(data: str, count: int = 16) -> None:
    windows = EpisodeDataset([data], "val", 2, 43, (48, 64), object_flow=True, starts="action")
    print("| window | displaced pixels | no displacement | gripper measured | gripper commanded |\n|---|---|---|---|---|")
    totals: dict[str, list[np.ndarray]] = {}
    for index in range(min(count, len(windows))):
        item = windows[index]
        project = camera_of(windows.episodes[windows.windows[index][0]].path, (48, 64))
        states, actions, labels = item["states"].numpy(), item["actions"].numpy(), item["labels"].numpy()
        commanded = np.concatenate([states[:2, :3], states[1, :3] + np.cumsum(actions[1:, :3], axis=0)])
        true = item["object_displacement"].nan_to_num().numpy()  # (T - 1, 2, H, W)
        displaced = np.linalg.norm(true, axis=1) > 1.0
        errors = {"none": np.abs(true).sum(1)[displaced]}
        for name, positions in (("measured", states[:, :3]), ("commanded", commanded)):
            guess = held_displacement(project(positions), labels, 2)[..., None, None]
            errors[name] = np.abs(guess - true).sum(1)[displaced]
        print(f"| {index} | {displaced.sum()} | " + " | ".join(f"{e.mean():.1f}" for e in errors.values()) + " |")
        for name, e in errors.items():
            totals.setdefault(name, []).append(e)
    print("| all | | " + " | ".join(f"{np.concatenate(e).mean():.1f}" for e in totals.values()) + " |")


if __name__ == "__main__":
    main(sys.argv[1], *map(int, sys.argv[2:3]))

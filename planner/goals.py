"""Goal tasks: a scripted grasp-and-move from a seed's scene gives the goal image and the
true object positions it shows; a run succeeds when its final scene matches them.

Every run, planned or scripted, starts with :func:`start_episode`: the reset heap and
the still step(s) that collected episodes start with, so the model has its two context
frames and the scripted goal is reachable exactly from where the planner starts. The
goal image and positions are taken after the scripted action's retreat and rest: the
arm is back at its start pose and the heap is still. A goal's target is on free box
floor (``GOAL_SAMPLER``), where a grasp near the scripted one lands its object near the
scripted place.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from collect.files import atomic_write
from collect.grasp_sampler import SamplerConfig, sample_grasp
from collect.hierarchy import SemanticAction, elementary_movements, perform, still_movements
from sim.env import PandaHeapEnv
from sim.media import write_png

SUCCESS_RADIUS = 0.04  # m
MIN_DISPLACEMENT = 0.08  # a goal moves its object at least this far (m), twice the success radius
PERTURBATION = 0.01  # m: how far the oracle-perturbed baseline moves the scripted grasp point and target
# Goals put their object on free box floor: dropped onto the heap it rolls off or pushes its
# neighbours, so a grasp 1 cm off the script lands it elsewhere (oracle-perturbed 11/20 on
# seeds 1000-1019 with targets anywhere, 16/20 with 5 cm of clearance).
GOAL_SAMPLER = SamplerConfig(target_clearance=0.05)


class GoalError(ValueError):
    """No usable goal for this seed, or a goal file that cannot be used."""


def start_episode(env: PandaHeapEnv, seed: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Reset to ``seed``'s heap and take the still start steps: (frames, actions) observed so far."""
    frames, actions = [env.reset(seed=seed).observation["rgb"]], []
    for movement in still_movements():
        frames.append(env.step(movement.action).observation["rgb"])
        actions.append(movement.action.copy())
    return frames, actions


def object_positions(env: PandaHeapEnv) -> dict[str, list[float]]:
    return {s.name: [float(v) for v in s.position] for s in env.object_states()}


def run_semantic_action(env: PandaHeapEnv, action: SemanticAction) -> list[np.ndarray]:
    """Execute ``action``'s elementary movements (its rest until the heap is still); the frames
    after each step."""
    frames = []
    perform(env, elementary_movements(env, action), lambda m: frames.append(env.step(m.action).observation["rgb"]))
    return frames


PERTURBED_PARTS = ("grasp", "target")


def perturbed_action(action: SemanticAction, seed: int, distance: float = PERTURBATION,
                     parts: tuple[str, ...] = PERTURBED_PARTS) -> SemanticAction:
    """``action`` with its grasp point and its target (those of them named in ``parts``) each
    moved ``distance`` (m) horizontally, in directions drawn from ``seed``: the
    oracle-perturbed baseline, the task's tolerance. A part left out keeps its scripted
    value; the other moves as it does when both are perturbed."""
    if not set(parts) <= set(PERTURBED_PARTS):
        raise ValueError(f"perturbed parts must be among {PERTURBED_PARTS}, got {parts}")
    angles = np.random.default_rng(seed).uniform(0, 2 * np.pi, 2)
    shifts = distance * np.column_stack([np.cos(angles), np.sin(angles), np.zeros(2)])
    grasp_shift = shifts[0] if "grasp" in parts else 0.0
    target_shift = shifts[1] if "target" in parts else 0.0
    return replace(action, grasp_point=action.grasp_point + grasp_shift, target_point=action.target_point + target_shift)


def make_goal(env: PandaHeapEnv, seed: int, out: str | Path, attempts: int = 10,
              sampler: SamplerConfig = GOAL_SAMPLER) -> dict:
    """Script grasp-and-move actions from ``seed``'s scene until one carries an object at least
    ``MIN_DISPLACEMENT``; write its last frame to ``out`` (PNG) and ``goal.json`` beside it."""
    rng = np.random.default_rng(seed)
    for attempt in range(attempts):
        start_episode(env, seed)
        before = object_positions(env)
        action = sample_grasp(env, rng, sampler)
        if action is None:
            raise GoalError(f"seed {seed}: the box looks empty, no grasp to script")
        frames = run_semantic_action(env, action)
        after = object_positions(env)
        moved = max(after, key=lambda n: np.linalg.norm(np.subtract(after[n], before[n])))
        displacement = float(np.linalg.norm(np.subtract(after[moved], before[moved])))
        if displacement >= MIN_DISPLACEMENT:
            break
    else:
        raise GoalError(f"seed {seed}: no scripted grasp moved an object {MIN_DISPLACEMENT} m in {attempts} tries")
    out = Path(out)
    write_png(out, frames[-1])
    goal = {"seed": seed, "image": out.name, "image_size": list(env.config.image_size), "moved_object": moved,
            "displacement": displacement, "steps": len(frames) + 1, "attempt": attempt,
            "object_positions": after, "start_positions": before, "action": action.to_json(),
            "made_by": f"make-goal --seed {seed}"}
    with atomic_write(goal_json_path(out)) as tmp:
        tmp.write_text(json.dumps(goal, indent=1))
    return goal


def goal_json_path(goal_image: str | Path) -> Path:
    return Path(goal_image).with_name("goal.json")


def read_goal_json(goal_image: str | Path) -> dict | None:
    """The sidecar ``goal.json`` of a goal image, if there is one."""
    path = goal_json_path(goal_image)
    if not path.is_file():
        return None
    try:
        goal = json.loads(path.read_text())
        if not {"seed", "moved_object", "object_positions"} <= set(goal):
            raise KeyError("seed, moved_object, object_positions")
    except (json.JSONDecodeError, KeyError) as error:
        raise GoalError(f"{path}: not a goal file made by make-goal ({error})") from None
    return goal


def judge(env: PandaHeapEnv, goal: dict, radius: float = SUCCESS_RADIUS) -> dict:
    """Success: the moved object's centroid within ``radius`` of where the goal shows it, and
    no other object further than ``radius`` from its goal position."""
    final = object_positions(env)
    errors = {name: float(np.linalg.norm(np.subtract(final[name], position)))
              for name, position in goal["object_positions"].items()}
    moved = goal["moved_object"]
    others = [e for name, e in errors.items() if name != moved]
    success = errors[moved] <= radius and all(e <= radius for e in others)
    return {"success": bool(success), "moved_object": moved, "moved_object_error": errors[moved],
            "max_other_error": max(others, default=0.0), "radius": radius, "errors": errors}


def read_goal_image(path: str | Path, image_size: tuple[int, int]) -> np.ndarray:
    """An RGB goal image as (H, W, 3) uint8 at ``image_size``; other sizes are resized with a warning."""
    import warnings

    import cv2
    import imageio.v3 as iio

    path = Path(path)
    if not path.is_file():
        raise GoalError(f"--goal {path}: no such file")
    try:
        image = np.asarray(iio.imread(path, plugin="pillow"))  # an image file; no probing of other formats
    except Exception as error:
        raise GoalError(f"--goal {path}: not a readable image ({type(error).__name__})") from None
    if image.ndim == 2 or (image.ndim == 3 and image.shape[2] == 1):
        raise GoalError(f"--goal {path}: grey-scale image; expected an RGB image like the camera's")
    if image.ndim != 3 or image.shape[2] != 3:
        channels = image.shape[2] if image.ndim == 3 else image.ndim
        what = "has an alpha channel" if channels == 4 else f"has {channels} channels"
        raise GoalError(f"--goal {path}: {what}; expected an RGB image (3 channels)")
    if image.dtype != np.uint8:
        raise GoalError(f"--goal {path}: {image.dtype} pixels; expected 8-bit RGB")
    h, w = image_size
    if image.shape[:2] != (h, w):
        warnings.warn(f"--goal {path}: {image.shape[0]}x{image.shape[1]} resized to the camera's {h}x{w}",
                      stacklevel=2)
        image = cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA)
    return image

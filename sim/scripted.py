"""Scripted motions built from the environment's displacement actions.

These are plain waypoint followers used by the demo, the tests and benchmarks;
the semantic-action hierarchy for data collection lives in ``collect``.
"""

from __future__ import annotations

import numpy as np

from sim.env import PandaHeapEnv


def actions_to(start: np.ndarray, goal: np.ndarray, max_translation: float, max_rotation: float,
               gripper: float) -> list[np.ndarray]:
    """Equal displacement steps from pose ``start`` to ``goal`` (x, y, z, yaw), none over the bounds."""
    delta = np.asarray(goal, dtype=float) - np.asarray(start, dtype=float)
    bound = np.array([max_translation] * 3 + [max_rotation])
    n = max(1, int(np.ceil(np.max(np.abs(delta) / bound) - 1e-9)))
    return [np.append(delta / n, gripper) for _ in range(n)]


def closing_yaw(points: np.ndarray) -> float:
    """Gripper yaw (rad, in [-pi/2, pi/2]) that closes the fingers across the narrow side of ``points``.

    The fingers close along (cos yaw, sin yaw) in the world xy plane; this aligns that
    direction with the minor principal axis of the points' horizontal spread.
    """
    xy = np.asarray(points)[:, :2]
    _, vectors = np.linalg.eigh(np.cov((xy - xy.mean(axis=0)).T))
    minor = vectors[:, 0]
    yaw = np.arctan2(minor[1], minor[0])
    return float((yaw + np.pi / 2) % np.pi - np.pi / 2)


def gripper_command(opening: float, max_opening: float) -> float:
    """The gripper action value in [-1, 1] that opens the fingers by ``opening`` (m)."""
    return float(np.clip(1.0 - 2.0 * opening / max_opening, -1.0, 1.0))


def width_across(points: np.ndarray, yaw: float) -> float:
    """Extent (m) of ``points`` along the fingers' closing direction at ``yaw``."""
    direction = np.array([np.cos(yaw), np.sin(yaw)])
    projection = np.asarray(points)[:, :2] @ direction
    return float(projection.max() - projection.min())


def top_down_grasp(env: PandaHeapEnv, point: np.ndarray, yaw: float = 0.0, opening: float | None = None,
                   approach_height: float = 0.10, lift_height: float = 0.15, settle_steps: int = 2,
                   close_steps: int = 4, hold_steps: int = 10) -> list[np.ndarray]:
    """Actions that grasp at ``point`` (world, m) from above, lift it and hold it still.

    The fingers open to ``opening`` (m; fully when None) before descending, so that
    they fit between neighbours and walls. Planned from the environment's current
    commanded pose; the TCP is kept inside the workspace.
    """
    cfg = env.config
    max_opening = 2 * env.finger_travel
    release = gripper_command(max_opening if opening is None else opening, max_opening)
    low, high = env.workspace_low, env.workspace_high
    grasp = np.clip(np.array([*point[:2], point[2], yaw]), low, high)
    above = grasp.copy()
    above[2] = min(grasp[2] + approach_height, high[2])
    lifted = grasp.copy()
    lifted[2] = min(grasp[2] + lift_height, high[2])
    steps = lambda a, b, g: actions_to(a, b, cfg.max_translation, cfg.max_rotation, g)  # noqa: E731
    still = lambda n, g: [np.array([0.0, 0.0, 0.0, 0.0, g])] * n  # noqa: E731
    return (steps(env.target, above, release) + steps(above, grasp, release) + still(settle_steps, release)
            + still(close_steps, 1.0)
            + steps(grasp, lifted, 1.0) + still(hold_steps, 1.0))

"""Motion primitives over the environment's displacement actions.

Bounded steps between poses and grasp geometry from points; the semantic-action
hierarchy built on them lives in ``collect.hierarchy``.
"""

from __future__ import annotations

import numpy as np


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

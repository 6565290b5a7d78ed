"""Semantic actions, their action elements and elementary movements (the paper's hierarchy).

A semantic action type is data: an ordered table of :class:`Element` rows. Each
element moves the commanded TCP to a waypoint derived from the action's parameters
in equal displacement steps (the elementary movements, bounded by the
environment's per-step limits), then optionally dwells in place, for example to
close the gripper. New semantic actions are new tables, not new code.
Points are world-frame (m), yaw in rad.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.scripted import actions_to, gripper_command

OPEN, CLOSED, PRESHAPE = "open", "closed", "preshape"


@dataclass(frozen=True)
class Element:
    """One action element: ``movements`` equal steps to the waypoint, then ``dwell`` still steps.

    The waypoint is the action's ``anchor`` point ("grasp" or "target") at ``height``:
    "at" the point itself or "above" it by the approach height. ``gripper`` is held
    during the motion and ``dwell_gripper`` (default: the same) during the dwell.
    """

    name: str
    anchor: str
    height: str
    gripper: str
    movements: int
    dwell: int = 0
    dwell_gripper: str | None = None


@dataclass(frozen=True)
class SemanticActionType:
    name: str
    elements: tuple[Element, ...]

    @property
    def element_names(self) -> tuple[str, ...]:
        return tuple(e.name for e in self.elements)


# The paper's "grasp and move": about 30 frames with the default movement counts.
GRASP_AND_MOVE = SemanticActionType("grasp_and_move", (
    Element("approach", "grasp", "above", PRESHAPE, movements=7),
    Element("grasp", "grasp", "at", PRESHAPE, movements=5, dwell=3, dwell_gripper=CLOSED),
    Element("lift", "grasp", "above", CLOSED, movements=5),
    Element("move", "target", "above", CLOSED, movements=6),
    Element("drop", "target", "above", OPEN, movements=0, dwell=4),
))

# Grasp, lift and hold still (10 steps = 1 s): used to test that grasps hold.
GRASP_AND_HOLD = SemanticActionType("grasp_and_hold", (
    Element("approach", "grasp", "above", PRESHAPE, movements=7),
    Element("grasp", "grasp", "at", PRESHAPE, movements=5, dwell=3, dwell_gripper=CLOSED),
    Element("lift", "grasp", "above", CLOSED, movements=5),
    Element("hold", "grasp", "above", CLOSED, movements=0, dwell=10),
))

SEMANTIC_ACTIONS = {t.name: t for t in (GRASP_AND_MOVE, GRASP_AND_HOLD)}


@dataclass(frozen=True)
class SemanticAction:
    """Parameters of one semantic action: where to grasp, how, and where to bring the object."""

    grasp_point: np.ndarray  # TCP position at the grasp (m)
    yaw: float  # gripper yaw at the grasp (rad)
    target_point: np.ndarray  # drop point (m); the object is released above it
    opening: float  # finger opening while approaching (m)
    approach_height: float = 0.10  # height of the "above" waypoints over their anchor (m)
    kind: SemanticActionType = GRASP_AND_MOVE


@dataclass(frozen=True)
class Movement:
    """One environment step with its labels."""

    action: np.ndarray  # (dx, dy, dz, dyaw, gripper)
    semantic_index: int  # which semantic action of the episode
    element_index: int  # index into the action type's elements
    element: str
    movement_index: int  # step number within the element


def _gripper_value(mode: str, opening: float, max_opening: float) -> float:
    return {OPEN: -1.0, CLOSED: 1.0, PRESHAPE: gripper_command(opening, max_opening)}[mode]


def decompose(action: SemanticAction, start: np.ndarray, low: np.ndarray, high: np.ndarray,
              max_translation: float, max_rotation: float, max_opening: float,
              semantic_index: int = 0) -> tuple[list[Movement], np.ndarray]:
    """Elementary movements of ``action`` from the commanded pose ``start`` (x, y, z, yaw).

    Waypoints are clipped to the workspace [low, high]. An element takes more than
    its nominal ``movements`` when the per-step bounds need it. Returns the movements
    and the commanded pose they end at.
    """
    anchors = {"grasp": np.asarray(action.grasp_point, float), "target": np.asarray(action.target_point, float)}
    pose = np.asarray(start, dtype=float).copy()
    movements: list[Movement] = []
    for index, element in enumerate(action.kind.elements):
        point = anchors[element.anchor]
        lift = action.approach_height if element.height == "above" else 0.0
        goal = np.clip([point[0], point[1], point[2] + lift, action.yaw], low, high)
        gripper = _gripper_value(element.gripper, action.opening, max_opening)
        steps = []
        if element.movements > 0:
            bounded = actions_to(pose, goal, max_translation, max_rotation, gripper)
            n = max(element.movements, len(bounded))
            steps = [np.append((goal - pose) / n, gripper) for _ in range(n)]
        dwell_gripper = _gripper_value(element.dwell_gripper or element.gripper, action.opening, max_opening)
        steps += [np.array([0.0, 0.0, 0.0, 0.0, dwell_gripper]) for _ in range(element.dwell)]
        movements += [Movement(step, semantic_index, index, element.name, k) for k, step in enumerate(steps)]
        if element.movements > 0:
            pose = goal
    return movements, pose

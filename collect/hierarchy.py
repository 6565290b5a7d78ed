"""Semantic actions, their action elements and elementary movements (the paper's hierarchy).

A semantic action type is data: an ordered table of :class:`Element` rows. Each
element moves the commanded TCP to a waypoint derived from the action's parameters
in equal displacement steps (the elementary movements, bounded by the
environment's per-step limits), then optionally dwells in place, for example to
close the gripper. New semantic actions are new tables, not new code.
Points are world-frame (m), yaw in rad.

Episodes are shaped for planning: they open with :data:`STILL_STEPS` still steps
(the planner's second context frame), and every grasp-and-move ends by bringing the
arm back to the pose it started from ("retreat", clear of the box) and waiting
until the heap is at rest ("rest": at least its dwell, then while any object moves
faster than :data:`REST_SPEED`, at most :data:`MAX_REST_EXTENSION` more steps).
:func:`elementary_movements` decomposes an action from the environment's pose and
:func:`perform` executes movements, extending such a rest.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from sim.env import PandaHeapEnv
from sim.scripted import actions_to, gripper_command

OPEN, CLOSED, PRESHAPE = "open", "closed", "preshape"
STILL_ELEMENT = "still"
STILL_STEPS = 1
STILL_ACTION = (0.0, 0.0, 0.0, 0.0, -1.0)  # open gripper, no motion
REST_SPEED = 0.01  # m/s: the heap is at rest when no object centre moves faster
MAX_REST_EXTENSION = 15  # still steps a "rest" element may add to its dwell while the heap moves


@dataclass(frozen=True)
class Element:
    """One action element: ``movements`` equal steps to the waypoint, then ``dwell`` still steps.

    The waypoint is the action's ``anchor`` point ("grasp" or "target") at ``height``:
    "at" the point itself or "above" it by the approach height; anchor "start" is the
    pose (with its yaw) the whole action starts from: the episode's start pose.
    ``gripper`` is held during the motion and ``dwell_gripper`` (default: the same)
    during the dwell. ``until_rest``: the
    executor extends the dwell while the heap still moves.
    """

    name: str
    anchor: str
    height: str
    gripper: str
    movements: int
    dwell: int = 0
    dwell_gripper: str | None = None
    until_rest: bool = False


@dataclass(frozen=True)
class SemanticActionType:
    name: str
    elements: tuple[Element, ...]

    @property
    def element_names(self) -> tuple[str, ...]:
        return tuple(e.name for e in self.elements)


# The paper's "grasp and move" (about 33 frames with the default movement counts; the
# object is lowered to its drop point before release, so it lands where it was put), then
# back to the start pose and still until the heap rests: 43 frames and more.
GRASP_AND_MOVE = SemanticActionType("grasp_and_move", (
    Element("approach", "grasp", "above", PRESHAPE, movements=7),
    Element("grasp", "grasp", "at", PRESHAPE, movements=5, dwell=3, dwell_gripper=CLOSED),
    Element("lift", "grasp", "above", CLOSED, movements=5),
    Element("move", "target", "above", CLOSED, movements=6),
    Element("lower", "target", "at", CLOSED, movements=3),
    Element("drop", "target", "at", OPEN, movements=0, dwell=4),
    Element("retreat", "start", "at", OPEN, movements=6),
    Element("rest", "start", "at", OPEN, movements=0, dwell=3, until_rest=True),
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

    def to_json(self) -> dict:
        return {"kind": self.kind.name, "grasp_point": list(map(float, self.grasp_point)), "yaw": float(self.yaw),
                "target_point": list(map(float, self.target_point)), "opening": float(self.opening),
                "approach_height": float(self.approach_height)}

    @classmethod
    def from_json(cls, data: dict) -> "SemanticAction":
        return cls(grasp_point=np.array(data["grasp_point"]), yaw=data["yaw"],
                   target_point=np.array(data["target_point"]), opening=data["opening"],
                   approach_height=data["approach_height"], kind=SEMANTIC_ACTIONS[data["kind"]])


@dataclass(frozen=True)
class Movement:
    """One environment step with its labels."""

    action: np.ndarray  # (dx, dy, dz, dyaw, gripper)
    semantic_index: int  # which semantic action of the episode
    element_index: int  # index into the action type's elements
    element: str
    movement_index: int  # step number within the element
    until_rest: bool = False  # of an element the executor extends while the heap moves


def still_movements() -> list[Movement]:
    """The still steps every episode starts with (no semantic action)."""
    return [Movement(np.array(STILL_ACTION), -1, -1, STILL_ELEMENT, k) for k in range(STILL_STEPS)]


def _gripper_value(mode: str, opening: float, max_opening: float) -> float:
    return {OPEN: -1.0, CLOSED: 1.0, PRESHAPE: gripper_command(opening, max_opening)}[mode]


def decompose(action: SemanticAction, start: np.ndarray, low: np.ndarray, high: np.ndarray,
              max_translation: float, max_rotation: float, max_opening: float,
              semantic_index: int = 0, home: np.ndarray | None = None) -> tuple[list[Movement], np.ndarray]:
    """Elementary movements of ``action`` from the commanded pose ``start`` (x, y, z, yaw).

    Waypoints are clipped to the workspace [low, high]; the anchor "start" is ``home``
    (default: ``start``), which differs from ``start`` when ``action`` holds only the
    elements after some already executed. An element takes more than its nominal
    ``movements`` when the per-step bounds need it. Returns the movements and the
    commanded pose they end at.
    """
    start = np.asarray(start, dtype=float)
    anchors = {"grasp": (*action.grasp_point, action.yaw), "target": (*action.target_point, action.yaw),
               "start": start if home is None else np.asarray(home, dtype=float)}
    pose = start.copy()
    movements: list[Movement] = []
    for index, element in enumerate(action.kind.elements):
        x, y, z, yaw = anchors[element.anchor]
        lift = action.approach_height if element.height == "above" else 0.0
        goal = np.clip([x, y, z + lift, yaw], low, high)
        gripper = _gripper_value(element.gripper, action.opening, max_opening)
        steps = []
        if element.movements > 0:
            bounded = actions_to(pose, goal, max_translation, max_rotation, gripper)
            n = max(element.movements, len(bounded))
            steps = [np.append((goal - pose) / n, gripper) for _ in range(n)]
        dwell_gripper = _gripper_value(element.dwell_gripper or element.gripper, action.opening, max_opening)
        steps += [np.array([0.0, 0.0, 0.0, 0.0, dwell_gripper]) for _ in range(element.dwell)]
        movements += [Movement(step, semantic_index, index, element.name, k, element.until_rest)
                      for k, step in enumerate(steps)]
        if element.movements > 0:
            pose = goal
    return movements, pose


def elementary_movements(env: PandaHeapEnv, action: SemanticAction, semantic_index: int = 0) -> list[Movement]:
    """The elementary movements of ``action`` from the environment's commanded pose; its
    retreat goes back to the episode's start pose (also when ``action`` is the rest of one
    interrupted part-way)."""
    cfg = env.config
    movements, _ = decompose(action, env.target, env.workspace_low, env.workspace_high, cfg.max_translation,
                             cfg.max_rotation, 2 * env.finger_travel, semantic_index, env.start_pose)
    return movements


def _object_centres(env: PandaHeapEnv) -> np.ndarray:
    return np.array([s.position for s in env.object_states()]).reshape(-1, 3)


def perform(env: PandaHeapEnv, movements: list[Movement], step: Callable[[Movement], object]) -> list[Movement]:
    """Execute ``movements`` through ``step``; a last element marked ``until_rest`` goes on with
    still steps while an object moves faster than ``REST_SPEED`` (at most ``MAX_REST_EXTENSION``).
    Returns the movements executed."""
    done, before = [], None
    for movement in movements:
        if movement.until_rest:
            before = _object_centres(env)  # where the heap was before this step
        step(movement)
        done.append(movement)
    if not movements or not movements[-1].until_rest:
        return done
    last, period = movements[-1], env.config.control_period
    for _ in range(MAX_REST_EXTENSION):
        now = _object_centres(env)
        if not len(now) or np.linalg.norm(now - before, axis=1).max() / period < REST_SPEED:
            break
        before = now
        extra = replace(last, action=last.action.copy(), movement_index=done[-1].movement_index + 1)
        step(extra)
        done.append(extra)
    return done

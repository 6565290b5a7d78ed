"""An episode in memory: frames, actions, states and their labels, as one recorder fills it."""

from __future__ import annotations

from dataclasses import dataclass, field

import dm_env
import numpy as np

from collect.hierarchy import SEMANTIC_ACTIONS, STILL_ELEMENT
from sim.env import PandaHeapEnv

RANDOM_ELEMENT = "random"
# Global label vocabulary: element_index in files indexes this tuple (-1: unlabelled).
# New names go at the end, so that older files keep their indices.
ELEMENT_VOCABULARY = ("approach", "grasp", "lift", "move", "drop", "hold", RANDOM_ELEMENT, STILL_ELEMENT,
                      "retreat", "rest", "lower")
assert {n for kind in SEMANTIC_ACTIONS.values() for n in kind.element_names} <= set(ELEMENT_VOCABULARY)


@dataclass
class GraspRecord:
    """What one semantic action tried and what came of it (world frame, m / rad)."""

    grasp_point: np.ndarray
    yaw: float
    target_point: np.ndarray
    opening: float
    object: str  # "" when the grasp point hit no object
    lifted: float  # object height gain when it should be carried (m)
    success: bool


@dataclass
class Episode:
    """T frames and T - 1 actions. States are the TCP's (x, y, z, yaw, opening)."""

    rgb: np.ndarray  # (T, H, W, 3) uint8
    depth: np.ndarray  # (T, H, W) float32, m
    states: np.ndarray  # (T, 5)
    joint_pos: np.ndarray  # (T, 9)
    actions: np.ndarray  # (T - 1, 5)
    semantic_index: np.ndarray  # (T - 1,) int, which semantic action (-1 for none)
    element_index: np.ndarray  # (T - 1,) int into ELEMENT_VOCABULARY
    movement_index: np.ndarray  # (T - 1,) int, step within its element
    object_names: list[str]
    object_positions: np.ndarray  # (T, n_objects, 3)
    segmentation: np.ndarray  # (T, H, W) uint8: k + 1 where object_names[k] is seen, 0 elsewhere
    camera_intrinsics: np.ndarray  # (3, 3) for the stored image size
    camera_extrinsics: np.ndarray  # (4, 4) camera-to-world
    seed: int
    policy: str
    grasps: list[GraspRecord] = field(default_factory=list)

    @property
    def length(self) -> int:
        return len(self.rgb)


class EpisodeRecorder:
    """Collects the time steps of one episode of ``env`` and its labels."""

    def __init__(self, env: PandaHeapEnv, first: dm_env.TimeStep, seed: int, policy: str):
        self.env, self.seed, self.policy = env, seed, policy
        self.object_names = [spec.name for spec in env.objects]
        self.frames: list[dict] = []
        self.actions: list[np.ndarray] = []
        self.labels: list[tuple[int, int, int]] = []
        self.grasps: list[GraspRecord] = []
        self._add_frame(first)

    def _add_frame(self, step: dm_env.TimeStep) -> None:
        positions = np.array([s.position for s in self.env.object_states()]).reshape(-1, 3)
        self.frames.append({**step.observation, "objects": positions, "segmentation": self.env.segmentation()})

    def step(self, action: np.ndarray, semantic_index: int, element: str, movement_index: int) -> dm_env.TimeStep:
        step = self.env.step(action)
        self.actions.append(np.asarray(action, dtype=np.float64))
        self.labels.append((semantic_index, ELEMENT_VOCABULARY.index(element), movement_index))
        self._add_frame(step)
        return step

    def finish(self) -> Episode:
        env = self.env
        h, w = env.config.image_size
        position, rotation = env.camera_pose()
        extrinsics = np.eye(4)
        extrinsics[:3, :3], extrinsics[:3, 3] = rotation, position
        labels = np.array(self.labels, dtype=np.int64).reshape(-1, 3)
        stack = lambda key: np.stack([f[key] for f in self.frames])  # noqa: E731
        return Episode(
            rgb=stack("rgb"), depth=stack("depth"), states=stack("ee_state"), joint_pos=stack("joint_pos"),
            actions=np.array(self.actions).reshape(-1, 5), semantic_index=labels[:, 0],
            element_index=labels[:, 1], movement_index=labels[:, 2], object_names=self.object_names,
            object_positions=stack("objects"), segmentation=stack("segmentation"),
            camera_intrinsics=env.camera_intrinsics(h, w).matrix(),
            camera_extrinsics=extrinsics, seed=self.seed, policy=self.policy, grasps=self.grasps)

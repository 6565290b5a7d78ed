"""The two collection policies: heuristic semantic grasps and RoboNet-style random exploration."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from collect.episode import RANDOM_ELEMENT, Episode, EpisodeRecorder, GraspRecord
from collect.grasp_sampler import SamplerConfig, object_at, sample_grasp
from collect.hierarchy import CLOSED, Movement, SemanticAction, elementary_movements, perform, still_movements
from sim.env import PandaHeapEnv

LIFT_SUCCESS = 0.05  # an object counts as lifted this much above where it was (m)
CARRY_RADIUS = 0.06  # ... and as carried within this horizontal distance of the TCP (m)


@dataclass(frozen=True)
class RandomPolicyConfig:
    """Gaussian displacements with RoboNet's autograsp reflex. Lengths m, angles rad, per step."""

    steps: int = 30
    std: tuple[float, float, float, float] = (0.015, 0.015, 0.02, 0.12)
    z_drift: float = -0.012  # mean dz, so that the arm reaches the heap within an episode
    close_below: float = 0.05  # TCP height above the floor that closes the gripper
    open_above: float = 0.15  # ... and re-opens it on the way up


def execute(recorder: EpisodeRecorder, action: SemanticAction, semantic_index: int,
            sampler: SamplerConfig) -> GraspRecord:
    """Run one semantic action and judge its grasp at the end of its last closed-gripper element
    that ends above its anchor (where the object is carried high, before any lowering)."""
    env = recorder.env
    surface = action.grasp_point + np.array([0.0, 0.0, sampler.grasp_depth])
    target_object = object_at(env, surface)
    heights = {s.name: s.position[2] for s in env.object_states()}
    movements = elementary_movements(env, action, semantic_index)
    closed = [i for i, e in enumerate(action.kind.elements) if e.gripper == CLOSED and e.height == "above"]
    judge_after = max(i for i, m in enumerate(movements) if m.element_index == closed[-1])
    lifted, success = 0.0, False
    first = len(recorder.actions)

    def step(movement: Movement) -> None:
        nonlocal lifted, success
        recorder.step(movement.action, movement.semantic_index, movement.element, movement.movement_index)
        if len(recorder.actions) - first == judge_after + 1 and target_object is not None:
            state = next(s for s in env.object_states() if s.name == target_object)
            lifted = float(state.position[2] - heights[target_object])
            near_tcp = np.linalg.norm(state.position[:2] - env.ee_state()[:2]) < CARRY_RADIUS
            success = bool(lifted >= LIFT_SUCCESS and near_tcp)

    perform(env, movements, step)
    record = GraspRecord(action.grasp_point, action.yaw, action.target_point, action.opening,
                         target_object or "", lifted, success)
    recorder.grasps.append(record)
    return record


def start_recording(env: PandaHeapEnv, seed: int, policy: str) -> EpisodeRecorder:
    """Reset to ``seed``'s heap and record the still start steps (the planner's context)."""
    recorder = EpisodeRecorder(env, env.reset(seed=seed), seed, policy)
    for movement in still_movements():
        recorder.step(movement.action, movement.semantic_index, movement.element, movement.movement_index)
    return recorder


def grasp_episode(env: PandaHeapEnv, seed: int, actions_per_episode: int = 1,
                  sampler: SamplerConfig = SamplerConfig()) -> Episode:
    """Semantic grasp-and-move actions from grasp points sampled on the heap's point cloud."""
    rng = np.random.default_rng(seed)
    recorder = start_recording(env, seed, "grasp")
    for k in range(actions_per_episode):
        action = sample_grasp(env, rng, sampler)
        if action is None:
            break
        execute(recorder, action, k, sampler)
    return recorder.finish()


def random_episode(env: PandaHeapEnv, seed: int, cfg: RandomPolicyConfig = RandomPolicyConfig()) -> Episode:
    """Autonomous random exploration as in RoboNet, labelled with the element "random"."""
    rng = np.random.default_rng(seed)
    recorder = start_recording(env, seed, "random")
    floor = env.config.scene.floor_z
    gripper = -1.0
    for t in range(cfg.steps):
        move = rng.normal([0.0, 0.0, cfg.z_drift, 0.0], cfg.std)
        height = env.target[2] + move[2] - floor
        if height < cfg.close_below:
            gripper = 1.0
        elif height > cfg.open_above and move[2] > 0:
            gripper = -1.0
        recorder.step(np.append(move, gripper), -1, RANDOM_ELEMENT, t)
    return recorder.finish()

"""Planning in the semantic action space: CEM over the parameters of one grasp-and-move.

A candidate is (grasp x, grasp y, target x, target y, yaw offset), world frame, m and
rad. The grasp point snaps to the nearest heap surface point of the current point
cloud, which gives its height, the closing yaw and the finger opening (the collection
heuristic); the collection hierarchy decomposes it into elementary movements, and
VP-GO predicts the whole sequence. The first iteration draws grasp points from the
point cloud and targets from the workspace uniformly; later ones refit a Gaussian to
the elites.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from collect.grasp_sampler import SamplerConfig, grasp_at, heap_points
from collect.hierarchy import SEMANTIC_ACTIONS, Movement, SemanticAction
from collect.policies import plan
from planner.predictor import Imagination
from sim.env import PandaHeapEnv


@dataclass(frozen=True)
class SemanticPlannerConfig:
    iterations: int = 3
    candidates: int = 64  # per iteration
    elites: int = 6
    yaw_std: float = 0.3  # rad, first-iteration spread of the yaw offset
    kind: str = "grasp_and_move"


@dataclass
class SemanticPlan:
    action: SemanticAction
    movements: list[Movement]
    predicted: torch.Tensor  # (T, 3, H, W): the best candidate's first model sample
    cost: float
    rollouts: int
    seconds: float
    costs_per_iteration: list[float]


def movement_batch(movements: list[list[Movement]]) -> np.ndarray:
    """(N, T, 5) actions, shorter sequences padded with still steps holding their last gripper command."""
    length = max(len(m) for m in movements)
    batch = np.zeros((len(movements), length, 5))
    for i, sequence in enumerate(movements):
        batch[i, : len(sequence)] = [m.action for m in sequence]
        batch[i, len(sequence):, 4] = sequence[-1].action[4]
    return batch


class SemanticPlanner:
    def __init__(self, imagination: Imagination, cost: Callable[[torch.Tensor], torch.Tensor],
                 cfg: SemanticPlannerConfig = SemanticPlannerConfig(), sampler: SamplerConfig = SamplerConfig()):
        self.imagination, self.cost, self.cfg, self.sampler = imagination, cost, cfg, sampler

    def candidate(self, env: PandaHeapEnv, points: np.ndarray, theta: np.ndarray) -> SemanticAction:
        """The semantic action of parameters ``theta`` (gx, gy, tx, ty, dyaw)."""
        surface = points[np.argmin(np.linalg.norm(points[:, :2] - theta[:2], axis=1))]
        low, high = env.workspace_low[:2], env.workspace_high[:2]
        target = np.array([*np.clip(theta[2:4], low, high), env.config.scene.floor_z + self.sampler.drop_height])
        return grasp_at(env, points, surface, target, self.sampler, SEMANTIC_ACTIONS[self.cfg.kind],
                        yaw_offset=float(theta[4]))

    def plan(self, env: PandaHeapEnv, frames: list[np.ndarray], past_actions: list[np.ndarray],
             rng: np.random.Generator) -> SemanticPlan | None:
        """The best semantic action from the current scene, or None when the heap looks empty."""
        started = time.perf_counter()
        cfg = self.cfg
        points = heap_points(env, self.sampler)
        if len(points) == 0:
            return None
        low, high = env.workspace_low[:2], env.workspace_high[:2]
        thetas = np.column_stack([points[rng.integers(len(points), size=cfg.candidates), :2],
                                  rng.uniform(low, high, (cfg.candidates, 2)),
                                  rng.normal(0.0, cfg.yaw_std, cfg.candidates)])
        best, rollouts, history = None, 0, []
        for iteration in range(cfg.iterations):
            if iteration:
                thetas = mean + std * rng.standard_normal((cfg.candidates, 5))
            actions = [self.candidate(env, points, theta) for theta in thetas]
            movements = [plan(env, a) for a in actions]
            predicted = self.imagination.rollouts(np.stack(frames), np.stack(past_actions), movement_batch(movements))
            costs = self.cost(predicted).numpy()
            rollouts += len(thetas)
            order = np.argsort(costs)
            elites = thetas[order[: cfg.elites]]
            mean, std = elites.mean(0), elites.std(0) + 1e-4
            i = order[0]
            if best is None or costs[i] < best.cost:
                best = SemanticPlan(actions[i], movements[i], predicted[i, 0, : len(movements[i])], float(costs[i]),
                                    0, 0.0, [])
            history.append(best.cost)
        best.rollouts, best.seconds, best.costs_per_iteration = rollouts, time.perf_counter() - started, history
        return best

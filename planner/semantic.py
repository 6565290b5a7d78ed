"""Planning in the semantic action space: CEM over the parameters of one grasp-and-move.

A candidate is (grasp x, grasp y, target x, target y, yaw offset), world frame, m and
rad. The grasp point snaps to the nearest heap surface point of the current point
cloud, which gives its height, the closing yaw and the finger opening (the collection
heuristic); the collection hierarchy decomposes it into elementary movements, and
VP-GO predicts the whole sequence. The first iteration draws grasp points and targets
from what differs between the current and the goal image (:mod:`planner.proposals`),
their centre among them (what the no-model baseline executes), or, with
``proposals="uniform"`` or nothing to read, grasp points uniformly from the point
cloud and targets from the workspace; later ones refit a Gaussian to the elites.
With a ``prior_weight``, the goal image stays in the cost too: a candidate pays for its
distance from the proposals' centre, so the model's ranking moves the plan only as far
as its predicted gain outweighs what the image says.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from collect.grasp_sampler import SamplerConfig, centring_offset, grasp_at, heap_points
from collect.hierarchy import SEMANTIC_ACTIONS, Movement, SemanticAction, elementary_movements
from planner.predictor import Imagination
from planner.proposals import ProposalConfig, Proposals, propose
from sim.env import PandaHeapEnv


@dataclass(frozen=True)
class SemanticPlannerConfig:
    iterations: int = 3
    candidates: int = 32  # per iteration: 96 rollouts (benchmarks.plan_time times a plan)
    elites: int = 6
    yaw_std: float = 0.0  # rad, first-iteration spread of the yaw offset: the heuristic's yaw by default
    proposals: str = "goal"  # first-iteration grasp points and targets: "goal" (read from the image) or "uniform"
    kind: str = "grasp_and_move"
    # Weight of the goal image's prior: each candidate's cost gains this many times the first
    # iteration's median cost per (PRIOR_LENGTH)^2 of squared distance of its grasp and target
    # from the proposals' centre. 0 ranks by the model alone: on benchmarks.cost_ranking's 20
    # tasks the stage-3 model's first-ranked candidate succeeds on 8, with 1 on 14, in closed
    # loop after the first action on 9 and 15 (docs/results/visual_mpc/goal_prior/); the
    # stage-4 model's on 15 either way (docs/results/cost_ranking/stage4_model/).
    prior_weight: float = 1.0
    # Heap points this near (m, horizontally) to a grasp whose fingers closed on nothing are not
    # grasped again: the scene it left is nearly the one it was planned from, so the model would
    # rank it first again.
    empty_grasp_radius: float = 0.02


@dataclass
class SemanticPlan:
    action: SemanticAction
    movements: list[Movement]
    predicted: torch.Tensor | None  # (T, 3, H, W): the best candidate's first model sample; None unpredicted
    cost: float  # the model's predicted cost of the plan (the search minimised it plus the prior's)
    rollouts: int
    seconds: float
    costs_per_iteration: list[float]  # the best objective (model cost plus prior) after each iteration


def movement_batch(movements: list[list[Movement]]) -> np.ndarray:
    """(N, T, 5) actions, shorter sequences padded with still steps holding their last gripper command."""
    length = max(len(m) for m in movements)
    batch = np.zeros((len(movements), length, 5))
    for i, sequence in enumerate(movements):
        batch[i, : len(sequence)] = [m.action for m in sequence]
        batch[i, len(sequence):, 4] = sequence[-1].action[4]
    return batch


def grasp_centrings(env: PandaHeapEnv, actions: list[SemanticAction], scene: np.ndarray | None = None) -> np.ndarray:
    """(N, 2; m, world xy) how far the middle of what each action's fingers close on lies from its
    grasp point (``collect.grasp_sampler.centring_offset``), read from the whole depth frame at the
    image size, as the training episodes recorded it: ``scene``, that frame's point cloud (N, 3;
    m, world), rendered when None."""
    points = env.point_cloud(env.render(depth=True)) if scene is None else scene
    return np.array([centring_offset(points, a.grasp_point, a.yaw, env.config.scene.floor_z)
                     for a in actions]).reshape(-1, 2)


PROPOSALS = ("goal", "uniform")
PRIOR_LENGTH = 0.1  # m: the prior's distance unit


def with_prior(costs: np.ndarray, thetas: np.ndarray, anchor: np.ndarray, weight: float, scale: float) -> np.ndarray:
    """``costs`` (N,) plus the goal image's prior: ``weight * scale`` per PRIOR_LENGTH^2 of squared
    distance of the candidates' first ``len(anchor)`` parameters (m) from ``anchor``."""
    distance = (((thetas[:, : len(anchor)] - anchor) / PRIOR_LENGTH) ** 2).sum(1)
    return costs + weight * scale * distance


def medoid(points: np.ndarray, at_most: int = 400) -> np.ndarray:
    """The point (of an evenly spaced subset of at most ``at_most``) nearest to all others in sum."""
    subset = points[:: max(1, len(points) // at_most)]
    return subset[np.argmin(np.linalg.norm(subset[:, None] - subset[None], axis=-1).sum(1))]


class SemanticPlanner:
    def __init__(self, imagination: Imagination, cost: Callable[[torch.Tensor], torch.Tensor],
                 cfg: SemanticPlannerConfig = SemanticPlannerConfig(), sampler: SamplerConfig = SamplerConfig(),
                 goal_image: np.ndarray | None = None, proposal_cfg: ProposalConfig = ProposalConfig()):
        if cfg.proposals not in PROPOSALS:
            raise ValueError(f"--proposals must be one of {PROPOSALS}, got {cfg.proposals!r}")
        self.imagination, self.cost, self.cfg, self.sampler = imagination, cost, cfg, sampler
        self.goal_image, self.proposal_cfg = goal_image, proposal_cfg

    def read_goal(self, env: PandaHeapEnv, points: np.ndarray, frame: np.ndarray) -> Proposals | None:
        """What the goal image proposes from the current ``frame``; None for uniform draws."""
        if self.cfg.proposals == "uniform" or self.goal_image is None:
            return None
        return propose(env, points, frame, self.goal_image, self.proposal_cfg)

    @staticmethod
    def draw_grasps(points: np.ndarray, proposals: Proposals | None, n: int, rng: np.random.Generator) -> np.ndarray:
        """First-iteration grasp xy (n, 2): proposed heap points, else any of ``points``."""
        pool = proposals.grasp_points if proposals is not None and len(proposals.grasp_points) else points
        return pool[rng.integers(len(pool), size=n), :2]

    @staticmethod
    def draw_targets(env: PandaHeapEnv, proposals: Proposals | None, n: int, rng: np.random.Generator) -> np.ndarray:
        """First-iteration target xy (n, 2): proposed targets, else uniform over the workspace."""
        low, high = env.workspace_low[:2], env.workspace_high[:2]
        if proposals is None or not len(proposals.target_points):
            return rng.uniform(low, high, (n, 2))
        return np.clip(proposals.target_points[rng.integers(len(proposals.target_points), size=n), :2], low, high)

    @staticmethod
    def central_theta(env: PandaHeapEnv, points: np.ndarray, proposals: Proposals) -> np.ndarray:
        """Parameters (gx, gy, tx, ty, dyaw) of the proposals' centre: the medoid of the grasp
        proposals (else of the heap) and of the target proposals (else the workspace centre)."""
        grasps = proposals.grasp_points if len(proposals.grasp_points) else points
        target = medoid(proposals.target_points[:, :2]) if len(proposals.target_points) else \
            np.mean([env.workspace_low[:2], env.workspace_high[:2]], axis=0)
        return np.array([*medoid(grasps[:, :2]), *target, 0.0])

    def first_thetas(self, env: PandaHeapEnv, points: np.ndarray, proposals: Proposals | None,
                     rng: np.random.Generator) -> np.ndarray:
        """The first iteration's candidates (candidates, 5): drawn grasps, targets and yaw
        offsets, the proposals' centre first (the no-model baseline's choice)."""
        n = self.cfg.candidates
        thetas = np.column_stack([self.draw_grasps(points, proposals, n, rng), self.draw_targets(env, proposals, n, rng),
                                  rng.normal(0.0, self.cfg.yaw_std, n)])
        if proposals is not None:
            thetas[0] = self.central_theta(env, points, proposals)
        return thetas

    def central_proposal(self, env: PandaHeapEnv, frame: np.ndarray) -> SemanticPlan | None:
        """The goal image's most central proposal, unpredicted (the no-model baseline); None
        when the heap looks empty."""
        started = time.perf_counter()
        points = heap_points(env, self.sampler)
        if len(points) == 0:
            return None
        proposals = propose(env, points, frame, self.goal_image, self.proposal_cfg)
        action = self.candidate(env, points, self.central_theta(env, points, proposals))
        return SemanticPlan(action, elementary_movements(env, action), None, float("nan"), 0,
                            time.perf_counter() - started, [])

    def target(self, env: PandaHeapEnv, xy: np.ndarray) -> np.ndarray:
        """The drop point (m) over ``xy``, clipped to the workspace."""
        low, high = env.workspace_low[:2], env.workspace_high[:2]
        return np.array([*np.clip(xy, low, high), env.config.scene.floor_z + self.sampler.drop_height])

    def candidate(self, env: PandaHeapEnv, points: np.ndarray, theta: np.ndarray) -> SemanticAction:
        """The semantic action of parameters ``theta`` (gx, gy, tx, ty, dyaw)."""
        surface = points[np.argmin(np.linalg.norm(points[:, :2] - theta[:2], axis=1))]
        return grasp_at(env, points, surface, self.target(env, theta[2:4]), self.sampler,
                        SEMANTIC_ACTIONS[self.cfg.kind], yaw_offset=float(theta[4]))

    def plan(self, env: PandaHeapEnv, frames: list[np.ndarray], past_actions: list[np.ndarray],
             rng: np.random.Generator, avoid: np.ndarray | None = None) -> SemanticPlan | None:
        """The best semantic action from the current scene, or None when the heap looks empty;
        ``avoid`` (K, 2 or 3; m, world) grasp points that closed on nothing, kept away from."""
        started = time.perf_counter()
        cfg = self.cfg
        points = heap_points(env, self.sampler)
        if avoid is not None and len(avoid):
            near = np.linalg.norm(points[:, None, :2] - np.asarray(avoid)[None, :, :2], axis=-1).min(1)
            points = points[near > cfg.empty_grasp_radius]
        if len(points) == 0:
            return None
        proposals = self.read_goal(env, points, frames[-1])
        thetas = self.first_thetas(env, points, proposals, rng)
        # The proposals' centre (grasp and target xy), which the goal image's prior keeps candidates near.
        anchor = thetas[0, :4].copy() if cfg.prior_weight and proposals is not None else None
        best, best_objective, rollouts, history, scale = None, np.inf, 0, [], None
        scene = env.point_cloud(env.render(depth=True))  # the scene stands still while planning
        for iteration in range(cfg.iterations):
            if iteration:
                thetas = mean + std * rng.standard_normal(thetas.shape)
            actions = [self.candidate(env, points, theta) for theta in thetas]
            movements = [elementary_movements(env, a) for a in actions]
            predicted = self.imagination.rollouts(np.stack(frames), np.stack(past_actions), movement_batch(movements),
                                                  env.ee_state(), grasp_centrings(env, actions, scene))
            costs = objective = self.cost(predicted).numpy()
            if anchor is not None:
                scale = float(np.median(costs)) if scale is None else scale
                objective = with_prior(costs, thetas, anchor, cfg.prior_weight, scale)
            rollouts += len(thetas)
            order = np.argsort(objective)
            elites = thetas[order[: cfg.elites]]
            mean, std = elites.mean(0), elites.std(0) + 1e-4
            i = order[0]
            if objective[i] < best_objective:
                best_objective = float(objective[i])
                best = SemanticPlan(actions[i], movements[i], predicted[i, 0, : len(movements[i])],
                                    float(costs[i]), 0, 0.0, [])
            history.append(best_objective)
        best.rollouts, best.seconds, best.costs_per_iteration = rollouts, time.perf_counter() - started, history
        return best

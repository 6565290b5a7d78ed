"""Closed-loop visual MPC in the simulator: imagine with the model, act, observe, replan.

``cem`` and ``icem`` plan ``plan_actions`` actions, each repeated ``repeat`` steps (the
horizon), execute the first step and replan; ``semantic`` plans one grasp-and-move and
executes its movements, then plans the next from what still differs while the step budget
lasts, some of the image still differs from the goal (``done_fraction``), the observed
cost keeps falling (``action_patience``) and, after the first action, the model predicts
the next plan to end clearly nearer the goal than the scene is now (``predicted_gain_ratio``:
a further regrasp more often undoes a reached goal than improves it). An action whose fingers
closed on nothing (their opening at the end of the carry, as a real gripper reports it) has
changed nothing to protect: the stop waits for an action that held something, and later plans
grasp away from where the fingers closed empty. The comparison is
with the observed frame, not with the model's prediction of staying still: a still
prediction drifts less than a moving one, so that test vetoed the best plan of 3 of 10
tasks (benchmarks.cost_ranking's). Two baselines use no model:
``proposals`` executes the goal image's most central proposal (see
:mod:`planner.proposals`), ``random`` acts from the planners' initial action distribution.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch

from collect.hierarchy import Movement, perform
from planner.cost import goal_cost
from planner.goals import start_episode
from planner.optim import ICEM, CEMConfig, ICEMConfig, cem
from planner.predictor import Imagination, check_model_camera
from planner.proposals import difference_mask
from planner.semantic import SemanticPlan, SemanticPlanner, SemanticPlannerConfig
from sim.env import PandaHeapEnv
from vpgo.device import resolve_device, resolve_precision
from vpgo.model import CONTEXT_FRAMES

PLANNERS = ("cem", "icem", "semantic", "proposals", "random")
MODEL_FREE = ("proposals", "random")  # baselines that predict nothing
# Finger opening (m) at the end of the carry at or below which the fingers hold nothing: in 1500
# collected episodes every failed grasp read at most 0.04 mm, 99 % of the successful ones more.
EMPTY_GRIP = 1e-4


@dataclass(frozen=True)
class MPCConfig:
    planner: str = "semantic"
    max_steps: int = 135  # environment steps after the still start: room for three grasp-and-moves of ~45
    patience: int = 10  # cem/icem stop when the observed cost has not improved for this many steps
    action_patience: int = 2  # semantic stops when it has not improved for this many actions
    # ... and when fewer pixels differ from the goal than this fraction of those that differed
    # at the start (benchmarks.goal_reached: the fraction separates reached goals better than a count)
    done_fraction: float = 0.4
    # ... or when, after the first action (the start is known to differ from the goal), the best
    # plan's predicted cost is not below this many times the current frame's observed one
    # (semantic with a model; l1 and l2 costs of the last frame, where both score alike; inf:
    # never). 0.8 and 0.9 did best on seeds 1000-1019 and 2000-2039 (16/20 and 31/40; 1: 15 and
    # 31), replayed by benchmarks.stop_rule from recorded runs (docs/results/visual_mpc/stop_rule/).
    predicted_gain_ratio: float = 0.8
    plan_actions: int = 5  # distinct actions per plan ...
    repeat: int = 3  # ... each held this many steps: horizon 15
    cost: str = "l2"
    final_weight: float = 1.0  # the goal shows the end state: score the last predicted frame
    samples: int = 1  # model samples per candidate
    # Latent prior's: 0 predicts its mean, one deterministic future per candidate. It ranked
    # candidates better than one prior sample (Spearman +0.33 vs +0.28 on benchmarks.cost_ranking's)
    # and reached 12/20 against 10/20 in closed loop (docs/results/visual_mpc/).
    temperature: float = 0.0
    precision: str = "auto"  # of the model's predictions: auto | fp32 | bf16 (vpgo.device.resolve_precision)
    device: str = "auto"  # auto | cpu | cuda
    context: int = CONTEXT_FRAMES  # frames a prediction starts from (run_visual_mpc reads the checkpoint's)
    # Initial action spread (dx, dy, dz m; dyaw rad; gripper): Visual Foresight's, scaled to
    # this environment's 3 cm / 0.2 rad step bounds.
    action_std: tuple[float, ...] = (0.02, 0.02, 0.02, np.pi / 18, 1.0)
    cem: CEMConfig = field(default_factory=CEMConfig)
    icem: ICEMConfig = field(default_factory=ICEMConfig)
    semantic: SemanticPlannerConfig = field(default_factory=SemanticPlannerConfig)


@dataclass
class Trajectory:
    """What happened: frames[t] observed, predicted[t] the model's picture of frame t made at
    the last replanning before it (None where nothing was predicted)."""

    frames: list[np.ndarray]
    actions: list[np.ndarray]
    predicted: list[np.ndarray | None]
    costs: list[float]  # observed cost of each frame against the goal
    plan_seconds: list[float] = field(default_factory=list)
    rollouts: list[int] = field(default_factory=list)
    semantic_actions: list[dict] = field(default_factory=list)
    stop_reason: str = ""


def observed_cost(frame: np.ndarray, goal: torch.Tensor, cfg: MPCConfig) -> float:
    """The planner's cost of one real frame (as a one-frame prediction)."""
    image = torch.from_numpy(frame).permute(2, 0, 1).float()[None, None, None] / 255
    return float(goal_cost(image, goal, "l1" if cfg.cost == "l1" else "l2", 1.0))


def _uint8(frame: torch.Tensor) -> np.ndarray:
    return (frame.clamp(0, 1).permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)


class VisualMPC:
    def __init__(self, env: PandaHeapEnv, model, goal_image: np.ndarray, cfg: MPCConfig = MPCConfig(),
                 observe: Callable[[], dict] | None = None):
        """``observe``, if given, is called after each semantic action and what it returns is kept
        with the action (``"observed"``): a benchmark's judge, never read by the planner."""
        if cfg.planner not in PLANNERS:
            raise ValueError(f"--planner must be one of {PLANNERS}, got {cfg.planner!r}")
        comparable = cfg.cost in ("l1", "l2") and cfg.final_weight == 1  # a plan's cost with a frame's
        if not cfg.predicted_gain_ratio > 0:
            raise ValueError(f"--predicted-gain-ratio must be above 0 (inf: never stop on it), "
                             f"got {cfg.predicted_gain_ratio}")
        if cfg.planner == "semantic" and math.isfinite(cfg.predicted_gain_ratio) and not comparable:
            raise ValueError("--predicted-gain-ratio compares the last frame's l1 or l2 cost; got --cost "
                             f"{cfg.cost} with final_weight {cfg.final_weight} (pass --predicted-gain-ratio inf)")
        self.env, self.model, self.cfg, self.observe = env, model, cfg, observe
        self.goal_image = goal_image
        self.goal = torch.from_numpy(goal_image).permute(2, 0, 1).float() / 255
        self.imagination = None
        if model is not None:
            device = resolve_device(cfg.device)
            self.imagination = Imagination(model, cfg.context, cfg.samples, cfg.temperature,
                                           resolve_precision(cfg.precision, device), device)
        self.cost = lambda frames: goal_cost(frames, self.goal, cfg.cost, cfg.final_weight)  # noqa: E731
        bound = env.config.max_translation
        self.high = np.array([bound, bound, bound, env.config.max_rotation, 1.0])
        self.low = -self.high

    def run(self, seed: int) -> Trajectory:
        frames, actions = start_episode(self.env, seed)
        if hasattr(self.model, "cfg"):  # the camera is placed at reset
            check_model_camera(self.model, self.env.camera_intrinsics(*self.model.cfg.image_size),
                               *self.env.camera_pose(), "the model")
        trajectory = Trajectory(frames, actions, [None, None], [observed_cost(f, self.goal, self.cfg) for f in frames])
        rng = np.random.default_rng(seed)
        torch.manual_seed(seed)  # the model's latent samples
        runner = {"cem": self._run_sequence, "icem": self._run_sequence, "semantic": self._run_semantic,
                  "proposals": self._run_semantic, "random": self._run_random}[self.cfg.planner]
        runner(trajectory, rng)
        return trajectory

    def _act(self, trajectory: Trajectory, action: np.ndarray, predicted: np.ndarray | None) -> None:
        frame = self.env.step(action).observation["rgb"]
        trajectory.frames.append(frame)
        trajectory.actions.append(np.asarray(action, float))
        trajectory.predicted.append(predicted)
        trajectory.costs.append(observed_cost(frame, self.goal, self.cfg))

    def expand(self, plans: np.ndarray) -> np.ndarray:
        return np.repeat(plans, self.cfg.repeat, axis=1)

    def initial_distribution(self) -> tuple[np.ndarray, np.ndarray]:
        """Mean and std (plan_actions, 5) of the cem/icem search: no motion, gripper open."""
        mean = np.zeros((self.cfg.plan_actions, 5))
        mean[:, 4] = -1.0
        return mean, np.broadcast_to(np.asarray(self.cfg.action_std), mean.shape)

    def _run_sequence(self, trajectory: Trajectory, rng: np.random.Generator) -> None:
        cfg = self.cfg
        mean, std = self.initial_distribution()
        icem = ICEM(cfg.icem, mean, std, self.low, self.high, rng) if cfg.planner == "icem" else None
        best_cost, since_best = trajectory.costs[-1], 0
        for _ in range(cfg.max_steps):
            started = time.perf_counter()

            def score(candidates: np.ndarray) -> np.ndarray:
                predicted = self.imagination.rollouts(np.stack(trajectory.frames), np.stack(trajectory.actions),
                                                      self.expand(candidates), self.env.ee_state())
                return self.cost(predicted).numpy()

            result = icem.plan(score) if icem else cem(score, mean, std, self.low, self.high, cfg.cem, rng)
            first = self.expand(result.best[None])[:, :1]
            predicted = self.imagination.rollouts(np.stack(trajectory.frames), np.stack(trajectory.actions), first,
                                                  self.env.ee_state())
            trajectory.plan_seconds.append(time.perf_counter() - started)
            trajectory.rollouts.append(result.rollouts)
            self._act(trajectory, first[0, 0], _uint8(predicted[0, 0, 0]))
            if icem:
                icem.shift()
            if trajectory.costs[-1] < best_cost - 1e-6:
                best_cost, since_best = trajectory.costs[-1], 0
            else:
                since_best += 1
            if since_best >= cfg.patience:
                trajectory.stop_reason = f"observed cost did not improve for {cfg.patience} steps"
                return
        trajectory.stop_reason = "step budget used"

    def _run_semantic(self, trajectory: Trajectory, rng: np.random.Generator) -> None:
        planner = SemanticPlanner(self.imagination, self.cost, self.cfg.semantic, goal_image=self.goal_image)
        best, since_best = trajectory.costs[-1], 0

        def differing_pixels() -> int:
            return int(difference_mask(trajectory.frames[-1], self.goal_image, planner.proposal_cfg).sum())

        differing = at_start = differing_pixels()
        while True:
            if differing == 0 or differing < self.cfg.done_fraction * at_start:
                trajectory.stop_reason = "the scene looks like the goal image"
                return
            if self.cfg.planner == "proposals":
                result = planner.central_proposal(self.env, trajectory.frames[-1])
            else:
                empty = [a["grasp_point"] for a in trajectory.semantic_actions if not a["held"]]
                result = planner.plan(self.env, trajectory.frames, trajectory.actions, rng, avoid=np.array(empty))
            if result is None:
                trajectory.stop_reason = "the heap looks empty"
                return
            ratio, now = self.cfg.predicted_gain_ratio, trajectory.costs[-1]
            last = trajectory.semantic_actions[-1] if trajectory.semantic_actions else None
            if self.cfg.planner == "semantic" and last and last["held"] and result.cost >= ratio * now:
                trajectory.stop_reason = (f"the best plan's predicted cost {result.cost:.5f} is not below {ratio:g} x "
                                          f"the current frame's {now:.5f}")
                return
            if not self._execute_semantic(trajectory, result):
                trajectory.stop_reason = "step budget used"
                return
            differing = differing_pixels()
            trajectory.semantic_actions[-1].update(differing_pixels_after=differing,
                                                   observed_cost_after=trajectory.costs[-1])
            if self.observe is not None:
                trajectory.semantic_actions[-1]["observed"] = self.observe()
            if trajectory.costs[-1] < best - 1e-9:
                best, since_best = trajectory.costs[-1], 0
            else:
                since_best += 1
            if since_best >= self.cfg.action_patience:
                trajectory.stop_reason = f"observed cost did not fall for {since_best} action(s)"
                return

    def _execute_semantic(self, trajectory: Trajectory, result: SemanticPlan) -> bool:
        """Execute one semantic action, its rest extended while the heap moves (as in collection);
        False (having done nothing) when the step budget is short."""
        if len(result.movements) > self.cfg.max_steps - (len(trajectory.actions) - 1):
            return False
        trajectory.plan_seconds.append(result.seconds)
        trajectory.rollouts.append(result.rollouts)
        trajectory.semantic_actions.append({**result.action.to_json(), "predicted_cost": result.cost,
                                            "observed_cost_before": trajectory.costs[-1], "held": True,
                                            "costs_per_iteration": result.costs_per_iteration})
        predicted = [] if result.predicted is None else [_uint8(p) for p in result.predicted]
        first = len(trajectory.actions)

        def act(movement: Movement) -> None:
            k = len(trajectory.actions) - first
            self._act(trajectory, movement.action, predicted[k] if k < len(predicted) else None)
            if movement.action[4] > 0:  # closed: the last such step says whether the fingers hold anything
                trajectory.semantic_actions[-1]["held"] = bool(self.env.ee_state()[4] > EMPTY_GRIP)

        perform(self.env, result.movements, act)
        if result.predicted is not None:
            # How far what happened is from what the plan predicted: the model's surprise at the end state.
            observed = torch.from_numpy(trajectory.frames[-1]).permute(2, 0, 1).float() / 255
            trajectory.semantic_actions[-1]["predicted_final_error"] = float(((result.predicted[-1] - observed) ** 2).mean())
        return True

    def _run_random(self, trajectory: Trajectory, rng: np.random.Generator) -> None:
        for _ in range(self.cfg.max_steps):
            # Drift down to the heap, as the random collection policy does.
            action = np.clip(rng.normal([0, 0, -0.01, 0, 0], self.cfg.action_std), self.low, self.high)
            self._act(trajectory, action, None)
        trajectory.stop_reason = "step budget used"

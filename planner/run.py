"""One visual-MPC run from a goal image to its output folder (what ``run-visual-mpc`` calls)."""

from __future__ import annotations

import warnings
from pathlib import Path

import torch

from planner.goals import SUCCESS_RADIUS, judge, read_goal_image, read_goal_json
from planner.mpc import MODEL_FREE, MPCConfig, VisualMPC
from planner.outputs import summary, write_run
from planner.predictor import check_model_fits
from sim.env import EnvConfig, PandaHeapEnv


def load_planning_model(checkpoint: str | Path | None, device: str | torch.device, image_size, action_dim: int = 5):
    """VP-GO from ``checkpoint`` (default: the shipped model), checked against the environment."""
    from vpgo.checkpoint import model_from_checkpoint, resolve_checkpoint

    path = resolve_checkpoint(checkpoint)
    model = model_from_checkpoint(path).to(device).eval()
    check_model_fits(model, image_size, action_dim, str(path))
    return model, path


def run_visual_mpc(goal: str | Path, out: str | Path, cfg: MPCConfig = MPCConfig(), checkpoint: str | None = None,
                   seed: int | None = None, device: str = "cpu", radius: float = SUCCESS_RADIUS,
                   env_config: EnvConfig | None = None, model=None) -> dict:
    """Plan and act towards ``goal``; writes video.gif, final.png and result.json to ``out``.

    The seed defaults to the goal's own (from its goal.json); success is judged only when
    that sidecar exists and the run used its seed.
    """
    env_config = env_config or EnvConfig()
    goal_image = read_goal_image(goal, env_config.image_size)
    sidecar = read_goal_json(goal)
    seed = seed if seed is not None else (sidecar["seed"] if sidecar else 0)
    source = None
    if model is None and cfg.planner not in MODEL_FREE:
        model, source = load_planning_model(checkpoint, device, env_config.image_size)
    env = PandaHeapEnv(env_config)
    try:
        trajectory = VisualMPC(env, model, goal_image, cfg, device).run(seed)
        success = None
        if sidecar is not None:
            if sidecar["seed"] == seed:
                success = judge(env, sidecar, radius)
            else:
                warnings.warn(f"goal.json was made with seed {sidecar['seed']}, this run used {seed}: "
                              "success is not judged", stacklevel=2)
    finally:
        env.close()
    result = summary(trajectory, cfg.planner, seed, None if source is None else str(source), success)
    paths = write_run(out, trajectory, goal_image, result)
    return {**result, "outputs": {k: str(v) for k, v in paths.items()}}

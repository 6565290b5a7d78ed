"""One visual-MPC run from a goal image to its output folder (what ``run-visual-mpc`` calls)."""

from __future__ import annotations

import warnings
from dataclasses import replace
from pathlib import Path

import torch

from planner.goals import SUCCESS_RADIUS, judge, read_goal_image, read_goal_json
from planner.mpc import MODEL_FREE, MPCConfig, VisualMPC
from planner.outputs import summary, write_run
from planner.predictor import check_model_fits
from sim.env import EnvConfig, PandaHeapEnv
from vpgo.device import resolve_device
from vpgo.model import CONTEXT_FRAMES


def load_planning_model(checkpoint: str | Path | None, device: str, image_size, action_dim: int = 5):
    """VP-GO from ``checkpoint`` (default: the shipped model) on ``device`` (auto | cpu | cuda),
    checked against the environment; also its path and the context it was trained with.
    Channels-last weights: a batch of 32 whole-action rollouts took 2.4-2.6 s instead of 3.3
    on a 2-core AVX2 CPU (docs/results/plan_time.md)."""
    from vpgo.checkpoint import load_checkpoint, model_from_checkpoint, resolve_checkpoint

    path = resolve_checkpoint(checkpoint)
    model = model_from_checkpoint(path).to(resolve_device(device), memory_format=torch.channels_last).eval()
    check_model_fits(model, image_size, action_dim, str(path))
    context = load_checkpoint(path).get("train_config", {}).get("context", CONTEXT_FRAMES)
    return model, path, context


def run_visual_mpc(goal: str | Path, out: str | Path, cfg: MPCConfig = MPCConfig(), checkpoint: str | None = None,
                   seed: int | None = None, radius: float = SUCCESS_RADIUS,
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
        model, source, context = load_planning_model(checkpoint, cfg.device, env_config.image_size)
        cfg = replace(cfg, context=context)
    env = PandaHeapEnv(env_config)
    try:
        mpc = VisualMPC(env, model, goal_image, cfg)
        trajectory = mpc.run(seed)
        success = None
        if sidecar is not None:
            if sidecar["seed"] == seed:
                success = judge(env, sidecar, radius)
            else:
                warnings.warn(f"goal.json was made with seed {sidecar['seed']}, this run used {seed}: "
                              "success is not judged", stacklevel=2)
    finally:
        env.close()
    result = summary(trajectory, cfg.planner, seed, None if source is None else str(source), success,
                     mpc.imagination and mpc.imagination.precision)
    paths = write_run(out, trajectory, goal_image, result)
    return {**result, "outputs": {k: str(v) for k, v in paths.items()}}

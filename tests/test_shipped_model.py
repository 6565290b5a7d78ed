"""The model, goal and sequences that ship with the package (made by scripts/train_default_model.sh)."""

import json
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import torch

from collect.dataset import EpisodeDataset
from planner.goals import action_from_json, judge, run_semantic_action, start_episode
from planner.predictor import Imagination
from sim import PandaHeapEnv
from vpgo.checkpoint import DEFAULT_CHECKPOINT, load_checkpoint, model_from_checkpoint
from vpgo.metrics import psnr

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_shipped_model_is_small_weights_only_and_beats_copy_last_frame():
    assert DEFAULT_CHECKPOINT.stat().st_size <= 20e6
    payload = load_checkpoint(DEFAULT_CHECKPOINT)
    assert "optimizer" not in payload and payload["model_config"]["width"] == 0.125
    model = model_from_checkpoint(DEFAULT_CHECKPOINT).eval()
    windows = EpisodeDataset([EXAMPLES / "sequences"], "all", 2, 10, stride=6)
    assert len(windows) >= 8
    batch = [windows[i] for i in range(len(windows))]
    images = torch.stack([b["images"] for b in batch])
    actions = torch.stack([b["actions"] for b in batch])
    torch.manual_seed(0)
    predicted = model.predict(images[:, :2], actions, 1)[:, 0]
    future = images[:, 2:]
    ours = psnr(predicted, future).mean().item()
    copy = psnr(images[:, 1:2].expand_as(future), future).mean().item()
    assert ours > copy + 1.0, (ours, copy)


def test_shipped_model_predicts_the_example_goal_from_its_scripted_action():
    goal = json.loads((EXAMPLES / "goal.json").read_text())
    goal_image = iio.imread(EXAMPLES / "goal.png")
    env = PandaHeapEnv()
    frames, actions = start_episode(env, goal["seed"])
    from collect.policies import plan

    movements = np.array([m.action for m in plan(env, action_from_json(goal["action"]))])
    torch.manual_seed(0)
    predicted = Imagination(model_from_checkpoint(DEFAULT_CHECKPOINT)).rollouts(
        np.stack(frames), np.stack(actions), movements[None])[0, 0, -1]
    target = torch.from_numpy(goal_image).permute(2, 0, 1).float() / 255
    start = torch.from_numpy(frames[-1]).permute(2, 0, 1).float() / 255
    assert psnr(predicted, target) > psnr(start, target) + 1.0
    run_semantic_action(env, action_from_json(goal["action"]))  # and the example is reachable
    assert judge(env, goal)["success"]
    env.close()

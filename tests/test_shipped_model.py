"""The model, goal and sequences that ship with the package (made by scripts/train_default_model.sh)."""

import json
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import torch

from collect.dataset import EpisodeDataset
from collect.hierarchy import STILL_ACTION, SemanticAction
from planner.goals import judge, run_semantic_action, start_episode
from sim import PandaHeapEnv
from vpgo.checkpoint import DEFAULT_CHECKPOINT, load_checkpoint, model_from_checkpoint
from vpgo.metrics import psnr

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_shipped_model_is_small_weights_only_and_follows_its_actions():
    assert DEFAULT_CHECKPOINT.stat().st_size <= 20e6
    payload = load_checkpoint(DEFAULT_CHECKPOINT)
    assert "optimizer" not in payload and payload["model_config"]["width"] == 0.125
    model = model_from_checkpoint(DEFAULT_CHECKPOINT).eval()
    windows = EpisodeDataset([EXAMPLES / "sequences"], "all", 2, 43, starts="action")  # whole actions
    assert len(windows) == 4
    images = torch.stack([w["images"] for w in windows])
    actions = torch.stack([w["actions"] for w in windows])
    future = images[:, 2:]

    def score(actions: torch.Tensor) -> float:
        torch.manual_seed(0)
        return psnr(model.predict(images[:, :2], actions, 1)[:, 0], future).mean().item()

    # Its own actions predict the episodes better than another episode's (measured: +1.2 dB).
    ours, shuffled = score(actions), score(actions.roll(1, 0))
    assert ours > shuffled + 0.5, (ours, shuffled)


def test_example_goal_is_reachable_and_recorded_with_the_arm_back_and_the_heap_at_rest():
    goal = json.loads((EXAMPLES / "goal.json").read_text())
    goal_image = iio.imread(EXAMPLES / "goal.png")
    env = PandaHeapEnv()
    start_episode(env, goal["seed"])
    start_tcp = env.ee_state()[:3]
    frames = run_semantic_action(env, SemanticAction.from_json(goal["action"]))
    assert np.array_equal(frames[-1], goal_image) and len(frames) + 1 == goal["steps"]
    np.testing.assert_allclose(env.ee_state()[:3], start_tcp, atol=0.015)  # the arm is back, clear of the box
    before = np.array([s.position for s in env.object_states()])
    env.step(np.array(STILL_ACTION))
    after = np.array([s.position for s in env.object_states()])
    assert np.linalg.norm(after - before, axis=1).max() / env.config.control_period < 0.01  # at rest
    assert judge(env, goal)["success"]
    env.close()

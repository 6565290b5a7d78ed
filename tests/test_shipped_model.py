"""The model, goal and sequences that ship with the package (made by scripts/train_default_model.sh)."""

import json
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest
import torch

from collect.dataset import EpisodeDataset
from collect.hierarchy import STILL_ACTION, SemanticAction
from planner.goals import judge, run_semantic_action, start_episode
from sim import PandaHeapEnv
from vpgo.checkpoint import DEFAULT_CHECKPOINT, load_checkpoint, model_from_checkpoint
from vpgo.metrics import psnr

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@pytest.mark.slow
def test_shipped_model_is_small_weights_only_and_follows_its_actions():
    assert DEFAULT_CHECKPOINT.stat().st_size <= 20e6
    payload = load_checkpoint(DEFAULT_CHECKPOINT)
    assert "optimizer" not in payload and payload["model_config"]["width"] == 0.125
    model = model_from_checkpoint(DEFAULT_CHECKPOINT).eval()
    windows = EpisodeDataset([EXAMPLES / "sequences"], "all", 2, 43, starts="action")  # whole actions
    assert len(windows) == 4
    images = torch.stack([w["images"] for w in windows])
    actions = torch.stack([w["actions"] for w in windows])
    states = torch.stack([w["states"] for w in windows])[:, :2]  # where the gripper is: the carry path reads it
    future = images[:, 2:]

    def score(actions: torch.Tensor) -> float:
        torch.manual_seed(0)
        return psnr(model.predict(images[:, :2], actions, 1, states)[:, 0], future).mean().item()

    # Its own actions predict the episodes better than another episode's, and better than
    # holding the last context frame (measured with stage 5: 23.3 dB against 17.2 and 19.3).
    ours, shuffled = score(actions), score(actions.roll(1, 0))
    copy = psnr(images[:, 1:2].expand_as(future), future).mean().item()
    assert ours > shuffled + 3 and ours > copy + 2, (ours, shuffled, copy)


@pytest.mark.slow
def test_example_goal_is_reachable_and_recorded_with_the_arm_back_and_the_heap_at_rest():
    goal = json.loads((EXAMPLES / "goal.json").read_text())
    goal_image = iio.imread(EXAMPLES / "goal.png")
    env = PandaHeapEnv()
    start_episode(env, goal["seed"])
    start_tcp = env.ee_state()[:3]
    frames = run_semantic_action(env, SemanticAction.from_json(goal["action"]))
    # Another CPU rounds the same physics differently (AMD EPYC against the Intel machine that
    # recorded the goal: 94 pixels differ, 45 dB, and the rest lasts a step longer).
    last, recorded = (torch.from_numpy(np.asarray(f)).permute(2, 0, 1) / 255 for f in (frames[-1], goal_image))
    assert psnr(last, recorded) > 40 and abs(len(frames) + 1 - goal["steps"]) <= 2
    np.testing.assert_allclose(env.ee_state()[:3], start_tcp, atol=0.015)  # the arm is back, clear of the box
    before = np.array([s.position for s in env.object_states()])
    env.step(np.array(STILL_ACTION))
    after = np.array([s.position for s in env.object_states()])
    assert np.linalg.norm(after - before, axis=1).max() / env.config.control_period < 0.01  # at rest
    assert judge(env, goal)["success"]
    env.close()


def test_shipped_model_predicts_the_example_goal_better_than_no_change():
    """The scripted action's predicted last frame is closer to the goal image than the start frame
    (measured with the shipped paste model: 23.8 dB against 23.2; stage 5 23.9, stage 4 24.3; average of
    4 samples; without the centring the planner gives it, 23.65)."""
    from collect.hierarchy import elementary_movements
    from planner.predictor import Imagination
    from planner.semantic import grasp_centrings, movement_batch
    from vpgo.device import resolve_precision
    from vpgo.model import CONTEXT_FRAMES

    goal = json.loads((EXAMPLES / "goal.json").read_text())
    goal_image = torch.from_numpy(iio.imread(EXAMPLES / "goal.png")).permute(2, 0, 1).float()[None] / 255
    env = PandaHeapEnv()
    frames, actions = start_episode(env, goal["seed"])
    action = SemanticAction.from_json(goal["action"])
    movements = elementary_movements(env, action)
    tcp, centring = env.ee_state(), grasp_centrings(env, [action])
    env.close()
    torch.manual_seed(0)
    imagination = Imagination(model_from_checkpoint(DEFAULT_CHECKPOINT).eval(), CONTEXT_FRAMES, 4, 1.0,
                              resolve_precision("fp32", "cpu"), torch.device("cpu"))
    final = imagination.rollouts(np.stack(frames), np.stack(actions), movement_batch([movements]), tcp,
                                 centring)[0, :, -1]
    start = torch.from_numpy(frames[-1]).permute(2, 0, 1).float()[None] / 255
    predicted, unchanged = psnr(final, goal_image.expand_as(final)).mean().item(), psnr(start, goal_image).item()
    assert predicted > unchanged + 0.5, (predicted, unchanged)

import numpy as np
import pytest

from collect.hierarchy import GRASP_AND_HOLD, SemanticAction
from collect.hierarchy import elementary_movements
from sim import PandaHeapEnv
from sim.scripted import actions_to, closing_yaw, width_across

FREE_SPACE_TARGETS = [
    (0.45, -0.10, 0.25, 0.0), (0.60, 0.12, 0.20, 0.6), (0.52, 0.0, 0.30, -0.8),
    (0.40, 0.14, 0.18, 1.2), (0.62, -0.14, 0.24, -1.3),
]


@pytest.mark.slow
def test_ik_tracks_free_space_targets_within_5mm():
    env = PandaHeapEnv()
    env.reset(seed=0)
    cfg = env.config
    for target in FREE_SPACE_TARGETS:
        for action in actions_to(env.target, target, cfg.max_translation, cfg.max_rotation, -1.0):
            env.step(action)
        for _ in range(3):  # the arm settles on the last joint target
            state = env.step(np.array([0, 0, 0, 0, -1.0])).observation["ee_state"]
        assert np.linalg.norm(state[:3] - np.array(target[:3])) < 5e-3, (target, state)
        assert abs(state[3] - target[3]) < 0.02


def test_closing_yaw_is_across_the_narrow_side():
    rng = np.random.default_rng(0)
    points = rng.uniform([-0.05, -0.01, 0], [0.05, 0.01, 0.02], size=(200, 3))
    yaw = closing_yaw(points)
    assert np.isclose(abs(yaw), np.pi / 2, atol=0.05)
    assert width_across(points, yaw) < 0.021


@pytest.mark.slow
def test_scripted_grasp_lifts_the_highest_soft_object_in_8_of_10_seeds():
    env = PandaHeapEnv()
    successes = []
    for seed in range(10):
        env.reset(seed=seed)
        target = max((o for o in env.object_states() if o.soft), key=lambda o: o.position[2])
        yaw = closing_yaw(target.vertices)
        grasp = SemanticAction(grasp_point=target.position, yaw=yaw, target_point=target.position,
                               opening=width_across(target.vertices, yaw) + 0.025, approach_height=0.15,
                               kind=GRASP_AND_HOLD)
        held = []
        for movement in elementary_movements(env, grasp):
            env.step(movement.action)
            if movement.element == "hold":  # 10 steps of 0.1 s
                held.append({o.name: o.position[2] for o in env.object_states()}[target.name])
        assert len(held) == 10
        successes.append(min(held) - target.position[2] >= 0.10)
    assert sum(successes) >= 8, successes

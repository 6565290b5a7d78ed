import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sim import EnvConfig, PandaHeapEnv, PhysicsError, SceneConfig
from sim.heap import HeapConfig
from sim.scripted import actions_to

ACTIONS = np.random.default_rng(7).uniform(-1, 1, size=(6, 5)) * [0.03, 0.03, 0.03, 0.2, 1]


def rollout(seed: int) -> tuple[np.ndarray, np.ndarray]:
    env = PandaHeapEnv()
    steps = [env.reset(seed=seed)] + [env.step(a) for a in ACTIONS]
    return (np.stack([s.observation["rgb"] for s in steps]),
            np.stack([s.observation["depth"] for s in steps]))


@pytest.mark.slow
def test_same_seed_and_actions_give_identical_images():
    rgb, depth = rollout(3)
    rgb_again, depth_again = rollout(3)
    assert np.array_equal(rgb, rgb_again) and np.array_equal(depth, depth_again)
    other, _ = rollout(4)
    assert not np.array_equal(rgb, other)


@pytest.mark.slow
def test_images_are_identical_across_processes():
    code = ("import sys; from tests.test_env import rollout; "
            "rgb, depth = rollout(3); sys.stdout.buffer.write(rgb.tobytes() + depth.tobytes())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, check=True,
                         cwd=Path(__file__).resolve().parents[1]).stdout
    rgb, depth = rollout(3)
    assert out == rgb.tobytes() + depth.tobytes()


def test_observations_match_specs():
    env = PandaHeapEnv()
    step = env.reset(seed=1)
    for name, spec in env.observation_spec().items():
        spec.validate(step.observation[name])
    assert step.first()
    assert env.step(np.zeros(5)).mid()


def test_reset_settles_every_object_inside_the_box():
    env = PandaHeapEnv()
    scene = env.config.scene
    low = np.array(scene.box_center) - np.array(scene.box_inner) / 2
    high = np.array(scene.box_center) + np.array(scene.box_inner) / 2
    for seed in range(4):
        env.reset(seed=seed)
        soft = sum(spec.soft for spec in env.objects)
        assert scene.heap.soft_count[0] <= soft <= scene.heap.soft_count[1]
        for state in env.object_states():
            assert np.all(state.position[:2] > low) and np.all(state.position[:2] < high), state
            assert scene.floor_z < state.position[2] < scene.floor_z + scene.box_wall_height, state
        assert np.abs(env.data.qvel).max() < 0.5  # settled, not still falling


def test_heap_is_randomised_by_seed():
    env = PandaHeapEnv()
    layouts = []
    for seed in range(3):
        env.reset(seed=seed)
        layouts.append([(s.shape, tuple(np.round(s.rgba, 3))) for s in env.objects])
    assert layouts[0] != layouts[1] != layouts[2]


def test_point_cloud_of_an_empty_box_lies_on_its_floor():
    empty = SceneConfig(heap=HeapConfig(soft_count=(0, 0), rigid_count=(0, 0)))
    env = PandaHeapEnv(EnvConfig(scene=empty))
    env.reset(seed=0)
    depth = env.render(240, 320, depth=True)
    points = env.point_cloud(depth)
    centre, half = np.array(empty.box_center), np.array(empty.box_inner) / 2 - 0.02
    inside = np.all(np.abs(points[:, :2] - centre) < half, axis=1)
    # The gripper hangs over the box; everything else seen inside the walls is floor.
    below_gripper = points[inside][:, 2] < empty.floor_z + 0.05
    assert below_gripper.sum() > 5000
    np.testing.assert_allclose(points[inside][below_gripper][:, 2], empty.floor_z, atol=2e-3)


def test_point_cloud_of_the_heap_reaches_the_objects_tops():
    env = PandaHeapEnv()
    env.reset(seed=2)
    points = env.point_cloud(env.render(240, 320, depth=True))
    scene = env.config.scene
    centre, half = np.array(scene.box_center), np.array(scene.box_inner) / 2
    inside = points[np.all(np.abs(points[:, :2] - centre) < half, axis=1)]
    heap = inside[inside[:, 2] < scene.floor_z + scene.box_wall_height]
    assert heap[:, 2].min() > scene.floor_z - 3e-3  # nothing below the floor
    for state in env.object_states():
        near = np.linalg.norm(heap[:, :2] - state.position[:2], axis=1) < 0.01
        assert near.any() and heap[near, 2].max() > state.position[2], state.name


@pytest.mark.parametrize("bad", [np.zeros(4), np.zeros((1, 5)), [0, 0, np.nan, 0, 0],
                                 [np.inf, 0, 0, 0, 0], "abc"])
def test_bad_actions_raise_and_leave_the_env_usable(bad):
    env = PandaHeapEnv()
    env.reset(seed=0)
    before = env.data.qpos.copy()
    with pytest.raises(ValueError, match="action"):
        env.step(bad)
    assert np.array_equal(env.data.qpos, before)
    assert env.step(np.zeros(5)).mid()


def test_physics_blow_up_is_reported_not_rendered():
    env = PandaHeapEnv()
    env.reset(seed=0)
    env.data.qvel[:] = np.nan
    with pytest.raises(PhysicsError, match="physics"):
        env.step(np.zeros(5))
    assert env.step(np.zeros(5)).first()  # the next step starts a fresh episode


def test_targets_are_clipped_to_the_workspace():
    env = PandaHeapEnv()
    env.reset(seed=0)
    for _ in range(15):
        step = env.step([0.1, 0.1, -0.1, 1.0, 0.0])
    assert np.all(env.target >= env.workspace_low) and np.all(env.target <= env.workspace_high)
    assert np.allclose(env.target[[0, 1, 3]], env.workspace_high[[0, 1, 3]])
    assert step.observation["ee_state"][2] > env.config.scene.floor_z


def test_time_limit_truncates():
    env = PandaHeapEnv(EnvConfig(time_limit=2))
    env.reset(seed=0)
    assert env.step(np.zeros(5)).mid()
    last = env.step(np.zeros(5))
    assert last.last() and last.discount == 1.0


def test_larger_renders_and_intrinsics():
    env = PandaHeapEnv()
    env.reset(seed=0)
    assert env.render(96, 128).shape == (96, 128, 3)
    k = env.camera_intrinsics(96, 128)
    assert k.width == 128 and np.isclose(k.fy, 48 / np.tan(np.deg2rad(env.config.scene.camera_fovy) / 2))


def test_actions_to_respects_step_bounds():
    steps = actions_to([0, 0, 0, 0], [0.1, -0.05, 0.0, 0.5], 0.03, 0.2, 1.0)
    moves = np.array(steps)
    assert np.all(np.abs(moves[:, :3]) <= 0.03 + 1e-12) and np.all(np.abs(moves[:, 3]) <= 0.2 + 1e-12)
    np.testing.assert_allclose(moves[:, :4].sum(axis=0), [0.1, -0.05, 0.0, 0.5])


def test_camera_projection_inverts_back_projection():
    from sim.camera import pixel_points, pixels_to_plane, project_points

    env = PandaHeapEnv()
    env.reset(seed=0)
    intrinsics, pose = env.camera_intrinsics(48, 64), env.camera_pose()
    depth = env.render(48, 64, depth=True)
    points = pixel_points(depth, intrinsics, *pose)  # (48, 64, 3)
    v, u = np.indices(depth.shape)
    np.testing.assert_allclose(project_points(points.reshape(-1, 3), intrinsics, *pose),
                               np.column_stack([u.ravel() + 0.5, v.ravel() + 0.5]), atol=1e-6)
    on_plane = pixels_to_plane(np.argwhere(np.ones_like(depth, bool)), intrinsics, *pose, height=0.1)
    assert np.allclose(on_plane[:, 2], 0.1)
    np.testing.assert_allclose(project_points(on_plane, intrinsics, *pose),
                               np.column_stack([u.ravel() + 0.5, v.ravel() + 0.5]), atol=1e-6)
    env.close()

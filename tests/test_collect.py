import hashlib
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from collect.episode import ELEMENT_VOCABULARY
from collect.episode_file import read_episode
from collect.grasp_sampler import SamplerConfig, heap_points, object_at, sample_grasp
from collect.hierarchy import (GRASP_AND_MOVE, OPEN, Element, SemanticAction, SemanticActionType,
                               decompose)
from collect.policies import RandomPolicyConfig, random_episode
from collect.runner import CollectConfig, collect, episode_seed, remove_partial_files, shard_indices
from sim import EnvConfig, PandaHeapEnv, SceneConfig
from sim.heap import HeapConfig
from sim.scripted import gripper_command

LOW = np.array([0.37, -0.17, 0.018, -np.pi / 2])
HIGH = np.array([0.67, 0.17, 0.33, np.pi / 2])
START = np.array([0.52, 0.0, 0.23, 0.0])


def grasp_action(**changes) -> SemanticAction:
    params = dict(grasp_point=np.array([0.45, 0.05, 0.03]), yaw=0.6, target_point=np.array([0.6, -0.1, 0.07]),
                  opening=0.05)
    return SemanticAction(**{**params, **changes})


def test_grasp_and_move_decomposes_into_labelled_bounded_steps():
    movements, end = decompose(grasp_action(), START, LOW, HIGH, 0.03, 0.2, 0.08)
    names = [m.element for m in movements]
    assert list(dict.fromkeys(names)) == ["approach", "grasp", "lift", "move", "lower", "drop", "retreat", "rest"]
    assert 40 <= len(movements) <= 46
    for element in GRASP_AND_MOVE.element_names:
        indices = [m.movement_index for m in movements if m.element == element]
        assert indices == list(range(len(indices)))
    actions = np.array([m.action for m in movements])
    assert np.all(np.abs(actions[:, :3]) <= 0.03 + 1e-12) and np.all(np.abs(actions[:, 3]) <= 0.2 + 1e-12)
    np.testing.assert_allclose(START + actions[:, :4].sum(axis=0), end, atol=1e-12)
    dropped = max(i for i, n in enumerate(names) if n == "drop") + 1
    moved = max(i for i, n in enumerate(names) if n == "move") + 1
    np.testing.assert_allclose(START + actions[:moved, :4].sum(axis=0), [0.6, -0.1, 0.17, 0.6], atol=1e-12)  # above
    np.testing.assert_allclose(START + actions[:dropped, :4].sum(axis=0), [0.6, -0.1, 0.07, 0.6], atol=1e-12)  # at it
    np.testing.assert_allclose(end, START)  # retreated to where it started, yaw included
    assert [m.until_rest for m in movements] == [n == "rest" for n in names]
    by_element = {e: actions[[i for i, n in enumerate(names) if n == e], 4] for e in set(names)}
    assert np.allclose(by_element["approach"], gripper_command(0.05, 0.08))
    assert by_element["grasp"][-1] == 1.0 and np.all(by_element["move"] == 1.0) and np.all(by_element["lower"] == 1.0)
    assert np.all(by_element["drop"] == -1.0) and np.all(by_element["retreat"] == -1.0)
    # The grasp waypoint is reached exactly at the end of the descent.
    descent = sum(1 for m in movements if m.element in ("approach", "grasp") and m.action[4] < 1)
    np.testing.assert_allclose((START + actions[:descent, :4].sum(axis=0))[:3], [0.45, 0.05, 0.03])


def test_far_waypoints_take_more_movements_than_nominal():
    far = grasp_action(grasp_point=np.array([0.38, 0.16, 0.03]))
    movements, _ = decompose(far, np.array([0.66, -0.16, 0.3, -1.5]), LOW, HIGH, 0.03, 0.2, 0.08)
    approach = [m for m in movements if m.element == "approach"]
    assert len(approach) > 7
    assert np.all(np.abs(np.array([m.action for m in approach])[:, :3]) <= 0.03 + 1e-12)


def test_new_semantic_actions_are_new_tables():
    push = SemanticActionType("push", (
        Element("approach", "grasp", "above", OPEN, movements=4),
        Element("descend", "grasp", "at", OPEN, movements=3),
        Element("sweep", "target", "at", OPEN, movements=5, dwell=1),
    ))
    movements, end = decompose(grasp_action(kind=push), START, LOW, HIGH, 0.03, 0.2, 0.08)
    assert [m.element for m in movements].count("sweep") == 6
    np.testing.assert_allclose(end[:3], [0.6, -0.1, 0.07])


def test_sampled_grasp_points_lie_on_the_heap():
    env = PandaHeapEnv()
    cfg = SamplerConfig()
    rng = np.random.default_rng(0)
    hits = 0
    for seed in range(3):
        env.reset(seed=seed)
        scene = env.config.scene
        for _ in range(10):
            action = sample_grasp(env, rng, cfg)
            surface = action.grasp_point + [0, 0, cfg.grasp_depth]
            assert np.all(np.abs(surface[:2] - scene.box_center) < np.array(scene.box_inner) / 2)
            assert surface[2] > scene.floor_z + cfg.floor_clearance
            hits += object_at(env, surface) is not None
            assert np.all(action.target_point[:2] >= env.workspace_low[:2])
            assert 0 < action.opening <= 0.08
    assert hits >= 28  # grasps in empty areas are rare


def test_sampler_finds_nothing_in_an_empty_box():
    empty = SceneConfig(heap=HeapConfig(soft_count=(0, 0), rigid_count=(0, 0)))
    env = PandaHeapEnv(EnvConfig(scene=empty))
    env.reset(seed=0)
    assert len(heap_points(env, SamplerConfig())) == 0
    assert sample_grasp(env, np.random.default_rng(0)) is None


def test_random_policy_explores_with_the_autograsp_reflex():
    env = PandaHeapEnv()
    cfg = RandomPolicyConfig(steps=14, z_drift=-0.03)
    episode = random_episode(env, seed=0, cfg=cfg)
    assert episode.length == 16 and episode.policy == "random"
    assert episode.element_index[0] == ELEMENT_VOCABULARY.index("still")
    assert set(episode.element_index[1:]) == {ELEMENT_VOCABULARY.index("random")}
    heights = episode.states[1:-1, 2] + episode.actions[1:, 2] - env.config.scene.floor_z
    closed = episode.actions[1:, 4] == 1.0
    assert closed.any() and np.all(closed[heights < cfg.close_below])


def file_digests(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.glob("episode_*.hdf5"))}


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("reference")
    collect(CollectConfig(n=3, out=out, workers=2, seed=5), progress=False)
    return out


@pytest.mark.slow
def test_parallel_collection_writes_valid_episodes(reference):
    summary = json.loads((reference / "summary.json").read_text())
    assert summary["episodes"] == 3 and summary["grasp_attempts"] == 3
    assert set(summary["frames_per_element"]) == {"still", *GRASP_AND_MOVE.element_names}
    for i, path in enumerate(sorted(reference.glob("episode_*.hdf5"))):
        episode = read_episode(path)
        assert episode.seed == episode_seed(5, i)
        assert episode.rgb.shape[1:] == (48, 64, 3) and episode.rgb.dtype == np.uint8
        assert episode.actions.shape == (episode.length - 1, 5)
        assert episode.depth.shape == episode.rgb.shape[:3]
        assert episode.object_positions.shape == (episode.length, len(episode.object_names), 3)
        assert len(episode.grasps) == 1


@pytest.mark.slow
def test_shards_are_disjoint_and_combine_into_the_unsharded_run(reference, tmp_path):
    assert sorted(shard_indices(3, (0, 2)) + shard_indices(3, (1, 2))) == [0, 1, 2]
    for k in range(2):
        collect(CollectConfig(n=3, out=tmp_path, workers=1, seed=5, shard=(k, 2)), progress=False)
    assert file_digests(tmp_path) == file_digests(reference)
    assert (tmp_path / "summary_shard1of2.json").exists()


@pytest.mark.slow
def test_killed_collection_resumes_to_identical_files(reference, tmp_path):
    code = ("from collect.cli import collect_main; "
            f"collect_main(['--n', '3', '--out', {str(tmp_path)!r}, '--workers', '1', '--seed', '5', '--quiet'])")
    process = subprocess.Popen([sys.executable, "-c", code])
    deadline = time.time() + 120
    while not (tmp_path / "episode_000000.hdf5").exists() and time.time() < deadline:
        time.sleep(0.05)
    process.kill()
    process.wait()
    partial = file_digests(tmp_path)
    assert 1 <= len(partial) < 3
    for name, digest in partial.items():  # whatever is visible under an episode's name is complete
        assert digest == file_digests(reference)[name]
    collect(CollectConfig(n=3, out=tmp_path, workers=1, seed=5), progress=False)
    assert file_digests(tmp_path) == file_digests(reference)
    assert not list(tmp_path.glob(".episode_*"))


@pytest.mark.slow
def test_sigterm_stops_parallel_collection_with_one_line(reference, tmp_path):
    import signal

    script = Path(sys.executable).with_name("collect-episodes")
    process = subprocess.Popen([str(script), "--n", "8", "--out", str(tmp_path), "--workers", "2", "--seed", "5",
                                "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while not list(tmp_path.glob("episode_*.hdf5")) and time.time() < deadline:  # workers busy, work left
        time.sleep(0.05)
    process.send_signal(signal.SIGTERM)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 1 and "Traceback" not in stderr, stderr[-2000:]
    assert stderr.strip().splitlines()[-1].startswith("collect-episodes: stopped by SIGTERM;")
    written, expected = file_digests(tmp_path), file_digests(reference)
    assert 1 <= len(written) < 8
    assert all(digest == expected[name] for name, digest in written.items() if name in expected)


@pytest.mark.parametrize("argv, message", [
    (["--n", "2", "--out", "x", "--shard", "2/2"], "shard"),
    (["--n", "2", "--out", "x", "--image-size", "48"], "HxW"),
    (["--n", "0", "--out", "x"], "--n"),
])
def test_collect_cli_rejects_bad_flags(argv, message, capsys):
    from collect.cli import collect_main

    with pytest.raises(SystemExit):
        collect_main(argv)
    assert message in capsys.readouterr().err


def test_a_shard_leaves_other_shards_partial_files_alone(tmp_path):
    other = tmp_path / ".episode_000001.hdf5.abc.tmp"
    mine = tmp_path / ".episode_000002.hdf5.def.tmp"
    other.write_bytes(b"being written by shard 1/2")
    mine.write_bytes(b"left by a killed run of shard 0/2")
    remove_partial_files(tmp_path, shard_indices(4, (0, 2)))
    assert other.exists() and not mine.exists()


@pytest.mark.slow
def test_several_semantic_actions_in_one_episode():
    from collect.policies import grasp_episode

    episode = grasp_episode(PandaHeapEnv(), seed=3, actions_per_episode=2)
    assert len(episode.grasps) == 2
    assert set(episode.semantic_index) == {-1, 0, 1}  # -1: the still start
    assert list(episode.semantic_index) == sorted(episode.semantic_index)


def test_episodes_start_still_and_end_retreated_with_the_heap_at_rest(reference):
    from collect.hierarchy import MAX_REST_EXTENSION, REST_SPEED, STILL_STEPS

    for path in sorted(reference.glob("episode_*.hdf5")):
        episode = read_episode(path)
        names = [ELEMENT_VOCABULARY[i] for i in episode.element_index]
        assert names[:STILL_STEPS] == ["still"] * STILL_STEPS and list(episode.semantic_index[:STILL_STEPS]) == [-1]
        assert np.all(episode.actions[:STILL_STEPS, :4] == 0)
        order = list(dict.fromkeys(names[STILL_STEPS:]))
        assert order == list(GRASP_AND_MOVE.element_names) and order[-2:] == ["retreat", "rest"]
        # Back at the start pose (the commanded pose is reached within 1.5 cm), clear of the box.
        np.testing.assert_allclose(episode.states[-1, :3], episode.states[0, :3], atol=0.015)
        rest = names.count("rest")
        speed = np.linalg.norm(np.diff(episode.object_positions[-2:], axis=0), axis=-1).max() / 0.1
        assert speed < REST_SPEED or rest == 3 + MAX_REST_EXTENSION


def test_segmentation_is_stored_and_follows_the_carried_object(reference):
    """The mask of a carried object moves with it, and its pixels project where the object is."""
    checked = 0
    for path in sorted(reference.glob("episode_*.hdf5")):
        episode = read_episode(path)
        grasp = episode.grasps[0]
        assert episode.segmentation.shape == episode.rgb.shape[:3] and episode.segmentation.dtype == np.uint8
        assert episode.segmentation.max() <= len(episode.object_names)
        if not grasp.success:
            continue
        k = episode.object_names.index(grasp.object)
        names = [ELEMENT_VOCABULARY[i] for i in episode.element_index]
        carried = names.index("drop")  # frame after the last move: the object hangs at the target
        masks = episode.segmentation == k + 1
        centroids = []
        for t in (0, carried):
            v, u = np.nonzero(masks[t])
            assert len(v) >= 5
            centroids.append(np.array([u.mean(), v.mean()]))
            # The object's true centre, projected with the stored camera, falls on its mask.
            world_to_camera = np.linalg.inv(episode.camera_extrinsics)
            x, y, z = world_to_camera[:3, :3] @ episode.object_positions[t, k] + world_to_camera[:3, 3]
            fx, cx, cy = episode.camera_intrinsics[0, 0], episode.camera_intrinsics[0, 2], episode.camera_intrinsics[1, 2]
            pixel = np.array([cx + fx * x / -z, cy - fx * y / -z])
            assert np.linalg.norm(pixel - centroids[-1]) < 4.0, (pixel, centroids[-1])
        moved = np.linalg.norm(episode.object_positions[carried, k, :2] - episode.object_positions[0, k, :2])
        assert moved > 0.05 and np.linalg.norm(centroids[1] - centroids[0]) > 3.0
        checked += 1
    assert checked >= 1


@pytest.mark.slow
def test_jpeg_episode_files_read_back(episode_dir, tmp_path):
    from collect.dataset import EpisodeDataset
    from collect.episode_file import write_episode

    original = read_episode(next(episode_dir.glob("*.hdf5")))
    path = write_episode(tmp_path / "episode_000000.hdf5", original, encoding="jpeg")
    back = read_episode(path)
    assert np.abs(back.rgb.astype(int) - original.rgb).mean() < 6  # lossy, same pictures
    assert np.array_equal(back.actions, original.actions)
    assert len(EpisodeDataset([tmp_path], split="all")) == original.length - 11


def test_recorded_paths_are_relative_to_the_repository_inside_it(tmp_path):
    from collect.files import REPOSITORY, recorded_path

    assert recorded_path(REPOSITORY / "vpgo" / "weights" / "x.pt") == "vpgo/weights/x.pt"
    assert recorded_path(tmp_path / "x.pt") == str(tmp_path / "x.pt") and recorded_path(None) is None

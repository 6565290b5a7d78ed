import shutil
import warnings
from pathlib import Path

import cv2
import h5py
import numpy as np
import pytest
import torch

from collect.dataset import EpisodeDataset, split_of
from collect.episode import ELEMENT_VOCABULARY
from collect.episode_file import EpisodeFileError, read_episode


def robonet_file(path: Path, encoding: str, frames: np.ndarray, adim: int = 4, sdim: int = 5) -> np.ndarray:
    """A trajectory in RoboNet's layout (visual_foresight file_2_hdf5); returns its states."""
    t, h, w, _ = frames.shape
    states = np.random.default_rng(0).uniform(-1, 1, size=(t, sdim))
    with h5py.File(path, "w") as f:
        f["file_version"] = "0.1.0"
        env = f.create_group("env")
        env.attrs["n_cams"] = 1
        env.attrs["cam_encoding"] = encoding
        video = env.create_group("cam0_video")
        video.attrs.update({"shape": (h, w, 3), "T": t, "image_format": "RGB"})
        if encoding == "mp4":
            tmp = path.with_suffix(".mp4")
            writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), 10, (w, h))
            for frame in frames:
                writer.write(frame[..., ::-1])
            writer.release()
            video.create_dataset("frames", data=np.frombuffer(tmp.read_bytes(), dtype=np.uint8))
            tmp.unlink()
        else:
            for i, frame in enumerate(frames):
                video.create_dataset(f"frame{i}", data=cv2.imencode(".jpg", frame[..., ::-1])[1].reshape(-1))
        env.create_dataset("state", data=states)
        f.create_group("policy").create_dataset("actions", data=np.ones((t - 1, adim)))
        f.create_group("misc")
        f.create_group("metadata").attrs.update({"robot": "sawyer", "action_space": "x,y,z,theta"})
    return states


def smooth_frames(t: int, h: int, w: int) -> np.ndarray:
    y, x = np.mgrid[0:h, 0:w]
    return np.stack([np.stack([(x * 255 // w + 10 * i) % 256, y * 255 // h, np.full_like(x, 120)], -1)
                     for i in range(t)]).astype(np.uint8)


def test_windows_follow_the_episode_files(episode_dir):
    dataset = EpisodeDataset([episode_dir], split="all", context=2, horizon=10)
    episodes = [read_episode(p) for p in sorted(episode_dir.glob("*.hdf5"))]
    assert len(dataset) == sum(ep.length - 11 for ep in episodes)
    item = dataset[3]
    assert item["images"].shape == (12, 3, 48, 64) and item["images"].dtype == torch.float32
    assert 0 <= item["images"].min() and item["images"].max() <= 1
    first = episodes[0]
    np.testing.assert_allclose(item["actions"].numpy(), first.actions[3:14], atol=1e-6)
    np.testing.assert_allclose(item["images"].numpy(), first.rgb[3:15].transpose(0, 3, 1, 2) / 255, atol=1e-6)
    assert item["labels"].tolist() == first.element_index[3:14].tolist()
    assert ELEMENT_VOCABULARY[item["labels"][0]] == "approach"


def test_object_masks_cover_the_objects_that_move_in_a_window_and_where_they_arrive(episode_dir):
    dataset = EpisodeDataset([episode_dir], split="all", context=2, horizon=20, object_masks=True)
    episode = read_episode(sorted(episode_dir.glob("*.hdf5"))[0])
    item = dataset[0]
    mask = item["object_mask"]
    assert mask.shape == (22, 48, 64) and mask.dtype == torch.bool
    centres = episode.object_positions[:22]
    moved = np.flatnonzero(np.linalg.norm(centres - centres[1], axis=-1).max(0) > 0.01)
    assert len(moved) >= 1
    expected = np.isin(episode.segmentation[:22], moved + 1) | np.isin(episode.segmentation[1], moved + 1)
    assert np.array_equal(mask.numpy(), expected) and mask[1:].any()
    still = np.setdiff1d(np.arange(len(episode.object_names)), moved) + 1
    assert not mask.numpy()[np.isin(episode.segmentation[:22], still) & ~np.isin(episode.segmentation[1], moved + 1)].any()
    # Where the moved objects are now, without where they left.
    arrived = item["arrived_mask"].numpy()
    assert np.array_equal(arrived, np.isin(episode.segmentation[:22], moved + 1))
    assert (arrived <= mask.numpy()).all() and (mask.numpy() & ~arrived)[-1].any()


def test_an_action_windows_centring_is_read_from_its_grasp_and_the_recorded_depth(episode_dir):
    from collect.episode_file import read_camera
    from collect.grasp_sampler import centring_offset
    from sim.camera import pixel_points
    from sim.scene import SceneConfig

    path = sorted(episode_dir.glob("*.hdf5"))[0]
    actions = EpisodeDataset([path], split="all", context=2, horizon=40, starts="action")
    episode = read_episode(path)
    with h5py.File(path) as f:
        camera = read_camera(f, path, (48, 64))
    last = actions.windows[0][1] + 1  # the last context frame
    grasp = episode.grasps[0]
    points = pixel_points(episode.depth[last], *camera).reshape(-1, 3)
    expected = centring_offset(points, grasp.grasp_point, grasp.yaw, SceneConfig().floor_z)
    assert 0.001 < np.linalg.norm(expected) < 0.06
    np.testing.assert_allclose(actions[0]["centring"].numpy(), expected, atol=1e-6)
    # Windows from any start: only those in which the open gripper closes have a centring.
    anywhere = EpisodeDataset([path], split="all", context=2, horizon=10)
    closed = episode.actions[:, 4] > 0.99
    for i, (_, start) in enumerate(anywhere.windows):
        closes = closed[start + 1: start + 11].any() and not closed[start]
        assert (anywhere[i]["centring"].abs().sum() > 0) == closes, start


def test_cached_windows_equal_uncached_ones(episode_dir):
    plain = EpisodeDataset([episode_dir], split="all", stride=5)
    cached = EpisodeDataset([episode_dir], split="all", stride=5, cache=True)
    for i in range(len(plain)):
        for key in ("images", "actions", "states", "labels", "centring"):
            assert torch.equal(plain[i][key], cached[i][key])


def test_dataloader_workers_read_safely(episode_dir):
    dataset = EpisodeDataset([episode_dir], split="all", stride=4)
    loader = torch.utils.data.DataLoader(dataset, batch_size=4, num_workers=2)
    batches = list(loader)
    assert sum(len(b["images"]) for b in batches) == len(dataset)


def test_split_is_deterministic_and_disjoint():
    names = [f"episode_{i:06d}.hdf5" for i in range(2000)]
    splits = [split_of(n) for n in names]
    assert splits == [split_of(n) for n in names]
    share = {s: splits.count(s) / len(names) for s in ("train", "val", "test")}
    assert 0.87 < share["train"] < 0.93 and 0.03 < share["val"] < 0.07 and 0.03 < share["test"] < 0.07


@pytest.mark.parametrize("encoding", ["mp4", "jpeg"])
def test_reads_robonet_files(tmp_path, encoding):
    frames = smooth_frames(15, 240, 320)
    states = robonet_file(tmp_path / "berkeley_sawyer_traj0.hdf5", encoding, frames)
    dataset = EpisodeDataset([tmp_path], split="all", context=2, horizon=10)
    assert len(dataset) == 15 - 12 + 1
    item = dataset[1]
    assert item["images"].shape == (12, 3, 48, 64)
    expected = np.stack([cv2.resize(f, (64, 48), interpolation=cv2.INTER_AREA) for f in frames[1:13]])
    error = np.abs(item["images"].numpy().transpose(0, 2, 3, 1) * 255 - expected).mean()
    assert error < 8, error  # lossy codecs, same pictures
    assert item["actions"].shape == (11, 5)
    np.testing.assert_allclose(item["actions"][:, 4].numpy(), states[2:13, -1], atol=1e-6)  # gripper from s[t+1]
    assert torch.all(item["labels"] == -1)


def test_the_camera_is_the_episodes_one_at_the_image_size(tmp_path, episode_dir):
    from sim.camera import project_points

    files = sorted(episode_dir.glob("*.hdf5"))
    for path in files:
        shutil.copy(path, tmp_path / path.name)
    with h5py.File(files[0]) as f:
        k, gripper = f["env/cam0_intrinsics"][:], f["env/state"][0, :3]
    camera, position, rotation = EpisodeDataset([tmp_path], "all", image_size=(24, 32)).camera()
    assert (camera.fx, camera.cx, camera.cy, camera.height) == (k[0, 0] / 2, k[0, 2] / 2, k[1, 2] / 2, 24)
    u, v = project_points(gripper[None], camera, position, rotation)[0]
    assert 0 < u < 32 and 0 < v < 24  # the gripper is in view
    with h5py.File(tmp_path / files[1].name, "a") as f:
        f["env/cam0_extrinsics"][0, 3] += 0.1
    with pytest.raises(EpisodeFileError, match=f"{files[1].name}.*another camera"):
        EpisodeDataset([tmp_path], "all").camera()
    robonet_file(tmp_path / "sawyer_traj0.hdf5", "jpeg", smooth_frames(15, 48, 64))
    with pytest.raises(EpisodeFileError, match="sawyer_traj0.hdf5.*no env/cam0_intrinsics"):
        EpisodeDataset([tmp_path / "sawyer_traj0.hdf5"], "all").camera()


def test_states_and_actions_of_other_sizes_map_to_five(tmp_path):
    robonet_file(tmp_path / "traj.hdf5", "jpeg", smooth_frames(13, 48, 64), adim=6, sdim=7)
    item = EpisodeDataset([tmp_path], split="all")[0]
    assert item["actions"].shape == (11, 5) and item["states"].shape == (12, 5)


def corrupt_files(folder: Path, good: Path) -> dict[str, Path]:
    garbage = folder / "garbage.hdf5"
    garbage.write_bytes(b"not an hdf5 file at all" * 100)
    truncated = folder / "truncated.hdf5"
    truncated.write_bytes(good.read_bytes()[: good.stat().st_size // 3])
    foreign = folder / "foreign.hdf5"
    with h5py.File(foreign, "w") as f:
        f.create_dataset("data/demo_0/actions", data=np.zeros((3, 7)))
    return {"garbage": garbage, "truncated": truncated, "foreign": foreign}


@pytest.mark.parametrize("kind", ["garbage", "truncated", "foreign"])
def test_bad_files_raise_errors_naming_them(tmp_path, episode_dir, kind):
    bad = corrupt_files(tmp_path, next(episode_dir.glob("*.hdf5")))[kind]
    with pytest.raises(EpisodeFileError) as error:
        EpisodeDataset([bad], split="all")
    assert str(bad) in str(error.value)


def test_missing_frames_are_reported_when_read(tmp_path, episode_dir):
    copy = tmp_path / "episode_cut.hdf5"
    copy.write_bytes(next(episode_dir.glob("*.hdf5")).read_bytes())
    with h5py.File(copy, "a") as f:
        del f["env/cam0_video/frame5"]
    dataset = EpisodeDataset([copy], split="all")
    with pytest.raises(EpisodeFileError, match="frame5"):
        dataset[0]


def test_bad_files_can_be_skipped_with_a_warning(tmp_path, episode_dir):
    good = next(episode_dir.glob("*.hdf5"))
    corrupt_files(tmp_path, good)
    (tmp_path / good.name).write_bytes(good.read_bytes())
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        dataset = EpisodeDataset([tmp_path], split="all", skip_bad=True)
    assert len(dataset.episodes) == 1 and len(caught) == 3
    assert any("garbage.hdf5" in str(w.message) for w in caught)


def test_missing_data_directory_is_named():
    with pytest.raises(FileNotFoundError, match="nowhere"):
        EpisodeDataset(["/nowhere/at/all"])


def test_inspect_writes_statistics_and_pictures(episode_dir, tmp_path):
    from collect.inspect import inspect_dataset

    report = inspect_dataset(episode_dir, tmp_path, sheet_episodes=2)
    assert "2 episodes" in report["text"] and "grasp success" in report["text"]
    sheet = cv2.imread(str(report["contact_sheet"]))
    assert sheet.shape[0] > 2 * 48 * 3 and report["gif"].stat().st_size > 0

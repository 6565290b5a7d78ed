"""LeRobotDataset in and out: export, read back (v3.0 and v2.1), bad folders, training on one."""

import json
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from collect.cli import export_main
from collect.dataset import EpisodeDataset, find_episode_files
from collect.episode_file import EpisodeFileError, read_episode
from collect.lerobot import LeRobotFolder, LeRobotKeys
from collect.lerobot_export import CAMERA, FPS, _VideoFile, VIDEO_CODECS, export_lerobot


@pytest.fixture(scope="module")
def exported(episode_dir, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("lerobot") / "v30"
    export_lerobot(find_episode_files([episode_dir]), out, progress=False)
    return out


def to_v21(v30: Path, out: Path) -> Path:
    """The same episodes in LeRobot's v2.1 layout: one parquet and one mp4 per episode."""
    info = json.loads((v30 / "meta/info.json").read_text())
    info.update(codebase_version="v2.1", data_path="data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet",
                video_path="videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4")
    (out / "meta").mkdir(parents=True)
    (out / "meta/info.json").write_text(json.dumps(info))
    folder = LeRobotFolder(v30)
    table = pq.read_table(v30 / "data/chunk-000/file-000.parquet")
    listing = []
    for episode in folder.episodes:
        rows = table.filter(table.column("episode_index").to_numpy() == episode.index)
        (out / "data/chunk-000").mkdir(parents=True, exist_ok=True)
        pq.write_table(rows, out / f"data/chunk-000/episode_{episode.index:06d}.parquet")
        video = _VideoFile(out / f"videos/chunk-000/{CAMERA}/episode_{episode.index:06d}.mp4",
                           VIDEO_CODECS["h264-lossless"], folder.read(episode)["images"].shape[1:3])
        video.add(folder.read(episode)["images"])
        video.close()
        listing.append(json.dumps({"episode_index": episode.index, "tasks": ["grasp_and_move"],
                                   "length": episode.length}))
    (out / "meta/episodes.jsonl").write_text("\n".join(listing) + "\n")
    return out


def test_exported_episodes_read_back_exactly(episode_dir, exported):
    folder = LeRobotFolder(exported)
    sources = find_episode_files([episode_dir])
    assert [e.index for e in folder.episodes] == list(range(len(sources)))
    for episode, path in zip(folder.episodes, sources):
        original, back = read_episode(path), folder.read(episode)
        assert episode.length == original.length
        assert np.array_equal(back["actions"], original.actions)  # float64 in the table: exact
        assert np.array_equal(back["states"], original.states)
        assert np.array_equal(back["labels"], original.element_index)
        assert np.array_equal(back["images"], original.rgb)  # lossless H.264: tolerance 0
    info = json.loads((exported / "meta/info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] == FPS
    assert info["total_frames"] == sum(e.length for e in folder.episodes)
    assert info["features"][CAMERA]["info"]["video.codec"] == "h264"
    tasks = pq.read_table(exported / "meta/tasks.parquet").to_pylist()
    assert tasks == [{"task_index": 0, "task": "grasp_and_move"}]
    stats = json.loads((exported / "meta/stats.json").read_text())
    assert np.allclose(stats["action"]["mean"], np.mean(np.concatenate(
        [np.vstack([read_episode(p).actions, np.zeros((1, 5))]) for p in sources]), axis=0))


def test_av1_export_stays_within_its_stated_tolerance(episode_dir, tmp_path):
    export_lerobot(find_episode_files([episode_dir])[:1], tmp_path / "av1", codec="av1", progress=False)
    folder = LeRobotFolder(tmp_path / "av1")
    back = folder.read(folder.episodes[0])["images"].astype(float)
    original = read_episode(find_episode_files([episode_dir])[0]).rgb.astype(float)
    psnr = 10 * np.log10(255**2 / ((back - original) ** 2).mean())
    assert 28 < psnr < 60  # lossy (docs/dataset.md states the measured round trip)


def test_v21_and_v30_folders_read_the_same(exported, tmp_path):
    v21 = to_v21(exported, tmp_path / "v21")
    a, b = (EpisodeDataset([str(f)], "all", horizon=20, starts="action") for f in (exported, v21))
    assert len(a) == len(b) == 2  # one window per semantic action, from the semantic_index column
    for x, y in zip(a, b):
        for key in ("images", "actions", "states", "labels"):
            assert x[key].equal(y[key]), key


def test_the_action_adapter_picks_and_scales_columns(exported):
    plain = EpisodeDataset([str(exported)], "all", horizon=10)[0]
    picked = EpisodeDataset([str(exported)], "all", horizon=10,
                            lerobot=LeRobotKeys(action_columns=(2, 0, 1), action_scale=10.0))[0]
    assert picked["actions"][:, :3].allclose(10 * plain["actions"][:, [2, 0, 1]])
    assert (picked["actions"][:, 3:] == 0).all()  # 3 columns: padded with zeros to our 5


def test_episodes_shorter_than_the_window_are_counted_not_refused(exported):
    data = EpisodeDataset([str(exported)], "all", horizon=500)
    assert len(data) == 0 and data.too_short == 2


def broken(exported: Path, tmp_path: Path, change) -> Path:
    copy = tmp_path / "broken"
    shutil.copytree(exported, copy)
    change(copy)
    return copy


def rewrite_info(**fields):
    def change(root: Path) -> None:
        info = json.loads((root / "meta/info.json").read_text())
        (root / "meta/info.json").write_text(json.dumps({**info, **fields}))
    return change


def drop_videos(root: Path) -> None:
    info = json.loads((root / "meta/info.json").read_text())
    info["features"] = {k: v for k, v in info["features"].items() if v["dtype"] != "video"}
    (root / "meta/info.json").write_text(json.dumps(info))


@pytest.mark.parametrize("change, keys, message", [
    (lambda root: (root / "meta/info.json").unlink(), LeRobotKeys(), r"meta/info.json: missing"),
    (lambda root: shutil.rmtree(root / "videos"), LeRobotKeys(), r"file-000.mp4: missing \(episode 0"),
    (rewrite_info(codebase_version="v2.0"), LeRobotKeys(), r"codebase_version 'v2.0' is not supported"),
    (drop_videos, LeRobotKeys(), r"no video feature \(frames are read from mp4 videos only\)"),
    (lambda root: None, LeRobotKeys(camera="observation.images.top"),
     r"no video feature 'observation.images.top' \(--camera\)"),
    (lambda root: None, LeRobotKeys(state="observation.joints"), r"no feature 'observation.joints' \(--state-key\)"),
    (lambda root: None, LeRobotKeys(action_columns=(0, 7)), r"--action-columns \[0, 7\]: 'action' has 5 columns"),
])
def test_bad_folders_get_one_line_naming_the_file(exported, tmp_path, change, keys, message):
    with pytest.raises(EpisodeFileError, match=message) as error:
        EpisodeDataset([str(broken(exported, tmp_path, change))], "all", lerobot=keys)
    assert "\n" not in str(error.value) and str(tmp_path / "broken") in str(error.value)


def test_a_tiny_training_run_on_an_exported_folder(exported, tmp_path):
    from test_vpgo import run_config

    from vpgo.train import train

    metrics = train(replace(run_config(exported, tmp_path / "run"), steps=2))
    assert metrics["step"] == 2 and np.isfinite(metrics["loss"])


def test_export_episodes_command_refuses_a_folder_in_use(episode_dir, tmp_path, capsys):
    export_main(["--format", "lerobot", "--data", str(episode_dir), "--out", str(tmp_path / "out"), "--quiet"])
    assert "2 episodes" in capsys.readouterr().out
    assert not list(tmp_path.glob(".*partial"))  # written under a hidden name, then renamed
    with pytest.raises(SystemExit, match=r"--out .*out: exists and is not empty"):
        export_main(["--format", "lerobot", "--data", str(episode_dir), "--out", str(tmp_path / "out"), "--quiet"])


def test_evaluate_reads_an_exported_folder(exported, tiny_checkpoint, tmp_path):
    from test_evaluate import run_config as eval_config

    from vpgo.evaluate import evaluate

    report = evaluate(eval_config(tiny_checkpoint, exported, tmp_path / "eval", metrics=("psnr",)))
    assert report["results"]["model"]["psnr"]["average"]["mean"] > 0
    assert (tmp_path / "eval" / "report.md").is_file()

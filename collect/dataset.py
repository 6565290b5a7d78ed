"""PyTorch dataset of fixed-length windows from our episode files, real RoboNet files and
LeRobotDataset folders (``collect.lerobot``; a source directory with a ``meta/`` folder is one).

A window is ``context + horizon`` consecutive frames with the actions between
them. Items are dicts of tensors: ``images`` (L, 3, H, W) float32 in [0, 1],
``actions`` (L - 1, 5), ``states`` (L, 5), ``labels`` (L - 1,) int64 indices into
``ELEMENT_VOCABULARY`` (-1 where a file has none, as RoboNet's), ``centring`` (2,) the carry
path's (m, world xy; :func:`vpgo.carry.carry_path`): from where the gripper first closes after
the last context frame to the middle of what it closes on, read from the depth recorded at that
frame (zero where the gripper is already closed there, does not close, or the file records no
grasps or depth). With
``object_masks``, also ``object_mask`` (L, H, W) bool: the pixels of the objects that
move in the window, where they are in each frame together with where they were at
the last context frame (all false where a file has no segmentation), and ``arrived_mask``,
the same objects' pixels where they are in each frame only.

``starts="any"`` takes every window of an episode (with ``stride``); ``starts="action"``
one window per semantic action, whose context frames are the two before its first
movement (for the first action: the reset and the still step), so a long enough
horizon covers the whole action as the planner predicts it. Files without semantic
labels (random exploration, RoboNet) give the window at their start. Files are split
into train / val / test (0.9 / 0.05 / 0.05) by a hash of their name, so the split
never depends on which other files are present.
"""

from __future__ import annotations

import copy
import hashlib
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import cv2
import h5py
import numpy as np
import torch
from torch.utils.data import Dataset

from collect.episode_file import (EpisodeFileError, episode_length, open_episode, read_camera, read_frames,
                                  read_segmentation)
from collect.grasp_sampler import centring_offset
from collect.lerobot import LeRobotEpisode, LeRobotFolder, LeRobotKeys, is_lerobot_folder
from sim.camera import CameraIntrinsics, pixel_points
from sim.scene import SceneConfig
from vpgo.carry import CLOSED

WINDOW_STARTS = ("any", "action")
SPLITS = {"train": (0.0, 0.9), "val": (0.9, 0.95), "test": (0.95, 1.0), "all": (0.0, 1.0)}
ACTION_DIM = STATE_DIM = 5
MOVED = 0.01  # an object moves in a window when its centre leaves its last-context place by this much (m)


def split_of(path: str | Path) -> str:
    """'train', 'val' or 'test' from the file name alone."""
    fraction = int(hashlib.sha1(Path(path).name.encode()).hexdigest()[:8], 16) / 2**32
    return next(name for name, (lo, hi) in SPLITS.items() if name != "all" and lo <= fraction < hi)


def find_episode_files(sources: list[str | Path]) -> list[Path]:
    """Episode files in the given directories (recursively) or given directly, sorted."""
    files: list[Path] = []
    for source in map(Path, sources):
        if source.is_dir():
            files += [p for p in source.rglob("*") if p.suffix in (".hdf5", ".h5") and not p.name.startswith(".")]
        elif source.is_file():
            files.append(source)
        else:
            raise FileNotFoundError(f"--data {source}: no such file or directory")
    return sorted(set(files))


def to_five_actions(actions: np.ndarray, states: np.ndarray) -> np.ndarray:
    """RoboNet's rule: 4-d actions get the gripper from the next state's last entry."""
    if actions.shape[1] == ACTION_DIM:
        return actions
    if actions.shape[1] == ACTION_DIM - 1:
        return np.concatenate([actions, states[1: len(actions) + 1, -1:]], axis=1)
    fixed = np.zeros((len(actions), ACTION_DIM))
    fixed[:, : min(ACTION_DIM, actions.shape[1])] = actions[:, :ACTION_DIM]
    return fixed


def to_five_states(states: np.ndarray) -> np.ndarray:
    fixed = np.zeros((len(states), STATE_DIM))
    fixed[:, : min(STATE_DIM, states.shape[1])] = states[:, :STATE_DIM]
    return fixed


def _action_starts(semantic_index: np.ndarray) -> tuple[int, ...]:
    return tuple(int(t) for t in np.flatnonzero((semantic_index >= 0) & (np.diff(semantic_index, prepend=-1) != 0)))


@dataclass(frozen=True)
class EpisodeInfo:
    path: Path
    length: int
    labelled: bool
    segmented: bool
    action_starts: tuple[int, ...]  # first step of each semantic action (empty when unlabelled)
    whole_video: bool  # mp4: decoding any frame decodes the whole video, so keep it decoded
    lerobot: tuple[LeRobotFolder, LeRobotEpisode] | None = None  # an episode of a LeRobotDataset folder


class EpisodeDataset(Dataset):
    """Windows of ``context + horizon`` frames from every usable file of ``split``.

    Bad files raise :class:`EpisodeFileError` here, in the constructor, naming the
    file; with ``skip_bad`` they are skipped with a warning instead.
    """

    def __init__(self, sources: list[str | Path], split: str = "train", context: int = 2, horizon: int = 10,
                 image_size: tuple[int, int] = (48, 64), stride: int = 1, cache: bool = False,
                 skip_bad: bool = False, object_masks: bool = False, starts: str = "any",
                 lerobot: LeRobotKeys = LeRobotKeys()):
        if split not in SPLITS:
            raise ValueError(f"split must be one of {tuple(SPLITS)}, got {split!r}")
        if starts not in WINDOW_STARTS:
            raise ValueError(f"--windows must be one of {WINDOW_STARTS}, got {starts!r}")
        self.context = context
        self.image_size, self.cache, self.object_masks = image_size, cache, object_masks
        folders = [s for s in sources if is_lerobot_folder(s)]
        files = [p for p in find_episode_files([s for s in sources if s not in folders])
                 if split == "all" or split_of(p) == split]
        self.episodes: list[EpisodeInfo] = []
        for path in files:
            try:
                with open_episode(path) as f:
                    starts_of = _action_starts(f["policy/semantic_index"][:]) if "policy/semantic_index" in f else ()
                    self.episodes.append(EpisodeInfo(path, episode_length(f, path), "policy/element_index" in f,
                                                     "env/cam0_segmentation" in f, starts_of,
                                                     "frames" in f["env/cam0_video"]))
            except EpisodeFileError as error:
                if not skip_bad:
                    raise
                warnings.warn(f"skipping {error}", stacklevel=2)
        for root in folders:
            folder = LeRobotFolder(root, lerobot)
            semantic = folder.semantic_indices()
            self.episodes += [EpisodeInfo(folder.root / ep.name, ep.length, folder.labelled, False,
                                          _action_starts(semantic[ep.index]) if ep.index in semantic else (),
                                          True, (folder, ep))
                              for ep in folder.episodes if split == "all" or split_of(ep.name) == split]
        self._stride, self._pid, self._handles, self._memory, self._centrings = stride, os.getpid(), {}, {}, {}
        self._set_windows(horizon, starts)

    def _set_windows(self, horizon: int, starts: str) -> None:
        self.window = self.context + horizon
        if starts == "any":
            self.windows = [(i, start) for i, ep in enumerate(self.episodes)
                            for start in range(0, ep.length - self.window + 1, self._stride)]
        else:
            self.windows = [(i, start) for i, ep in enumerate(self.episodes)
                            for start in ([a + 1 - self.context for a in ep.action_starts] or [0])
                            if 0 <= start and start + self.window <= ep.length]
        self.too_short = sum(ep.length < self.window for ep in self.episodes)  # episodes with no window

    def with_windows(self, horizon: int, starts: str = "any") -> EpisodeDataset:
        """The same episodes, open files and decoded cache, in windows of ``context + horizon``
        frames from ``starts``: no file is read again."""
        other = copy.copy(self)
        other._set_windows(horizon, starts)
        return other

    def __len__(self) -> int:
        return len(self.windows)

    def _file(self, path: Path) -> h5py.File:
        if os.getpid() != self._pid:  # a DataLoader worker: never share HDF5 handles across processes
            self._pid, self._handles = os.getpid(), {}
        if path not in self._handles:
            self._handles[path] = open_episode(path)
        return self._handles[path]

    def camera(self) -> tuple[CameraIntrinsics, np.ndarray, np.ndarray]:
        """The one camera all episodes were recorded with, at the image size (``read_camera``'s);
        an error naming the first file that lacks it or has another."""
        if not self.episodes:
            raise ValueError("no episodes, so no camera")
        first = None
        for info in self.episodes:
            with open_episode(info.path) as f:  # not _file: that keeps every file open for reading windows
                camera = read_camera(f, info.path, self.image_size)
            first = first or camera
            if camera[0] != first[0] or not (np.allclose(camera[1], first[1]) and np.allclose(camera[2], first[2])):
                raise EpisodeFileError(info.path, f"recorded with another camera than {self.episodes[0].path}")
        return first

    def _read(self, info: EpisodeInfo, start: int, stop: int) -> dict[str, np.ndarray]:
        if info.lerobot is not None:
            folder, episode = info.lerobot
            item = folder.read(episode)
            frames, states = item["images"][start:stop], item["states"][start:stop]
            actions, labels = item["actions"][start: stop - 1], item["labels"][start: stop - 1]
        else:
            f = self._file(info.path)
            frames = read_frames(f, info.path, start, stop)
            states = np.asarray(f["env/state"][start:stop], dtype=np.float64)
            actions = np.asarray(f["policy/actions"][start: stop - 1], dtype=np.float64)
            labels = (f["policy/element_index"][start: stop - 1] if info.labelled
                      else np.full(stop - start - 1, -1))
        if frames.shape[1:3] != self.image_size:
            h, w = self.image_size
            frames = np.stack([cv2.resize(im, (w, h), interpolation=cv2.INTER_AREA) for im in frames])
        item = {"images": frames, "actions": to_five_actions(actions, states), "states": to_five_states(states),
                "labels": np.asarray(labels, dtype=np.int64)}
        if self.object_masks:
            item.update(self._segmentation(info, start, stop))
        return item

    def _segmentation(self, info: EpisodeInfo, start: int, stop: int) -> dict[str, np.ndarray]:
        """``segmentation`` (L, H, W) at the image size and object ``centres`` (L, n, 3; m, world frame)."""
        h, w = self.image_size
        if not info.segmented:
            return {"segmentation": np.zeros((stop - start, h, w), np.uint8), "centres": np.zeros((stop - start, 0, 3))}
        f = self._file(info.path)
        masks = read_segmentation(f, info.path, start, stop)
        stored = masks.shape[1:]
        if stored != self.image_size:
            masks = np.stack([cv2.resize(m, (w, h), interpolation=cv2.INTER_NEAREST) for m in masks])
        return {"segmentation": masks, "centres": f["misc/object_positions"][start:stop]}

    def _moved_object_masks(self, segmentation: np.ndarray, centres: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The moved objects' pixels where they are in each frame together with where they were
        at the last context frame, and where they are only."""
        last = self.context - 1
        moved = np.linalg.norm(centres - centres[last], axis=-1).max(axis=0) > MOVED
        arrived = np.isin(segmentation, np.flatnonzero(moved) + 1)
        return arrived | arrived[last][None], arrived

    def _centring(self, info: EpisodeInfo, start: int) -> np.ndarray:
        """The window's ``centring`` (see the module's docstring)."""
        last = start + self.context - 1
        if info.lerobot is not None or not info.labelled:
            return np.zeros(2)
        f = self._file(info.path)
        if "misc/grasps" not in f or "env/cam0_depth" not in f:
            return np.zeros(2)
        closed = f["policy/actions"][max(last - 1, 0): start + self.window - 1, 4] > CLOSED
        closes = np.flatnonzero(closed[1:] & ~closed[:-1]) + 1 if last else np.flatnonzero(closed)[:1]
        if not len(closes) or (last and closed[0]):
            return np.zeros(2)
        action = int(f["policy/semantic_index"][max(last - 1, 0) + closes[0]])
        grasps = f["misc/grasps"]
        if not 0 <= action < len(grasps["yaw"]):
            return np.zeros(2)
        depth = f["env/cam0_depth"][last]
        points = pixel_points(depth, *read_camera(f, info.path, depth.shape)).reshape(-1, 3)
        return centring_offset(points, grasps["grasp_point"][action], float(grasps["yaw"][action]),
                               SceneConfig().floor_z)

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        episode, start = self.windows[index]
        info = self.episodes[episode]
        if self.cache or info.whole_video:
            if episode not in self._memory:
                self._memory[episode] = self._read(info, 0, info.length)
            whole = self._memory[episode]
            item = {key: value[start: start + self.window - (key in ("actions", "labels"))]
                    for key, value in whole.items()}
        else:
            item = self._read(info, start, start + self.window)
        images = torch.from_numpy(np.ascontiguousarray(item["images"])).permute(0, 3, 1, 2).float() / 255.0
        out = {"images": images, "actions": torch.from_numpy(item["actions"]).float(),
               "states": torch.from_numpy(item["states"]).float(), "labels": torch.from_numpy(item["labels"])}
        key = (episode, start, self.window)  # windows of other lengths (with_windows) share the memo
        if key not in self._centrings:
            self._centrings[key] = torch.from_numpy(self._centring(info, start)).float()
        out["centring"] = self._centrings[key]
        if self.object_masks:
            union, arrived = self._moved_object_masks(item["segmentation"], item["centres"])
            out["object_mask"], out["arrived_mask"] = torch.from_numpy(union), torch.from_numpy(arrived)
        return out

"""LeRobotDataset folders (v3.0 and v2.1) read as episodes: frames, actions, states, labels.

A folder is ``meta/info.json`` (``codebase_version``, ``fps``, ``features``, ``data_path``,
``video_path``, ``chunks_size``), per-frame tables in parquet and one mp4 per camera:
v3.0 packs many episodes per file and says where each lies in
``meta/episodes/chunk-*/file-*.parquet``; v2.1 has one parquet and one mp4 per episode and
lists them in ``meta/episodes.jsonl``. LeRobot stores one action per frame (the command
sent at that frame), so the T - 1 actions between T frames are the first T - 1 rows.
Read with pyarrow and PyAV, never with the ``lerobot`` package.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import av
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from collect.episode_file import EpisodeFileError

SUPPORTED_VERSIONS = ("v2.1", "v3.0")
INFO = Path("meta/info.json")
# Our per-step labels, as export_lerobot writes them (-1 in the last frame, which has no step).
ELEMENT_COLUMN, SEMANTIC_COLUMN = "element_index", "semantic_index"


@dataclass(frozen=True)
class LeRobotKeys:
    """Which features give the frames, actions and states, and the action adapter.

    Actions become ours (dx, dy, dz in m, dyaw in rad, gripper in [-1 open, 1 closed]):
    the ``action_columns`` in that order (all when None), times ``action_scale``, then
    RoboNet's rule for the dimension (5 kept; 4 get the gripper from the next state's last
    entry; others cut or padded with zeros). States are cut or padded to 5."""

    camera: str | None = None  # a video feature, observation.images.*; None: the first one
    action: str = "action"
    state: str = "observation.state"
    action_columns: tuple[int, ...] | None = None
    action_scale: float = 1.0


@dataclass(frozen=True)
class LeRobotEpisode:
    index: int  # episode_index
    length: int  # frames
    data_file: Path
    video_file: Path
    from_timestamp: float  # where the episode starts in its video (s)

    @property
    def name(self) -> str:
        """The name whose hash picks the split: that of our episode file with this index, so an
        exported collection splits as its source did."""
        return f"episode_{self.index:06d}.hdf5"


def is_lerobot_folder(path: str | Path) -> bool:
    path = Path(path)
    return path.is_dir() and ((path / "meta").is_dir() or ((path / "data").is_dir() and (path / "videos").is_dir()))


def _columns(table: pa.Table, key: str) -> np.ndarray:
    """A feature column as (rows, dim) float64, whether stored as lists or scalars."""
    column = table.column(key).combine_chunks()
    if pa.types.is_list(column.type) or pa.types.is_fixed_size_list(column.type) \
            or pa.types.is_large_list(column.type):
        return column.flatten().to_numpy(zero_copy_only=False).astype(np.float64).reshape(len(column), -1)
    return column.to_numpy(zero_copy_only=False).astype(np.float64).reshape(len(column), 1)


def read_video(path: Path, start: float, frames: int, fps: float) -> np.ndarray:
    """``frames`` RGB frames from ``start`` seconds on, (frames, H, W, 3) uint8."""
    half_frame = 0.5 / fps
    out: list[np.ndarray] = []
    try:
        with av.open(str(path)) as container:
            stream = container.streams.video[0]
            if start > 0:
                container.seek(int(start / stream.time_base), stream=stream, backward=True, any_frame=False)
            for frame in container.decode(stream):
                if frame.time < start - half_frame:
                    continue
                if frame.time >= start + frames / fps - half_frame:
                    break
                out.append(frame.to_ndarray(format="rgb24"))
    except (av.error.FFmpegError, IndexError) as error:
        raise EpisodeFileError(path, f"not a readable video ({error})") from None
    if len(out) < frames:
        raise EpisodeFileError(path, f"holds {len(out)} frames from {start:.3f} s, the episode needs {frames}")
    return np.stack(out)


class LeRobotFolder:
    """The episodes of one LeRobotDataset folder. Problems raise :class:`EpisodeFileError`
    naming the file and what was expected, here in the constructor where they can be seen."""

    def __init__(self, root: str | Path, keys: LeRobotKeys = LeRobotKeys()):
        self.root, self.keys = Path(root), keys
        info_path = self.root / INFO
        if not info_path.is_file():
            raise EpisodeFileError(info_path, "missing: a LeRobotDataset folder has meta/info.json")
        try:
            self.info = json.loads(info_path.read_text())
            version, self.fps, features = self.info["codebase_version"], float(self.info["fps"]), self.info["features"]
        except (json.JSONDecodeError, KeyError, TypeError, ValueError) as error:
            raise EpisodeFileError(info_path, f"not a LeRobotDataset info.json ({error!r})") from None
        if version not in SUPPORTED_VERSIONS:
            raise EpisodeFileError(info_path, f"codebase_version {version!r} is not supported "
                                              f"(expected one of {', '.join(SUPPORTED_VERSIONS)})")
        self.version = version
        videos = [name for name, f in features.items() if f.get("dtype") == "video"]
        if not videos:
            raise EpisodeFileError(info_path, "no video feature (frames are read from mp4 videos only)")
        self.camera = keys.camera or videos[0]
        for flag, key, wanted in (("--camera", self.camera, videos), ("--action-key", keys.action, None),
                                  ("--state-key", keys.state, None)):
            if key not in features or (wanted is not None and key not in wanted):
                raise EpisodeFileError(info_path, f"no {'video ' if wanted is not None else ''}feature {key!r} "
                                                  f"({flag}); it has {sorted(wanted if wanted is not None else features)}")
        action_dim = int(np.prod(features[keys.action]["shape"]))
        if keys.action_columns and max(keys.action_columns) >= action_dim:
            raise EpisodeFileError(info_path, f"--action-columns {list(keys.action_columns)}: "
                                              f"{keys.action!r} has {action_dim} columns")
        self.labelled = ELEMENT_COLUMN in features
        self.episodes = self._episodes_v3() if version == "v3.0" else self._episodes_v21()
        first_user = {}
        for episode in self.episodes:
            for path in (episode.data_file, episode.video_file):
                first_user.setdefault(path, episode.index)
        for path, index in first_user.items():
            if not path.is_file():
                raise EpisodeFileError(path, f"missing (episode {index} of {self.root})")
        self._tables: dict[Path, pa.Table] = {}

    def _path(self, template_key: str, **fields) -> Path:
        return self.root / self.info[template_key].format(**fields)

    def _episodes_v3(self) -> list[LeRobotEpisode]:
        files = sorted((self.root / "meta" / "episodes").glob("chunk-*/file-*.parquet"))
        if not files:
            raise EpisodeFileError(self.root / "meta" / "episodes", "no chunk-*/file-*.parquet (v3.0 episode index)")
        camera = f"videos/{self.camera}"
        episodes = []
        for file in files:
            rows = pq.read_table(file).to_pylist()
            for row in rows:
                try:
                    data = self._path("data_path", chunk_index=row["data/chunk_index"],
                                      file_index=row["data/file_index"])
                    video = self._path("video_path", video_key=self.camera, chunk_index=row[f"{camera}/chunk_index"],
                                       file_index=row[f"{camera}/file_index"])
                    episodes.append(LeRobotEpisode(int(row["episode_index"]), int(row["length"]), data, video,
                                                   float(row[f"{camera}/from_timestamp"])))
                except KeyError as missing:
                    raise EpisodeFileError(file, f"no column {missing} (v3.0 episode index)") from None
        return sorted(episodes, key=lambda e: e.index)

    def _episodes_v21(self) -> list[LeRobotEpisode]:
        listing = self.root / "meta" / "episodes.jsonl"
        if not listing.is_file():
            raise EpisodeFileError(listing, "missing: a v2.1 folder lists its episodes in meta/episodes.jsonl")
        chunk = int(self.info.get("chunks_size", 1000))
        episodes = []
        for line in listing.read_text().splitlines():
            if line.strip():
                row = json.loads(line)
                index = int(row["episode_index"])
                episodes.append(LeRobotEpisode(
                    index, int(row["length"]),
                    self._path("data_path", episode_chunk=index // chunk, episode_index=index),
                    self._path("video_path", episode_chunk=index // chunk, video_key=self.camera, episode_index=index),
                    0.0))
        return sorted(episodes, key=lambda e: e.index)

    def _table(self, path: Path) -> pa.Table:
        """The columns we read of one table file, sorted by episode and frame; read once."""
        if path not in self._tables:
            columns = [self.keys.action, self.keys.state, "episode_index", "frame_index"]
            columns += [ELEMENT_COLUMN, SEMANTIC_COLUMN] if self.labelled else []
            try:
                table = pq.read_table(path, columns=columns)
            except (pa.ArrowException, OSError) as error:
                raise EpisodeFileError(path, f"not a readable LeRobotDataset table ({error})") from None
            self._tables[path] = table.sort_by([("episode_index", "ascending"), ("frame_index", "ascending")])
        return self._tables[path]

    def _rows(self, episode: LeRobotEpisode) -> pa.Table:
        table = self._table(episode.data_file)
        rows = table.filter(table.column("episode_index").to_numpy() == episode.index)
        if rows.num_rows != episode.length:
            raise EpisodeFileError(episode.data_file, f"episode {episode.index} has {rows.num_rows} rows, "
                                                      f"its index says {episode.length}")
        return rows

    def semantic_indices(self) -> dict[int, np.ndarray]:
        """Per episode index, which semantic action each step belongs to (-1: none); empty when
        the folder has no such column."""
        if not self.labelled:
            return {}
        return {e.index: self._rows(e).column(SEMANTIC_COLUMN).to_numpy()[:-1].astype(np.int64)
                for e in self.episodes}

    def read(self, episode: LeRobotEpisode) -> dict[str, np.ndarray]:
        """``images`` (T, H, W, 3) uint8 at the video's size, ``actions`` (T - 1, d) after the
        column pick and scale, ``states`` (T, d), ``labels`` (T - 1,) int64 element indices."""
        keys = self.keys
        table = self._rows(episode)
        actions = _columns(table, keys.action)[:-1]
        if keys.action_columns is not None:
            actions = actions[:, list(keys.action_columns)]
        out = {"images": read_video(episode.video_file, episode.from_timestamp, episode.length, self.fps),
               "actions": actions * keys.action_scale, "states": _columns(table, keys.state)}
        out["labels"] = (table.column(ELEMENT_COLUMN).to_numpy().astype(np.int64)[:-1] if self.labelled
                         else np.full(episode.length - 1, -1, np.int64))
        return out

"""Our episode files written as a LeRobotDataset v3.0 folder, for LeRobot's policies and viewers.

One row per frame at the sim's 10 Hz: ``observation.state`` (TCP x, y, z in m, yaw in rad,
opening in m), ``action`` (the step taken from that frame: dx, dy, dz, dyaw, gripper; zeros
in an episode's last frame, which has no step), ``timestamp``, ``frame_index``,
``episode_index``, ``index``, ``task_index`` (the frame's semantic action, e.g.
``grasp_and_move``) and our labels ``element_index`` (into ``info.json``'s
``element_names``) and ``semantic_index`` (-1 where a frame has no step or action). States
and actions stay float64, so they read back exactly. Frames go to
``videos/observation.images.front`` as lossless RGB H.264 (libx264rgb, CRF 0) by default,
or as AV1 (LeRobot's own default, lossy). The folder is written under a hidden name and
renamed when complete: a folder under the given name is whole, and an interrupted export
starts again from the beginning.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import av
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from tqdm import tqdm

from collect.episode import ELEMENT_VOCABULARY, Episode
from collect.episode_file import read_episode
from collect.hierarchy import SEMANTIC_ACTIONS
from collect.lerobot import ELEMENT_COLUMN, INFO, SEMANTIC_COLUMN

CAMERA = "observation.images.front"
FPS = 10  # 1 / PandaHeapEnv's control period
CHUNKS_SIZE = 1000  # files per chunk folder, as LeRobot writes
EPISODES_PER_FILE = 500  # at 48 x 64 about 10 MB of lossless video
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
EPISODES_PATH = "meta/episodes/chunk-000/file-000.parquet"
STATE_NAMES = ["x", "y", "z", "yaw", "opening"]
ACTION_NAMES = ["dx", "dy", "dz", "dyaw", "gripper"]


@dataclass(frozen=True)
class VideoCodec:
    encoder: str  # PyAV / FFmpeg encoder
    codec: str  # the name info.json gives
    pix_fmt: str
    options: dict


VIDEO_CODECS = {
    # lossless: frames read back bit-exact
    "h264-lossless": VideoCodec("libx264rgb", "h264", "rgb24", {"crf": "0", "preset": "medium", "g": "10", "bf": "0"}),
    # LeRobot's default codec; yuv420p halves colour resolution, so small objects blur
    "av1": VideoCodec("libsvtav1", "av1", "yuv420p", {"crf": "30", "g": "10"}),
}


def _frame_tasks(episode: Episode) -> list[str]:
    """Per frame, the name of its semantic action's kind (from the action's elements); the
    still start step belongs to the action after it, the last frame to the one before."""
    if episode.policy != "grasp":
        return [f"{episode.policy} exploration"] * episode.length
    semantic = _with_last(episode.semantic_index, -1)
    kinds = {}
    for k in np.unique(semantic[semantic >= 0]):
        elements = {ELEMENT_VOCABULARY[e] for e in episode.element_index[episode.semantic_index == k]}
        kinds[k] = next(kind.name for kind in SEMANTIC_ACTIONS.values() if elements <= set(kind.element_names))
    for t in reversed(range(len(semantic) - 1)):
        semantic[t] = semantic[t] if semantic[t] >= 0 else semantic[t + 1]
    for t in range(1, len(semantic)):
        semantic[t] = semantic[t] if semantic[t] >= 0 else semantic[t - 1]
    return [kinds.get(k, "still") for k in semantic]


def _with_last(steps: np.ndarray, last) -> np.ndarray:
    """Per-step values (T - 1, ...) as per-frame values (T, ...), ``last`` in the last frame."""
    return np.concatenate([steps, np.full((1, *steps.shape[1:]), last, dtype=steps.dtype)])


def _vectors(values: np.ndarray) -> pa.FixedSizeListArray:
    return pa.FixedSizeListArray.from_arrays(pa.array(values.reshape(-1), pa.float64()), values.shape[1])


class _Stats:
    """Running min, max, mean and std per feature, as LeRobot's ``meta/stats.json`` holds them."""

    def __init__(self):
        self.sums: dict[str, list] = {}

    def add(self, name: str, values: np.ndarray) -> None:
        values = values.reshape(len(values), -1).astype(np.float64)
        entry = [values.min(0), values.max(0), values.sum(0), (values ** 2).sum(0), len(values)]
        if name in self.sums:
            old = self.sums[name]
            entry = [np.minimum(old[0], entry[0]), np.maximum(old[1], entry[1]), old[2] + entry[2],
                     old[3] + entry[3], old[4] + entry[4]]
        self.sums[name] = entry

    def to_json(self) -> dict:
        out = {}
        for name, (lo, hi, total, squares, count) in self.sums.items():
            mean = total / count
            out[name] = {"min": lo.tolist(), "max": hi.tolist(), "mean": mean.tolist(),
                         "std": np.sqrt(np.maximum(squares / count - mean ** 2, 0)).tolist(), "count": [count]}
        for key in ("min", "max", "mean", "std"):  # images: per channel in [0, 1], shaped (3, 1, 1)
            out[CAMERA][key] = [[[v]] for v in out[CAMERA][key]]
        return out


class _VideoFile:
    def __init__(self, path: Path, codec: VideoCodec, size: tuple[int, int]):
        path.parent.mkdir(parents=True, exist_ok=True)
        self.container = av.open(str(path), "w")
        self.stream = self.container.add_stream(codec.encoder, rate=FPS)
        self.stream.height, self.stream.width = size
        self.stream.pix_fmt, self.stream.options = codec.pix_fmt, dict(codec.options)
        self.stream.time_base = Fraction(1, FPS)
        self.frames = 0

    def add(self, rgb: np.ndarray) -> None:
        for image in rgb:
            frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="rgb24")
            frame.pts = self.frames
            self.container.mux(self.stream.encode(frame))
            self.frames += 1

    def close(self) -> None:
        self.container.mux(self.stream.encode())
        self.container.close()


def export_lerobot(files: list[Path], out: str | Path, codec: str = "h264-lossless", progress: bool = True) -> dict:
    """Write our episode ``files`` as a LeRobotDataset v3.0 folder ``out`` (new or empty); returns
    its info.json. An interrupted export leaves only the hidden partial folder, which the next
    one replaces."""
    if codec not in VIDEO_CODECS:
        raise ValueError(f"--video-codec must be one of {tuple(VIDEO_CODECS)}, got {codec!r}")
    out = Path(out)
    if out.exists() and any(out.iterdir()):
        raise ValueError(f"--out {out}: exists and is not empty; expected a new or empty folder")
    if not files:
        raise ValueError("--data: no episode files (.hdf5) found")
    partial = out.parent / f".{out.name}.partial"
    shutil.rmtree(partial, ignore_errors=True)
    tasks: dict[str, int] = {}
    episodes: list[dict] = []
    stats = _Stats()
    rows: list[pa.Table] = []
    video: _VideoFile | None = None
    size = None
    index = 0
    for number, path in enumerate(tqdm(files, desc="export", unit="episode", disable=not progress)):
        episode = read_episode(path)
        file_index = number // EPISODES_PER_FILE
        location = {"chunk_index": file_index // CHUNKS_SIZE, "file_index": file_index % CHUNKS_SIZE}
        if number % EPISODES_PER_FILE == 0:
            if video is not None:
                video.close()
            size = size or episode.rgb.shape[1:3]
            video = _VideoFile(partial / VIDEO_PATH.format(video_key=CAMERA, **location), VIDEO_CODECS[codec], size)
        if episode.rgb.shape[1:3] != size:
            raise ValueError(f"{path}: frames are {episode.rgb.shape[1]}x{episode.rgb.shape[2]}, "
                             f"the export's first file has {size[0]}x{size[1]}")
        t = episode.length
        names = _frame_tasks(episode)
        task_index = np.array([tasks.setdefault(name, len(tasks)) for name in names], np.int64)
        state, action = episode.states.astype(np.float64), _with_last(episode.actions.astype(np.float64), 0.0)
        start_time = video.frames / FPS
        video.add(episode.rgb)
        rows.append(pa.table({
            "observation.state": _vectors(state), "action": _vectors(action),
            "timestamp": pa.array(np.arange(t, dtype=np.float32) / FPS, pa.float32()),
            "frame_index": pa.array(np.arange(t), pa.int64()), "episode_index": pa.array(np.full(t, number), pa.int64()),
            "index": pa.array(np.arange(index, index + t), pa.int64()), "task_index": pa.array(task_index, pa.int64()),
            ELEMENT_COLUMN: pa.array(_with_last(episode.element_index.astype(np.int64), -1), pa.int64()),
            SEMANTIC_COLUMN: pa.array(_with_last(episode.semantic_index.astype(np.int64), -1), pa.int64()),
        }))
        for name, values in (("observation.state", state), ("action", action)):
            stats.add(name, values)
        stats.add(CAMERA, episode.rgb.reshape(-1, 3) / 255.0)
        episodes.append({
            "episode_index": number, "tasks": list(dict.fromkeys(names)), "length": t,
            "data/chunk_index": location["chunk_index"], "data/file_index": location["file_index"],
            "dataset_from_index": index, "dataset_to_index": index + t,
            f"videos/{CAMERA}/chunk_index": location["chunk_index"], f"videos/{CAMERA}/file_index": location["file_index"],
            f"videos/{CAMERA}/from_timestamp": start_time, f"videos/{CAMERA}/to_timestamp": start_time + t / FPS,
            "meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0,
        })
        index += t
        if (number + 1) % EPISODES_PER_FILE == 0 or number + 1 == len(files):
            data_file = partial / DATA_PATH.format(**location)
            data_file.parent.mkdir(parents=True, exist_ok=True)
            pq.write_table(pa.concat_tables(rows), data_file)
            rows = []
    video.close()

    (partial / EPISODES_PATH).parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.Table.from_pylist(episodes), partial / EPISODES_PATH)
    _write_tasks(partial / "meta" / "tasks.parquet", tasks)
    (partial / "meta" / "stats.json").write_text(json.dumps(stats.to_json(), indent=1))
    info = _info(len(files), index, len(tasks), size, VIDEO_CODECS[codec])
    (partial / INFO).write_text(json.dumps(info, indent=2))
    if out.exists():
        out.rmdir()
    partial.rename(out)
    return info


def _write_tasks(path: Path, tasks: dict[str, int]) -> None:
    """LeRobot reads this with pandas, with the task string as the index."""
    table = pa.table({"task_index": pa.array(list(tasks.values()), pa.int64()), "task": list(tasks)})
    pandas = {"index_columns": ["task"], "column_indexes": [], "columns": [
        {"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64", "metadata": None},
        {"name": "task", "field_name": "task", "pandas_type": "unicode", "numpy_type": "object", "metadata": None}]}
    pq.write_table(table.replace_schema_metadata({"pandas": json.dumps(pandas)}), path)


def _info(episodes: int, frames: int, tasks: int, size: tuple[int, int], codec: VideoCodec) -> dict:
    scalar = {"shape": [1], "names": None}
    return {
        "codebase_version": "v3.0", "robot_type": "panda", "total_episodes": episodes, "total_frames": frames,
        "total_tasks": tasks, "chunks_size": CHUNKS_SIZE, "data_files_size_in_mb": 100,
        "video_files_size_in_mb": 500, "fps": FPS, "splits": {"train": f"0:{episodes}"},
        "data_path": DATA_PATH, "video_path": VIDEO_PATH,
        "features": {
            CAMERA: {"dtype": "video", "shape": [size[0], size[1], 3], "names": ["height", "width", "channels"],
                     "info": {"video.height": size[0], "video.width": size[1], "video.codec": codec.codec,
                              "video.pix_fmt": codec.pix_fmt, "video.is_depth_map": False, "video.fps": FPS,
                              "video.channels": 3, "has_audio": False}},
            "observation.state": {"dtype": "float64", "shape": [5], "names": STATE_NAMES},
            "action": {"dtype": "float64", "shape": [5], "names": ACTION_NAMES},
            "timestamp": {"dtype": "float32", **scalar},
            **{name: {"dtype": "int64", **scalar} for name in ("frame_index", "episode_index", "index", "task_index",
                                                                ELEMENT_COLUMN, SEMANTIC_COLUMN)},
        },
        "element_names": list(ELEMENT_VOCABULARY),
    }

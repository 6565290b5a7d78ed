"""Episode files in RoboNet's HDF5 layout, with this project's additions beside its keys.

RoboNet keys (its ``file_2_hdf5``): ``file_version``; ``env`` (attrs ``n_cams``,
``cam_encoding``), ``env/cam0_video/frame{t}`` (one encoded image per frame) or
``env/cam0_video/frames`` (mp4 bytes), ``env/state`` (T, sdim); ``policy/actions``
(T - 1, adim); ``misc``; ``metadata`` (attrs only). Our additions are listed in
``docs/dataset.md``. Files are written to a temporary name and renamed, so a
partial file is never visible under an episode's name.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import cv2
import h5py
import numpy as np

from collect.episode import ELEMENT_VOCABULARY, Episode, GraspRecord
from collect.files import SOFTWARE_VERSION, atomic_write
from sim.camera import CameraIntrinsics

FILE_VERSION = "0.1.0"
ENCODINGS = ("png", "jpeg")


class EpisodeFileError(ValueError):
    """An episode file that is missing, corrupt, truncated or not in the expected layout."""

    def __init__(self, path: str | Path, problem: str):
        super().__init__(f"{path}: {problem}")
        self.path = Path(path)


def encode_frame(rgb: np.ndarray, encoding: str) -> np.ndarray:
    ok, buffer = cv2.imencode(f".{'jpg' if encoding == 'jpeg' else 'png'}", rgb[..., ::-1])
    if not ok:
        raise RuntimeError(f"could not encode a frame as {encoding}")
    return buffer.reshape(-1)


def write_episode(path: str | Path, episode: Episode, encoding: str = "png") -> Path:
    """Write ``episode`` atomically; ``encoding`` is png (lossless) or jpeg (RoboNet's)."""
    if encoding not in ENCODINGS:
        raise ValueError(f"--image-encoding must be one of {ENCODINGS}, got {encoding!r}")
    with atomic_write(path) as tmp, h5py.File(tmp, "w") as f:
        _write(f, episode, encoding)
    return Path(path)


def _write(f: h5py.File, ep: Episode, encoding: str) -> None:
    t, h, w, _ = ep.rgb.shape
    f["file_version"] = FILE_VERSION
    env = f.create_group("env")
    env.attrs["n_cams"] = 1
    env.attrs["cam_encoding"] = encoding
    video = env.create_group("cam0_video")
    video.attrs.update({"shape": (h, w, 3), "T": t, "image_format": "RGB"})
    for i, frame in enumerate(ep.rgb):
        video.create_dataset(f"frame{i}", data=encode_frame(frame, encoding))
    compress = {"compression": "gzip", "shuffle": True}
    env.create_dataset("state", data=ep.states)
    env.create_dataset("cam0_depth", data=ep.depth.astype(np.float32), **compress)
    env.create_dataset("cam0_segmentation", data=ep.segmentation.astype(np.uint8), **compress)
    env.create_dataset("joint_pos", data=ep.joint_pos)
    env.create_dataset("cam0_intrinsics", data=ep.camera_intrinsics)
    env.create_dataset("cam0_extrinsics", data=ep.camera_extrinsics)

    policy = f.create_group("policy")
    policy.create_dataset("actions", data=ep.actions)
    policy.create_dataset("semantic_index", data=ep.semantic_index)
    policy.create_dataset("element_index", data=ep.element_index)
    policy.create_dataset("movement_index", data=ep.movement_index)
    policy.attrs["element_names"] = list(ELEMENT_VOCABULARY)

    misc = f.create_group("misc")
    misc.create_dataset("object_positions", data=ep.object_positions, **compress)
    misc.attrs["object_names"] = ep.object_names
    grasps = misc.create_group("grasps")
    records = ep.grasps
    grasps.create_dataset("grasp_point", data=np.array([g.grasp_point for g in records]).reshape(-1, 3))
    grasps.create_dataset("target_point", data=np.array([g.target_point for g in records]).reshape(-1, 3))
    grasps.create_dataset("yaw", data=np.array([g.yaw for g in records], dtype=np.float64))
    grasps.create_dataset("opening", data=np.array([g.opening for g in records], dtype=np.float64))
    grasps.create_dataset("lifted", data=np.array([g.lifted for g in records], dtype=np.float64))
    grasps.create_dataset("success", data=np.array([g.success for g in records], dtype=bool))
    grasps.attrs["object"] = [g.object for g in records]

    meta = f.create_group("metadata")
    meta.attrs.update({
        "robot": "panda", "gripper": "parallel", "action_space": "x y z theta gripper",
        "camera_configuration": "front", "image_format": "RGB", "low_bound": (-1, -1, -1, -1, -1),
        "sim": True, "policy": ep.policy, "seed": ep.seed, "software_version": SOFTWARE_VERSION,
        "grasp_success": bool(any(g.success for g in records)),
    })


def episode_length(f: h5py.File, path: str | Path) -> int:
    """Usable frames: min(state T, image T, actions + 1), RoboNet's rule."""
    try:
        env, video = f["env"], f["env/cam0_video"]
        states, actions = f["env/state"].shape[0], f["policy/actions"].shape[0]
        images = int(video.attrs["T"]) if "T" in video.attrs else len(video)
        encoding = env.attrs["cam_encoding"]
    except KeyError as missing:
        raise EpisodeFileError(path, f"not a RoboNet-layout episode: missing {missing}") from None
    if isinstance(encoding, bytes):
        encoding = encoding.decode()
    if encoding not in ("mp4", "jpeg", "png"):
        raise EpisodeFileError(path, f"unknown env.attrs['cam_encoding'] {encoding!r}")
    return min(states, images, actions + 1)


def read_frames(f: h5py.File, path: str | Path, start: int, stop: int) -> np.ndarray:
    """RGB frames [start, stop) as (n, H, W, 3) uint8, whatever the file's encoding."""
    encoding = f["env"].attrs["cam_encoding"]
    encoding = encoding.decode() if isinstance(encoding, bytes) else encoding
    video = f["env/cam0_video"]
    if encoding == "mp4":
        frames = decode_mp4(np.asarray(video["frames"]).tobytes(), path)[start:stop]
        if len(frames) < stop - start:
            raise EpisodeFileError(path, f"mp4 holds {len(frames) + start} frames, need {stop}")
        return frames
    out = []
    for t in range(start, stop):
        key = f"frame{t}"
        if key not in video:
            raise EpisodeFileError(path, f"env/cam0_video/{key} is missing (truncated file?)")
        image = cv2.imdecode(np.asarray(video[key]), cv2.IMREAD_COLOR)
        if image is None:
            raise EpisodeFileError(path, f"env/cam0_video/{key} is not a decodable {encoding} image")
        out.append(image[..., ::-1])
    return np.stack(out)


def read_segmentation(f: h5py.File, path: str | Path, start: int, stop: int) -> np.ndarray:
    """Object masks [start, stop) as (n, H, W) uint8: k + 1 where ``misc`` object ``k`` is seen."""
    if "env/cam0_segmentation" not in f:
        raise EpisodeFileError(path, "no env/cam0_segmentation (files collected before object masks were recorded: collect again)")
    return f["env/cam0_segmentation"][start:stop]


def decode_mp4(data: bytes, path: str | Path) -> np.ndarray:
    """All frames of an mp4 byte string as (T, H, W, 3) RGB uint8 (OpenCV's FFmpeg)."""
    with tempfile.NamedTemporaryFile(suffix=".mp4") as tmp:
        tmp.write(data)
        tmp.flush()
        capture = cv2.VideoCapture(tmp.name)
        frames = []
        while True:
            ok, frame = capture.read()
            if not ok:
                break
            frames.append(frame[..., ::-1])
        capture.release()
    if not frames:
        raise EpisodeFileError(path, "env/cam0_video/frames is not a decodable mp4")
    return np.stack(frames)


def open_episode(path: str | Path) -> h5py.File:
    """Open an episode file for reading, with an error that names it when that fails."""
    try:
        return h5py.File(path, "r")
    except FileNotFoundError:
        raise EpisodeFileError(path, "no such file") from None
    except OSError as error:
        raise EpisodeFileError(path, f"not a readable HDF5 file ({error})") from None


def read_camera(f: h5py.File, path: str | Path,
                image_size: tuple[int, int]) -> tuple[CameraIntrinsics, np.ndarray, np.ndarray]:
    """The front camera of the open episode file ``f`` (at ``path``) for its frames resized to
    ``image_size`` (H, W): intrinsics, position (3,; m) and rotation (3, 3; the camera's axes as
    columns), both in the world frame."""
    if "cam0_intrinsics" not in f.get("env", {}):
        raise EpisodeFileError(path, "no env/cam0_intrinsics: the camera it was recorded with is unknown")
    k, extrinsics = f["env/cam0_intrinsics"][:], f["env/cam0_extrinsics"][:]
    stored_h, stored_w = f["env/cam0_video"].attrs["shape"][:2]
    sx, sy = image_size[1] / stored_w, image_size[0] / stored_h  # resizing scales pixel coordinates
    camera = CameraIntrinsics(k[0, 0] * sx, k[1, 1] * sy, k[0, 2] * sx, k[1, 2] * sy, *image_size)
    return camera, extrinsics[:3, 3], extrinsics[:3, :3]


def read_episode(path: str | Path) -> Episode:
    """The whole of one of our episode files (RoboNet files: see ``collect.dataset``)."""
    with open_episode(path) as f:
        n = episode_length(f, path)
        if "policy/element_index" not in f:
            raise EpisodeFileError(path, "a RoboNet file, not one of ours: read it with EpisodeDataset")
        g = f["misc/grasps"]
        grasps = [GraspRecord(p, float(y), q, float(o), str(name), float(lift), bool(s))
                  for p, y, q, o, name, lift, s in zip(g["grasp_point"][:], g["yaw"][:], g["target_point"][:],
                                                       g["opening"][:], g.attrs["object"], g["lifted"][:],
                                                       g["success"][:])]
        return Episode(
            rgb=read_frames(f, path, 0, n), depth=f["env/cam0_depth"][:n], states=f["env/state"][:n],
            joint_pos=f["env/joint_pos"][:n], actions=f["policy/actions"][: n - 1],
            semantic_index=f["policy/semantic_index"][: n - 1], element_index=f["policy/element_index"][: n - 1],
            movement_index=f["policy/movement_index"][: n - 1],
            object_names=[str(s) for s in f["misc"].attrs["object_names"]],
            object_positions=f["misc/object_positions"][:n], segmentation=read_segmentation(f, path, 0, n),
            camera_intrinsics=f["env/cam0_intrinsics"][:],
            camera_extrinsics=f["env/cam0_extrinsics"][:], seed=int(f["metadata"].attrs["seed"]),
            policy=str(f["metadata"].attrs["policy"]), grasps=grasps)


def episode_counts(path: str | Path) -> dict:
    """What a collection summary counts in one of our files, without decoding images: frames,
    element name per step, grasp successes, and the fraction of the image the first grasp's
    object covers (mean over frames; None without a grasp or segmentation)."""
    with open_episode(path) as f:
        names = [str(n) for n in f["policy"].attrs["element_names"]]
        objects = [str(n) for n in f["misc"].attrs["object_names"]]
        grasped = [str(n) for n in f["misc/grasps"].attrs["object"] if n]
        area = None
        if grasped and "env/cam0_segmentation" in f:
            area = float((f["env/cam0_segmentation"][:] == objects.index(grasped[0]) + 1).mean())
        return {"frames": f["env/state"].shape[0], "elements": [names[j] for j in f["policy/element_index"][:]],
                "grasp_success": f["misc/grasps/success"][:].astype(bool), "grasped_object_area": area}

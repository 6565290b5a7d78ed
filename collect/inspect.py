"""``inspect-episodes``: dataset statistics, a labelled contact sheet and a GIF."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import cv2
import numpy as np

from collect.dataset import find_episode_files
from collect.episode import ELEMENT_VOCABULARY, Episode
from collect.episode_file import EpisodeFileError, read_episode
from sim.media import contact_sheet, upscale, write_gif, write_png

SCALE = 3  # 48x64 frames are enlarged so that labels are legible


def _caption(frame: np.ndarray, text: str) -> np.ndarray:
    image = np.ascontiguousarray(upscale(frame, SCALE))
    cv2.putText(image, text, (3, 12), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (255, 255, 255), 2, cv2.LINE_AA)
    cv2.putText(image, text, (3, 12), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (20, 20, 20), 1, cv2.LINE_AA)
    return image


def frame_labels(episode: Episode) -> list[str]:
    """The element that produced each frame ("start" for the first)."""
    names = [ELEMENT_VOCABULARY[i] if i >= 0 else "?" for i in episode.element_index]
    return ["start"] + [f"{name} {k}" for name, k in zip(names, episode.movement_index)]


def labelled_sheet(episode: Episode, columns: int = 8) -> np.ndarray:
    """Every frame of ``episode`` with its element label, row by row."""
    return contact_sheet([_caption(f, t) for f, t in zip(episode.rgb, frame_labels(episode))], columns)


def episode_gif_frames(episode: Episode) -> list[np.ndarray]:
    return [_caption(f, t) for f, t in zip(episode.rgb, frame_labels(episode))]


def inspect_dataset(data: Path, out: Path, sheet_episodes: int = 4) -> dict:
    """Statistics over every episode file in ``data`` and pictures of the first few."""
    files = find_episode_files([data])
    if not files:
        raise FileNotFoundError(f"{data}: no episode files (*.hdf5) found")
    policies: Counter[str] = Counter()
    elements: Counter[str] = Counter()
    lengths, attempts, successes, unreadable, shown = [], 0, 0, [], []
    for path in files:
        try:
            episode = read_episode(path)
        except EpisodeFileError as error:
            unreadable.append(str(error))
            continue
        policies[episode.policy] += 1
        elements.update(ELEMENT_VOCABULARY[i] for i in episode.element_index)
        lengths.append(episode.length)
        attempts += len(episode.grasps)
        successes += sum(g.success for g in episode.grasps)
        if len(shown) < sheet_episodes:
            shown.append(episode)
    if not shown:
        raise ValueError(f"{data}: none of the {len(files)} files could be read: {unreadable[0]}")
    rows = [labelled_sheet(ep, columns=max(ep.length for ep in shown)) for ep in shown]
    width = max(r.shape[1] for r in rows)
    sheet = np.concatenate([np.pad(r, ((0, 6), (0, width - r.shape[1]), (0, 0)), constant_values=255)
                            for r in rows])
    lines = [f"{len(lengths)} episodes, {sum(lengths)} frames (length {min(lengths)}..{max(lengths)}, "
             f"mean {np.mean(lengths):.1f}) in {data}",
             "policies: " + ", ".join(f"{k} {v}" for k, v in policies.items())]
    if attempts:
        lines.append(f"grasp success: {successes}/{attempts} = {successes / attempts:.1%}")
    lines.append("frames per element: " + ", ".join(f"{k} {v}" for k, v in elements.items()))
    if unreadable:
        lines.append(f"{len(unreadable)} unreadable files, first: {unreadable[0]}")
    return {"text": "\n".join(lines), "contact_sheet": write_png(out / "contact_sheet.png", sheet),
            "gif": write_gif(out / "episode.gif", episode_gif_frames(shown[0]))}

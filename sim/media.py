"""Pictures people look at: contact sheets (PNG) and animations (GIF)."""

from __future__ import annotations

from pathlib import Path

import imageio.v3 as iio
import numpy as np


def contact_sheet(frames: list[np.ndarray] | np.ndarray, columns: int = 8, gap: int = 2) -> np.ndarray:
    """Tile (H, W, 3) uint8 frames row by row with a white ``gap`` (pixels) between them."""
    frames = [np.asarray(f) for f in frames]
    if not frames:
        raise ValueError("contact_sheet needs at least one frame")
    h, w, c = frames[0].shape
    rows = -(-len(frames) // columns)
    sheet = np.full((rows * (h + gap) - gap, min(columns, len(frames)) * (w + gap) - gap, c), 255, np.uint8)
    for i, frame in enumerate(frames):
        r, k = divmod(i, columns)
        sheet[r * (h + gap): r * (h + gap) + h, k * (w + gap): k * (w + gap) + w] = frame
    return sheet


def upscale(image: np.ndarray, factor: int) -> np.ndarray:
    """Nearest-neighbour enlargement, so 48x64 frames stay crisp when viewed."""
    return np.repeat(np.repeat(image, factor, axis=0), factor, axis=1)


def write_png(path: str | Path, image: np.ndarray) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    iio.imwrite(path, image)
    return path


def write_gif(path: str | Path, frames: list[np.ndarray], fps: float = 10.0) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    iio.imwrite(path, np.stack(frames), duration=1000.0 / fps, loop=0)
    return path

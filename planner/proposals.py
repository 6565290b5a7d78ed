"""Where to look: grasp points and drop targets read from the goal image.

The goal image and the current frame both show the arm at its start pose (goals are
recorded after the retreat), so the pixels where they differ are the objects that
must move: where one lies now that the goal shows elsewhere, and where the goal shows
one that is not there now. Heap points (world frame, from the depth camera) whose
projection lands on a differing pixel are the grasp proposals. Differing pixels where
the current depth sees the bare box floor are where the goal shows something new; their
rays meet a plane just above the floor at the target proposals.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from sim.camera import pixel_points, pixels_to_plane, project_points
from sim.env import PandaHeapEnv


@dataclass(frozen=True)
class ProposalConfig:
    threshold: float = 0.1  # mean absolute RGB difference (of 1) above which a pixel differs
    opening: int = 3  # px: differing regions narrower than this (shadows, nudged edges) are dropped
    # The same for where the goal shows something new: an object dropped by the front wall
    # shows there as a strip 2 px tall, the wall hiding the rest (7 of 100 tasks of seeds
    # 1000-1019, 2000-2039, 3000-3039 proposed no target or a centre 10-22 cm off; 3 with 2 px).
    target_opening: int = 2
    dilation: int = 1  # px: grasp points may lie this far outside the differing pixels (object edges)
    floor_clearance: float = 0.012  # a pixel sees the floor when its point is this close to it (m)
    target_height: float = 0.02  # m above the floor: about the top of a lying object
    min_region: int = 6  # px: smaller regions where the goal shows something new propose no target


@dataclass
class Proposals:
    """Grasp points (N, 3) and target points (M, 3), world frame (m); either may be empty."""

    grasp_points: np.ndarray
    target_points: np.ndarray
    difference: np.ndarray  # (H, W) bool: the pixels where current and goal differ


def _differing(current: np.ndarray, goal: np.ndarray, threshold: float) -> np.ndarray:
    """(H, W) bool: where two (H, W, 3) uint8 images differ by more than ``threshold`` (of 1)."""
    return np.abs(current.astype(np.float32) - goal.astype(np.float32)).mean(axis=2) / 255 > threshold


def _opened(mask: np.ndarray, width: int) -> np.ndarray:
    """``mask`` without its regions narrower than ``width`` px."""
    return ndimage.binary_opening(mask, np.ones((width, width)))


def difference_mask(current: np.ndarray, goal: np.ndarray, cfg: ProposalConfig = ProposalConfig()) -> np.ndarray:
    """(H, W) bool: where two (H, W, 3) uint8 images differ by more than ``cfg.threshold``, in
    regions at least ``cfg.opening`` px wide."""
    return _opened(_differing(current, goal, cfg.threshold), cfg.opening)


def propose(env: PandaHeapEnv, heap: np.ndarray, current: np.ndarray, goal: np.ndarray,
            cfg: ProposalConfig = ProposalConfig()) -> Proposals:
    """Grasp and target proposals for moving the scene of ``current`` towards ``goal``
    ((H, W, 3) uint8 at the camera's image size); ``heap`` are the heap's surface points."""
    height, width = current.shape[:2]
    intrinsics, pose = env.camera_intrinsics(height, width), env.camera_pose()
    differing = _differing(current, goal, cfg.threshold)
    mask = _opened(differing, cfg.opening)
    near = ndimage.binary_dilation(mask, iterations=cfg.dilation) if cfg.dilation else mask
    uv = np.floor(project_points(heap, intrinsics, *pose)).astype(int)
    visible = (uv[:, 0] >= 0) & (uv[:, 0] < width) & (uv[:, 1] >= 0) & (uv[:, 1] < height)
    on_difference = np.zeros(len(heap), bool)
    on_difference[visible] = near[uv[visible, 1], uv[visible, 0]]
    floor_z = env.config.scene.floor_z
    seen = pixel_points(env.render(height, width, depth=True), intrinsics, *pose)
    box_center, half = np.array(env.config.scene.box_center), np.array(env.config.scene.box_inner) / 2
    in_box = np.all(np.abs(seen[..., :2] - box_center) < half, axis=-1)
    floor_now = in_box & (seen[..., 2] < floor_z + cfg.floor_clearance)
    regions, count = ndimage.label(_opened(differing, cfg.target_opening) & floor_now)
    sizes = np.bincount(regions.ravel(), minlength=count + 1)
    new = (sizes >= cfg.min_region)[regions] & (regions > 0)
    targets = pixels_to_plane(np.argwhere(new), intrinsics, *pose, floor_z + cfg.target_height)
    return Proposals(heap[on_difference], targets, mask)

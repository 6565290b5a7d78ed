"""The paper's grasp heuristic: sample grasp points on the heap's surface in the point cloud.

The camera's depth image (rendered at ``depth_size``, independent of the stored
image size) becomes a world-frame point cloud; points inside the box and above its
floor are the heap's surface. A grasp point is one of them, lowered a little into
the object; the yaw closes the fingers across the narrow side of the local surface
patch, and the fingers pre-open to that patch's width plus a margin.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from collect.hierarchy import GRASP_AND_MOVE, SemanticAction, SemanticActionType
from sim.env import PandaHeapEnv
from sim.scripted import closing_yaw, width_across


@dataclass(frozen=True)
class SamplerConfig:
    depth_size: tuple[int, int] = (120, 160)  # (height, width) of the depth render used
    floor_clearance: float = 0.012  # points this high above the floor are heap, not floor (m)
    wall_margin: float = 0.02  # ignore points this close to the walls (m)
    grasp_depth: float = 0.02  # TCP goes this far below the sensed surface (m)
    patch_radius: float = 0.03  # neighbourhood that sets yaw and opening (m)
    opening_margin: float = 0.025  # finger opening beyond the patch width (m)
    drop_zone: tuple[float, float, float, float] | None = None  # x0, x1, y0, y1 (m); None: the box
    drop_height: float = 0.06  # target point above the box floor (m)
    target_clearance: float = 0.0  # a target at least this far (m, horizontally) from every heap point; 0: anywhere


TARGET_DRAWS = 64  # tries at a target on free floor before taking the freest one


def heap_points(env: PandaHeapEnv, cfg: SamplerConfig) -> np.ndarray:
    """World-frame points (N, 3) of the heap's visible surface."""
    scene = env.config.scene
    points = env.point_cloud(env.render(*cfg.depth_size, depth=True))
    half = np.array(scene.box_inner) / 2 - cfg.wall_margin
    inside = np.all(np.abs(points[:, :2] - np.array(scene.box_center)) < half, axis=1)
    in_box = (points[:, 2] > scene.floor_z + cfg.floor_clearance) & (
        points[:, 2] < scene.floor_z + scene.box_wall_height + 0.05)
    return points[inside & in_box]


def sample_target(env: PandaHeapEnv, rng: np.random.Generator, cfg: SamplerConfig,
                  points: np.ndarray | None = None) -> np.ndarray:
    """A drop point in the drop zone (default: anywhere in the box) at ``drop_height``. With
    ``cfg.target_clearance``, on free floor: the first of up to ``TARGET_DRAWS`` draws that
    far (xy) from every heap point in ``points`` (N, 3), else the draw farthest from them."""
    scene = env.config.scene
    if cfg.drop_zone is None:
        low, high = env.workspace_low[:2], env.workspace_high[:2]
    else:
        x0, x1, y0, y1 = cfg.drop_zone
        low, high = np.array([x0, y0]), np.array([x1, y1])
    if not cfg.target_clearance or points is None or len(points) == 0:
        return np.array([*rng.uniform(low, high), scene.floor_z + cfg.drop_height])
    best, best_gap = None, -1.0
    for _ in range(TARGET_DRAWS):
        xy = rng.uniform(low, high)
        gap = float(np.min(np.linalg.norm(points[:, :2] - xy, axis=1)))
        if gap >= cfg.target_clearance:
            best = xy
            break
        if gap > best_gap:
            best, best_gap = xy, gap
    return np.array([*best, scene.floor_z + cfg.drop_height])


def grasp_at(env: PandaHeapEnv, points: np.ndarray, surface: np.ndarray, target: np.ndarray,
             cfg: SamplerConfig = SamplerConfig(), kind: SemanticActionType = GRASP_AND_MOVE,
             fallback_yaw: float = 0.0, yaw_offset: float = 0.0) -> SemanticAction:
    """The grasp of heap surface point ``surface`` (one of ``points``), bringing it to ``target``.

    The yaw closes the fingers across the local patch (``fallback_yaw`` where the patch has
    fewer than 3 points), plus ``yaw_offset``; the opening is the patch width plus a margin.
    """
    patch = _patch(points, surface, cfg)
    yaw = (closing_yaw(patch) if len(patch) >= 3 else fallback_yaw) + yaw_offset
    opening = min(width_across(patch, yaw) + cfg.opening_margin, 2 * env.finger_travel)
    grasp = surface - np.array([0.0, 0.0, cfg.grasp_depth])
    return SemanticAction(grasp_point=grasp, yaw=yaw, target_point=np.asarray(target, float), opening=opening,
                          kind=kind)


def _patch(points: np.ndarray, surface: np.ndarray, cfg: SamplerConfig) -> np.ndarray:
    patch = points[np.linalg.norm(points[:, :2] - surface[:2], axis=1) < cfg.patch_radius]
    # The patch is the part of the surface near the picked point's height: its own object.
    return patch[patch[:, 2] > surface[2] - 0.03]


def centring_offset(points: np.ndarray, grasp: np.ndarray, yaw: float, floor_z: float,
                    cfg: SamplerConfig = SamplerConfig()) -> np.ndarray:
    """Where (m, world xy, from ``grasp``'s xy) the middle of what fingers closing along
    (cos ``yaw``, sin ``yaw``) at ``grasp`` hold is, read from the heap's surface ``points`` (N, 3):
    closing, the fingers centre it under the gripper (docs/results/carry/centring_probe/: the
    object then lands 0.92 of its offset nearer). The surface is the contiguous run of points
    (gaps under 1 cm) through the grasp along the closing line (within 1 cm of it, 6 cm either
    side), no lower than 3 cm under its top there; zero where nothing is there."""
    closing = np.array([np.cos(yaw), np.sin(yaw)])
    relative = np.asarray(points)[:, :2] - np.asarray(grasp)[:2]
    along, across = relative @ closing, relative @ np.array([-closing[1], closing[0]])
    line = np.abs(across) < 0.01
    under = line & (np.abs(along) < 0.01)
    top = points[under, 2].max() if under.any() else floor_z
    on = np.sort(along[line & (np.abs(along) < 0.06) & (points[:, 2] > max(floor_z + cfg.floor_clearance, top - 0.03))])
    if not len(on):
        return np.zeros(2)
    gaps = np.diff(on) >= 0.01
    run = np.cumsum(np.concatenate([[0], gaps]))  # which contiguous run each point is in
    inside = on[run == run[np.argmin(np.abs(on))]]
    return (inside[0] + inside[-1]) / 2 * closing


def sample_grasp(env: PandaHeapEnv, rng: np.random.Generator, cfg: SamplerConfig = SamplerConfig(),
                 kind: SemanticActionType = GRASP_AND_MOVE) -> SemanticAction | None:
    """A grasp on a random heap surface point, or None when the box looks empty."""
    points = heap_points(env, cfg)
    if len(points) == 0:
        return None
    surface = points[int(rng.integers(len(points)))]
    fallback = float(rng.uniform(-np.pi / 2, np.pi / 2)) if len(_patch(points, surface, cfg)) < 3 else 0.0
    return grasp_at(env, points, surface, sample_target(env, rng, cfg, points), cfg, kind, fallback)


def object_at(env: PandaHeapEnv, point: np.ndarray) -> str | None:
    """Name of the object nearest to ``point`` (simulator truth), if within 3 cm of it."""
    best, best_distance = None, 0.03
    for state in env.object_states():
        if state.vertices is not None:
            distance = np.linalg.norm(state.vertices - point, axis=1).min()
        else:
            spec = next(s for s in env.objects if s.name == state.name)
            distance = max(np.linalg.norm(state.position - point) - spec.size.max() / 2, 0.0)
        if distance < best_distance:
            best, best_distance = state.name, distance
    return best

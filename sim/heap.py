"""Random heaps of soft (flexcomp) and rigid objects, sampled from a seed.

Sizes are full extents in metres; positions are world-frame drop points above the
box. Soft objects are 3D flexcomps whose edges are equality constraints; their
stiffness is the constraint time constant (s): smaller is stiffer.
"""

from __future__ import annotations

import colorsys
from dataclasses import dataclass

import numpy as np
from dm_control import mjcf

SOFT_SHAPES = ("ellipsoid", "box", "cylinder")
RIGID_SHAPES = ("box", "cylinder", "sphere")


@dataclass(frozen=True)
class HeapConfig:
    """What a heap is made of; ranges are inclusive (low, high)."""

    soft_count: tuple[int, int] = (4, 8)
    rigid_count: tuple[int, int] = (0, 3)
    soft_size: tuple[float, float] = (0.03, 0.07)
    rigid_size: tuple[float, float] = (0.03, 0.05)
    soft_mass: tuple[float, float] = (0.02, 0.10)
    rigid_mass: tuple[float, float] = (0.03, 0.15)
    soft_timeconst: tuple[float, float] = (0.008, 0.03)
    soft_points: int = 3  # flexcomp points per axis
    friction: float = 1.5
    contact_timeconst: float = 0.008  # s; at least twice the physics timestep
    drop_clearance: float = 0.03  # gap between the box floor and the lowest object (m)
    layer_height: float = 0.075  # vertical spacing of drop layers when the grid is full (m)
    grid: tuple[int, int] = (3, 4)  # drop cells along the box's x and y


@dataclass(frozen=True)
class ObjectSpec:
    name: str
    soft: bool
    shape: str
    size: np.ndarray  # full extents (x, y, z), m
    mass: float  # kg
    rgba: tuple[float, float, float, float]
    position: np.ndarray  # drop position of the centre, world frame, m
    yaw: float  # rad
    timeconst: float  # edge stiffness of soft objects (s); 0 for rigid ones


def _colour(rng: np.random.Generator) -> tuple[float, float, float, float]:
    r, g, b = colorsys.hsv_to_rgb(rng.uniform(), rng.uniform(0.5, 0.9), rng.uniform(0.55, 0.95))
    return (r, g, b, 1.0)


def sample_heap(rng: np.random.Generator, cfg: HeapConfig, box_center: np.ndarray,
                box_inner: np.ndarray, floor_z: float) -> list[ObjectSpec]:
    """Objects and their drop positions on a jittered grid, so that none overlap.

    The grid has one cell per object in a single layer (3 x 4 cells by default):
    soft bodies dropped onto each other interlock and multiply contacts, so the
    heap is a dense clutter of touching objects rather than a tall pile.
    """
    n_soft = int(rng.integers(cfg.soft_count[0], cfg.soft_count[1] + 1))
    n_rigid = int(rng.integers(cfg.rigid_count[0], cfg.rigid_count[1] + 1))
    kinds = [True] * n_soft + [False] * n_rigid
    rng.shuffle(kinds)

    cells_x, cells_y = cfg.grid
    cell = box_inner / np.array([cells_x, cells_y])
    slots = [(layer, ix, iy) for layer in range(len(kinds)) for ix in range(cells_x)
             for iy in range(cells_y)][: len(kinds)]
    specs = []
    for index, (soft, (layer, ix, iy)) in enumerate(zip(kinds, slots)):
        shapes = SOFT_SHAPES if soft else RIGID_SHAPES
        shape = shapes[int(rng.integers(len(shapes)))]
        size_range = cfg.soft_size if soft else cfg.rigid_size
        size = rng.uniform(*size_range, size=3)
        if shape in ("cylinder", "sphere"):
            size[1] = size[0]
        if shape == "sphere":
            size[2] = size[0]
        # Any yaw keeps the footprint inside its circumscribed circle, hence inside the cell.
        slack = np.maximum(cell / 2 - np.linalg.norm(size[:2]) / 2, 0.0)
        centre_xy = box_center - box_inner / 2 + cell * (np.array([ix, iy]) + 0.5)
        xy = centre_xy + rng.uniform(-slack, slack)
        z = floor_z + cfg.drop_clearance + size[2] / 2 + layer // (cells_x * cells_y) * cfg.layer_height
        mass_range = cfg.soft_mass if soft else cfg.rigid_mass
        specs.append(ObjectSpec(
            name=f"{'soft' if soft else 'rigid'}{index}", soft=soft, shape=shape, size=size,
            mass=float(rng.uniform(*mass_range)), rgba=_colour(rng), position=np.array([*xy, z]),
            yaw=float(rng.uniform(-np.pi, np.pi)),
            timeconst=float(rng.uniform(*cfg.soft_timeconst)) if soft else 0.0))
    return specs


def add_object(root: mjcf.RootElement, spec: ObjectSpec, cfg: HeapConfig) -> None:
    """Add one object to the world body of ``root``."""
    quat = [np.cos(spec.yaw / 2), 0, 0, np.sin(spec.yaw / 2)]
    friction = [cfg.friction, 0.02, 0.002]
    if spec.soft:
        n = cfg.soft_points
        flex = root.worldbody.add(
            "flexcomp", name=spec.name, type=spec.shape, dim=3, count=[n, n, n],
            spacing=spec.size / (n - 1), radius=0.004, mass=spec.mass, rgba=spec.rgba,
            pos=spec.position, quat=quat)
        flex.edge.set_attributes(equality="true", solref=[spec.timeconst, 1.0])
        # Stiff contacts (time constant 2 timesteps) keep stacked flexes from sinking into
        # each other, which otherwise multiplies element-element contacts (and cost) ~5x.
        flex.contact.set_attributes(condim=4, friction=friction, selfcollide="none",
                                    solref=[cfg.contact_timeconst, 1.0])
        return
    body = root.worldbody.add("body", name=spec.name, pos=spec.position, quat=quat)
    body.add("freejoint", name=spec.name)
    half = spec.size / 2
    geom_size = {"box": half, "cylinder": [half[0], half[2]], "sphere": [half[0]]}[spec.shape]
    body.add("geom", name=spec.name, type=spec.shape, size=geom_size, mass=spec.mass,
             rgba=spec.rgba, condim=4, friction=friction)

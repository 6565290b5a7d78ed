"""The work cell: table, grey plastic box, front RGB-D camera, Panda and a heap.

World frame: origin on the table top at the robot's base, x forward (towards the
box and the camera), z up. Lengths in metres.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np
from dm_control import mjcf

from sim.heap import HeapConfig, ObjectSpec, add_object, sample_heap
from sim.panda import WORLD_COLLISION, build_panda

CAMERA = "front"
BOX_GREY = (0.55, 0.56, 0.58, 1.0)


@dataclass(frozen=True)
class SceneConfig:
    """Geometry of the cell and physics settings that make soft grasps hold."""

    box_center: tuple[float, float] = (0.52, 0.0)
    box_inner: tuple[float, float] = (0.30, 0.40)  # inside extents along x, y
    box_wall_height: float = 0.08  # above the box floor
    box_wall_thickness: float = 0.01
    box_floor_thickness: float = 0.01
    camera_pos: tuple[float, float, float] = (0.98, 0.0, 0.56)
    camera_target: tuple[float, float, float] = (0.52, 0.0, 0.08)
    camera_fovy: float = 30.0  # deg: the box fills the image, as the paper's front camera frames it
    max_render_size: tuple[int, int] = (480, 640)  # largest image (height, width) asked for
    timestep: float = 0.004
    impratio: float = 10.0
    heap: HeapConfig = field(default_factory=HeapConfig)

    @property
    def floor_z(self) -> float:
        """Height of the box's inner floor (m)."""
        return self.box_floor_thickness


def _look_at_xyaxes(pos: np.ndarray, target: np.ndarray) -> list[float]:
    """MuJoCo camera ``xyaxes`` for a camera at ``pos`` looking at ``target``."""
    forward = target - pos
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    return [*right, *up]


def _add_box(root: mjcf.RootElement, cfg: SceneConfig) -> None:
    cx, cy = cfg.box_center
    ix, iy = np.array(cfg.box_inner) / 2
    t, h, f = cfg.box_wall_thickness, cfg.box_wall_height, cfg.box_floor_thickness
    box = root.worldbody.add("body", name="box", pos=[cx, cy, 0])
    style = dict(type="box", rgba=BOX_GREY, friction=[0.6, 0.005, 0.0001], **WORLD_COLLISION)
    box.add("geom", name="box_floor", pos=[0, 0, f / 2], size=[ix + t, iy + t, f / 2], **style)
    wall_z = f + h / 2
    box.add("geom", name="box_wall_near", pos=[-ix - t / 2, 0, wall_z], size=[t / 2, iy + t, h / 2], **style)
    box.add("geom", name="box_wall_far", pos=[ix + t / 2, 0, wall_z], size=[t / 2, iy + t, h / 2], **style)
    box.add("geom", name="box_wall_left", pos=[0, iy + t / 2, wall_z], size=[ix, t / 2, h / 2], **style)
    box.add("geom", name="box_wall_right", pos=[0, -iy - t / 2, wall_z], size=[ix, t / 2, h / 2], **style)


def build_scene(cfg: SceneConfig, objects: list[ObjectSpec]) -> mjcf.RootElement:
    """The whole cell with ``objects`` at their drop positions."""
    root = mjcf.RootElement(model="panda_heap")
    root.compiler.angle = "radian"
    root.option.timestep = cfg.timestep
    root.option.integrator = "implicitfast"
    root.option.cone = "elliptic"
    root.option.impratio = cfg.impratio
    root.visual.quality.shadowsize = 0  # shadows cost ~100x in software rendering
    root.visual.__getattr__("global").offheight = cfg.max_render_size[0]
    root.visual.__getattr__("global").offwidth = cfg.max_render_size[1]
    root.visual.headlight.ambient = [0.45, 0.45, 0.45]
    root.visual.headlight.diffuse = [0.35, 0.35, 0.35]
    root.visual.map.znear = 0.02

    root.worldbody.add("light", pos=[0.5, 0.3, 1.5], dir=[0, -0.2, -1], diffuse=[0.5, 0.5, 0.5],
                       castshadow=False)
    root.worldbody.add("geom", name="floor", type="plane", pos=[0, 0, -0.75], size=[3, 3, 0.1],
                       rgba=[0.3, 0.3, 0.32, 1], **WORLD_COLLISION)
    root.worldbody.add("geom", name="table", type="box", pos=[0.45, 0, -0.02], size=[0.6, 0.6, 0.02],
                       rgba=[0.62, 0.5, 0.38, 1], **WORLD_COLLISION)
    _add_box(root, cfg)
    pos = np.array(cfg.camera_pos)
    root.worldbody.add("camera", name=CAMERA, pos=pos, fovy=cfg.camera_fovy,
                       xyaxes=_look_at_xyaxes(pos, np.array(cfg.camera_target)))

    root.worldbody.attach(build_panda())
    for spec in objects:
        add_object(root, spec, cfg.heap)
    return root


def compile_scene(cfg: SceneConfig, rng: np.random.Generator) -> tuple[mujoco.MjModel, list[ObjectSpec]]:
    """Sample a heap from ``rng`` and compile the cell around it."""
    objects = sample_heap(rng, cfg.heap, np.array(cfg.box_center), np.array(cfg.box_inner), cfg.floor_z)
    root = build_scene(cfg, objects)
    return mujoco.MjModel.from_xml_string(root.to_xml_string(), assets=root.get_assets()), objects

"""``dm_env`` environment: the Panda moves its TCP by small displacements over the heap.

Action (5,): (dx, dy, dz, dyaw, gripper). dx, dy, dz are TCP displacements in the
world frame (m), clipped to ``max_translation`` per axis; dyaw is a rotation about
world z (rad), clipped to ``max_rotation``; gripper is an absolute command in
[-1, 1], -1 fully open, +1 fully closed (the fingers are force-limited). The TCP
always points down. Each step lasts ``control_period`` seconds of simulated time.

Observation: ``rgb`` (H, W, 3) uint8 and ``depth`` (H, W) float32 metres from the
front camera, ``ee_state`` (x, y, z, yaw, opening) in m / rad / m, ``joint_pos`` (9,)
rad and m. Simulator truth for evaluation is :meth:`PandaHeapEnv.object_states` and
:meth:`PandaHeapEnv.segmentation`, never part of the observation. There is no task
reward (it is always 0).
"""

from __future__ import annotations

import time
from collections import defaultdict
from dataclasses import dataclass, field

import dm_env
import mujoco
import numpy as np
from dm_env import specs

from sim.camera import CameraIntrinsics, depth_to_points
from sim.heap import ObjectSpec
from sim.ik import ArmIK, tcp_yaw
from sim.panda import ARM_JOINTS, FINGER_JOINTS, TCP_SITE, load_params
from sim.scene import CAMERA, SceneConfig, compile_scene

ACTION_NAMES = ("dx", "dy", "dz", "dyaw", "gripper")
PHYSICS_WARNINGS = (
    mujoco.mjtWarning.mjWARN_INERTIA, mujoco.mjtWarning.mjWARN_CONTACTFULL,
    mujoco.mjtWarning.mjWARN_CNSTRFULL, mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_BADQVEL, mujoco.mjtWarning.mjWARN_BADQACC,
)


class PhysicsError(RuntimeError):
    """The simulation became invalid (NaN state or a MuJoCo warning); reset the environment."""


@dataclass(frozen=True)
class EnvConfig:
    """Control and observation settings. Times in s, lengths in m, angles in rad."""

    scene: SceneConfig = field(default_factory=SceneConfig)
    image_size: tuple[int, int] = (48, 64)  # (height, width)
    control_period: float = 0.1
    max_translation: float = 0.03
    max_rotation: float = 0.2
    ik_iterations: int = 10
    settle_time: float = 0.6
    start_height: float = 0.22  # TCP above the box floor after reset
    workspace_margin: float = 0.03  # TCP distance kept from the box walls
    min_height: float = 0.008  # lowest TCP height above the box floor
    max_height: float = 0.32
    max_yaw: float = np.pi / 2  # a parallel gripper is symmetric under a half turn
    time_limit: int | None = None  # steps before a truncation; None for no limit

    @property
    def substeps(self) -> int:
        return int(round(self.control_period / self.scene.timestep))


@dataclass(frozen=True)
class ObjectState:
    """Where an object is: centre of mass (rigid) or mean vertex position (soft), world frame (m)."""

    name: str
    soft: bool
    shape: str
    position: np.ndarray
    quaternion: np.ndarray | None  # wxyz, rigid objects only
    vertices: np.ndarray | None  # (N, 3) flex vertex positions, soft objects only


class PandaHeapEnv(dm_env.Environment):
    """Panda over a box holding a random heap; one episode per compiled scene."""

    def __init__(self, config: EnvConfig | None = None, seed: int | None = None):
        self.config = cfg = config or EnvConfig()
        self._seeds = np.random.SeedSequence(seed)
        self._ik = ArmIK(cfg.control_period, cfg.ik_iterations)
        scene = cfg.scene
        centre, half = np.array(scene.box_center), np.array(scene.box_inner) / 2 - cfg.workspace_margin
        self.workspace_low = np.array([*(centre - half), scene.floor_z + cfg.min_height, -cfg.max_yaw])
        self.workspace_high = np.array([*(centre + half), scene.floor_z + cfg.max_height, cfg.max_yaw])
        self._start_pose = np.array([*centre, scene.floor_z + cfg.start_height, 0.0])
        self._start_q = self._solve_start_q()
        self._renderers: dict[tuple[int, int], mujoco.Renderer] = {}
        self.model: mujoco.MjModel | None = None
        self.data: mujoco.MjData | None = None
        self.objects: list[ObjectSpec] = []
        self._steps = 0
        self._needs_reset = True
        self.timings: defaultdict[str, float] = defaultdict(float)  # seconds spent per phase

    def _solve_start_q(self) -> np.ndarray:
        q = load_params().home_q.copy()
        for _ in range(50):
            q = self._ik.solve(q, self._start_pose[:3], self._start_pose[3])
        return q

    # dm_env interface -------------------------------------------------------------

    def reset(self, seed: int | None = None) -> dm_env.TimeStep:
        """New heap from ``seed`` (or the next seed of the environment's own sequence)."""
        if seed is None:
            seed = int(self._seeds.spawn(1)[0].generate_state(1)[0])
        self._close_renderers()
        self.model, self.objects = compile_scene(self.config.scene, np.random.default_rng(seed))
        self.data = mujoco.MjData(self.model)
        self._arm_qpos = np.array([self.model.joint(f"panda/{j}").qposadr[0] for j in ARM_JOINTS])
        self._finger_qpos = np.array([self.model.joint(f"panda/{j}").qposadr[0] for j in FINGER_JOINTS])
        self._arm_act = np.array([self.model.actuator(f"panda/{j}").id for j in ARM_JOINTS])
        self._finger_act = np.array([self.model.actuator(f"panda/{j}").id for j in FINGER_JOINTS])
        self._tcp = self.model.site(f"panda/{TCP_SITE}").id
        self._camera = self.model.camera(CAMERA).id
        self._segment_ids = self._object_lookup()

        travel = self.finger_travel
        self.data.qpos[self._arm_qpos] = self._start_q
        self.data.qpos[self._finger_qpos] = travel
        self.data.ctrl[self._arm_act] = self._start_q
        self.data.ctrl[self._finger_act] = travel
        self._q_command = self._start_q.copy()
        self._target = self._start_pose.copy()
        self._gripper = -1.0
        self._warning_counts = np.zeros(len(PHYSICS_WARNINGS), dtype=int)
        mujoco.mj_forward(self.model, self.data)
        mujoco.mj_step(self.model, self.data, nstep=int(round(self.config.settle_time / self.model.opt.timestep)))
        self._check_physics()
        self._steps = 0
        self._needs_reset = False
        return dm_env.restart(self._observe())

    def step(self, action) -> dm_env.TimeStep:
        action = self._validate(action)
        if self._needs_reset:
            return self.reset()
        cfg = self.config
        delta = np.clip(action[:4], [-cfg.max_translation] * 3 + [-cfg.max_rotation],
                        [cfg.max_translation] * 3 + [cfg.max_rotation])
        self._target = np.clip(self._target + delta, self.workspace_low, self.workspace_high)
        self._gripper = float(np.clip(action[4], -1.0, 1.0))
        start = time.perf_counter()
        q_goal = self._ik.solve(self._q_command, self._target[:3], self._target[3])
        ik_done = time.perf_counter()

        # Ramp the joint targets over the period so the arm moves smoothly.
        chunks = np.diff(np.linspace(0, cfg.substeps, 6).round().astype(int))
        self.data.ctrl[self._finger_act] = self.finger_travel * (1.0 - self._gripper) / 2
        for k, substeps in enumerate(chunks, start=1):
            self.data.ctrl[self._arm_act] = self._q_command + (q_goal - self._q_command) * k / len(chunks)
            mujoco.mj_step(self.model, self.data, nstep=int(substeps))
        self._q_command = q_goal
        self.timings["ik"] += ik_done - start
        self.timings["physics"] += time.perf_counter() - ik_done
        try:
            self._check_physics()
        except PhysicsError:
            self._needs_reset = True
            raise
        self._steps += 1
        observation = self._observe()
        if cfg.time_limit is not None and self._steps >= cfg.time_limit:
            self._needs_reset = True
            return dm_env.truncation(0.0, observation)
        return dm_env.transition(0.0, observation)

    def observation_spec(self) -> dict[str, specs.Array]:
        h, w = self.config.image_size
        return {
            "rgb": specs.BoundedArray((h, w, 3), np.uint8, 0, 255, name="rgb"),
            "depth": specs.Array((h, w), np.float32, name="depth"),
            "ee_state": specs.Array((5,), np.float64, name="ee_state"),
            "joint_pos": specs.Array((9,), np.float64, name="joint_pos"),
        }

    def action_spec(self) -> specs.BoundedArray:
        cfg = self.config
        bound = np.array([cfg.max_translation] * 3 + [cfg.max_rotation, 1.0])
        return specs.BoundedArray((5,), np.float64, -bound, bound, name="action")

    def close(self) -> None:
        self._close_renderers()

    # Observation and truth -------------------------------------------------------

    def ee_state(self) -> np.ndarray:
        """Measured (x, y, z, yaw, opening) of the TCP: world frame, m and rad."""
        tcp = self.data.site(self._tcp)
        opening = float(self.data.qpos[self._finger_qpos].sum())
        return np.array([*tcp.xpos, tcp_yaw(tcp.xmat), opening])

    @property
    def finger_travel(self) -> float:
        """Stroke of each finger (m); the gripper opens twice as wide."""
        return load_params().finger_travel

    @property
    def start_pose(self) -> np.ndarray:
        """Commanded TCP pose (x, y, z, yaw) at every episode's start, where actions retreat to."""
        return self._start_pose.copy()

    @property
    def target(self) -> np.ndarray:
        """Commanded TCP pose (x, y, z, yaw) after workspace clipping."""
        return self._target.copy()

    def render(self, height: int | None = None, width: int | None = None,
               depth: bool = False) -> np.ndarray:
        """Front-camera RGB (uint8) or metric depth (float32) at any size up to the scene's maximum."""
        start = time.perf_counter()
        renderer = self._renderer(height, width)
        renderer.update_scene(self.data, self._camera)
        if depth:
            renderer.enable_depth_rendering()
            image = renderer.render().astype(np.float32)
            renderer.disable_depth_rendering()
        else:
            image = renderer.render()
        self.timings["render"] += time.perf_counter() - start
        return image

    def segmentation(self, height: int | None = None, width: int | None = None) -> np.ndarray:
        """Front-camera object mask (H, W) uint8: k + 1 where ``objects[k]`` is seen, 0 elsewhere."""
        start = time.perf_counter()
        renderer = self._renderer(height, width)
        renderer.update_scene(self.data, self._camera)
        renderer.enable_segmentation_rendering()
        ids = renderer.render()
        renderer.disable_segmentation_rendering()
        self.timings["render"] += time.perf_counter() - start
        object_id, object_type = ids[..., 0], ids[..., 1]
        mask = np.zeros(object_id.shape, dtype=np.uint8)
        for kind, lookup in self._segment_ids.items():
            where = (object_type == kind) & (object_id >= 0)
            mask[where] = lookup[object_id[where]]
        return mask

    def camera_intrinsics(self, height: int | None = None, width: int | None = None) -> CameraIntrinsics:
        h, w = height or self.config.image_size[0], width or self.config.image_size[1]
        return CameraIntrinsics.from_fovy(self.config.scene.camera_fovy, h, w)

    def camera_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Camera position (3,) and camera-to-world rotation (3, 3), world frame."""
        return self.data.cam_xpos[self._camera].copy(), self.data.cam_xmat[self._camera].reshape(3, 3).copy()

    def point_cloud(self, depth: np.ndarray) -> np.ndarray:
        """World-frame points (N, 3) of a depth image rendered by :meth:`render`."""
        return depth_to_points(depth, self.camera_intrinsics(*depth.shape), *self.camera_pose())

    def object_states(self) -> list[ObjectState]:
        """Simulator truth: where each object of the heap is now."""
        states = []
        for spec in self.objects:
            if spec.soft:
                flex = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_FLEX, spec.name)
                start, count = self.model.flex_vertadr[flex], self.model.flex_vertnum[flex]
                vertices = self.data.flexvert_xpos[start:start + count].copy()
                position, quaternion = vertices.mean(axis=0), None
            else:
                body = self.data.body(spec.name)
                position, quaternion, vertices = body.xpos.copy(), body.xquat.copy(), None
            states.append(ObjectState(spec.name, spec.soft, spec.shape, position, quaternion, vertices))
        return states

    # Internals ---------------------------------------------------------------------

    def _renderer(self, height: int | None, width: int | None) -> mujoco.Renderer:
        size = (height or self.config.image_size[0], width or self.config.image_size[1])
        renderer = self._renderers.get(size)
        if renderer is None:
            try:
                renderer = self._renderers[size] = mujoco.Renderer(self.model, *size)
            except mujoco.FatalError as error:
                raise RuntimeError(f"off-screen rendering failed ({error}); set MUJOCO_GL=egl before "
                                   "MuJoCo is first imported") from error
        return renderer

    def _object_lookup(self) -> dict[int, np.ndarray]:
        """Segmentation (object type -> id -> object index + 1): soft objects render as flexes,
        rigid ones as their body's geoms."""
        geoms = np.zeros(self.model.ngeom, dtype=np.uint8)
        flexes = np.zeros(max(self.model.nflex, 1), dtype=np.uint8)
        for k, spec in enumerate(self.objects):
            if spec.soft:
                flexes[mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_FLEX, spec.name)] = k + 1
            else:
                geoms[self.model.geom_bodyid == self.model.body(spec.name).id] = k + 1
        return {int(mujoco.mjtObj.mjOBJ_GEOM): geoms, int(mujoco.mjtObj.mjOBJ_FLEX): flexes}

    def _observe(self) -> dict[str, np.ndarray]:
        return {
            "rgb": self.render(),
            "depth": self.render(depth=True),
            "ee_state": self.ee_state(),
            "joint_pos": self.data.qpos[np.concatenate([self._arm_qpos, self._finger_qpos])].copy(),
        }

    @staticmethod
    def _validate(action) -> np.ndarray:
        try:
            array = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError) as error:
            raise ValueError(f"action must be 5 numbers {ACTION_NAMES}, got {action!r}") from error
        if array.shape != (5,):
            raise ValueError(f"action must have shape (5,) = {ACTION_NAMES}, got {array.shape}")
        if not np.all(np.isfinite(array)):
            raise ValueError(f"action must be finite, got {array.tolist()}")
        return array

    def _check_physics(self) -> None:
        counts = np.array([self.data.warning[w].number for w in PHYSICS_WARNINGS])
        new = [PHYSICS_WARNINGS[i].name for i in np.nonzero(counts > self._warning_counts)[0]]
        self._warning_counts = counts
        if new or not np.all(np.isfinite(self.data.qpos)):
            raise PhysicsError(f"physics became invalid at t={self.data.time:.3f} s: "
                               f"{', '.join(new) or 'non-finite state'}")

    def _close_renderers(self) -> None:
        for renderer in self._renderers.values():
            renderer.close()
        self._renderers.clear()

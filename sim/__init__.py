"""The simulated robot: a Franka Panda over a box of soft and rigid objects.

``MUJOCO_GL`` defaults to ``egl`` (headless) and must be set before MuJoCo's
rendering or dm_control is imported, which is why it is set here.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from sim.camera import CameraIntrinsics, depth_to_points  # noqa: E402
from sim.env import EnvConfig, ObjectState, PandaHeapEnv, PhysicsError  # noqa: E402
from sim.scene import SceneConfig  # noqa: E402

__all__ = ["CameraIntrinsics", "EnvConfig", "ObjectState", "PandaHeapEnv", "PhysicsError", "SceneConfig", "depth_to_points"]

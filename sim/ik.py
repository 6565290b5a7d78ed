"""Differential inverse kinematics for the TCP, solved with mink on an arm-only model.

The full scene has hundreds of soft-body DOFs; IK only needs the arm's, so it runs
on a separately compiled Panda (27x cheaper per solve) and the resulting joint
targets are copied into the scene's actuators. Poses are in the arm's base frame,
which coincides with the world frame of the scene.
"""

from __future__ import annotations

import mink
import mujoco
import numpy as np

from sim.panda import ARM_JOINTS, TCP_SITE, build_panda, load_params

# TCP orientation at yaw 0: its z axis points down, fingers close along world x.
TCP_DOWN = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def tcp_rotation(yaw: float) -> np.ndarray:
    """World rotation of a downward-pointing TCP turned by ``yaw`` (rad) about world z."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ TCP_DOWN


def tcp_yaw(rotation: np.ndarray) -> float:
    """Inverse of :func:`tcp_rotation` for a TCP that points (roughly) down."""
    relative = np.asarray(rotation).reshape(3, 3) @ TCP_DOWN.T
    return float(np.arctan2(relative[1, 0], relative[0, 0]))


class ArmIK:
    """Joint targets that bring the TCP to a pose, within joint position and velocity limits.

    Each call runs ``iterations`` QP steps of ``period / iterations`` seconds, so the
    joint velocity limits bound how far the arm is asked to move in one period.
    """

    def __init__(self, period: float, iterations: int = 10, solver: str = "daqp"):
        params = load_params()
        root = build_panda(params)
        self.model = mujoco.MjModel.from_xml_string(root.to_xml_string())
        self.configuration = mink.Configuration(self.model)
        self.dt = period / iterations
        self.iterations = iterations
        self.solver = solver
        self.tcp_task = mink.FrameTask(TCP_SITE, "site", position_cost=1.0, orientation_cost=0.5,
                                       lm_damping=1e-3)
        self.posture_task = mink.PostureTask(self.model, cost=1e-3)
        self.posture_task.set_target(np.concatenate([params.home_q, [0.0, 0.0]]))
        velocity = dict(zip(ARM_JOINTS, params.joint_max_velocity))
        self.limits = [mink.ConfigurationLimit(self.model), mink.VelocityLimit(self.model, velocity)]

    def solve(self, q_arm: np.ndarray, position: np.ndarray, yaw: float) -> np.ndarray:
        """Arm joint targets (7,) reached from ``q_arm`` towards the TCP pose (m, rad)."""
        q = np.concatenate([q_arm, [0.0, 0.0]])
        self.configuration.update(q)
        target = mink.SE3.from_rotation_and_translation(mink.SO3.from_matrix(tcp_rotation(yaw)),
                                                        np.asarray(position, dtype=float))
        self.tcp_task.set_target(target)
        tasks = [self.tcp_task, self.posture_task]
        for _ in range(self.iterations):
            velocity = mink.solve_ik(self.configuration, tasks, self.dt, self.solver, damping=1e-4,
                                     limits=self.limits)
            self.configuration.integrate_inplace(velocity, self.dt)
        return self.configuration.q[:7].copy()

    def tcp_pose(self, q_arm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Forward kinematics: TCP position (3,) and rotation (3, 3) for arm joints ``q_arm``."""
        self.configuration.update(np.concatenate([q_arm, [0.0, 0.0]]))
        site = self.configuration.data.site(TCP_SITE)
        return site.xpos.copy(), site.xmat.reshape(3, 3).copy()

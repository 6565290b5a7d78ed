"""Franka Panda arm and parallel gripper composed with ``dm_control.mjcf``.

Kinematics are Franka's published modified-DH parameters (``assets/panda.json``).
Geometry is primitive (capsules and boxes). Lengths in metres, angles in radians,
masses in kilograms. The tool centre point (TCP) is the site ``tcp``, between the
finger pads; its z axis points out of the hand.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cache

import numpy as np
from dm_control import mjcf

import assets

ARM_JOINTS = tuple(f"joint{i}" for i in range(1, 8))
FINGER_JOINTS = ("finger_left", "finger_right")
TCP_SITE = "tcp"

# contype/conaffinity bits: robot parts that touch the world collide with
# everything in the world but not with each other.
WORLD_COLLISION = {"contype": 1, "conaffinity": 1}
ROBOT_COLLISION = {"contype": 2, "conaffinity": 1}
NO_COLLISION = {"contype": 0, "conaffinity": 0}

ROBOT_WHITE = (0.92, 0.92, 0.92, 1.0)
ROBOT_DARK = (0.15, 0.15, 0.17, 1.0)


@dataclass(frozen=True)
class PandaParams:
    """Franka's published parameters, as in ``assets/panda.json``."""

    dh_modified: tuple[tuple[float, float, float], ...]  # (a, d, alpha) per joint
    flange_d: float
    joint_lower: np.ndarray
    joint_upper: np.ndarray
    joint_max_velocity: np.ndarray
    joint_max_torque: np.ndarray
    link_mass: tuple[float, ...]
    link_radius: tuple[float, ...]
    kp: tuple[float, ...]
    armature: float
    damping: float
    home_q: np.ndarray
    hand: dict

    @property
    def tcp_offset(self) -> float:
        """Distance from the flange to the TCP along the flange z axis (m)."""
        return self.hand["tcp_offset"]

    @property
    def finger_travel(self) -> float:
        """Stroke of each finger (m); the opening is twice the finger position."""
        return self.hand["finger_travel"]


@cache
def load_params() -> PandaParams:
    raw = json.loads(assets.path("panda.json").read_text())
    return PandaParams(
        dh_modified=tuple((row["a"], row["d"], row["alpha"]) for row in raw["dh_modified"]),
        flange_d=raw["flange_d"],
        joint_lower=np.array(raw["joint_lower"]),
        joint_upper=np.array(raw["joint_upper"]),
        joint_max_velocity=np.array(raw["joint_max_velocity"]),
        joint_max_torque=np.array(raw["joint_max_torque"]),
        link_mass=tuple(raw["link_mass"]),
        link_radius=tuple(raw["link_radius"]),
        kp=tuple(raw["kp"]),
        armature=raw["armature"],
        damping=raw["damping"],
        home_q=np.array(raw["home_q"]),
        hand=raw["hand"],
    )


def dh_offset(a: float, d: float, alpha: float) -> tuple[np.ndarray, np.ndarray]:
    """Pose of joint frame i in frame i-1 for modified DH at zero joint angle.

    Craig's convention T = Rx(alpha) Tx(a) Rz(theta) Tz(d); returns (pos, quat wxyz).
    """
    pos = np.array([a, -np.sin(alpha) * d, np.cos(alpha) * d])
    quat = np.array([np.cos(alpha / 2), np.sin(alpha / 2), 0.0, 0.0])
    return pos, quat


def _rod_inertia(mass: float, radius: float, length: float) -> list[float]:
    """Diagonal inertia of a solid cylinder along z (kg m^2)."""
    perpendicular = mass * (3 * radius**2 + length**2) / 12
    return [perpendicular, perpendicular, mass * radius**2 / 2]


def _add_link_geoms(body, radius: float, child_pos: np.ndarray, rgba) -> None:
    """A capsule around the joint axis and one reaching the next joint."""
    body.add("geom", type="capsule", fromto=[0, 0, -0.055, 0, 0, 0.055], size=[radius],
             rgba=rgba, **NO_COLLISION)
    if np.linalg.norm(child_pos) > 1e-6:
        body.add("geom", type="capsule", fromto=[0, 0, 0, *child_pos], size=[radius * 0.9],
                 rgba=rgba, **NO_COLLISION)


def build_panda(params: PandaParams | None = None) -> mjcf.RootElement:
    """The arm (7 position-controlled hinges) with a force-limited parallel gripper.

    The base frame is at the arm's foot, z up. Joints and actuators carry the names
    in ``ARM_JOINTS`` and ``FINGER_JOINTS``; bodies are gravity-compensated like the
    real arm's controller.
    """
    p = params or load_params()
    root = mjcf.RootElement(model="panda")
    root.compiler.angle = "radian"

    offsets = [dh_offset(*row) for row in p.dh_modified]
    child_pos = [pos for pos, _ in offsets[1:]] + [np.array([0.0, 0.0, p.flange_d])]

    base = root.worldbody.add("body", name="link0")
    base.add("geom", type="cylinder", fromto=[0, 0, 0, 0, 0, 0.14], size=[0.07], rgba=ROBOT_WHITE,
             **NO_COLLISION)
    parent = base
    for i, ((pos, quat), next_pos) in enumerate(zip(offsets, child_pos)):
        link = parent.add("body", name=f"link{i + 1}", pos=pos, quat=quat, gravcomp=1)
        length = float(np.linalg.norm(next_pos))
        link.add("inertial", pos=next_pos / 2, mass=p.link_mass[i],
                 diaginertia=_rod_inertia(p.link_mass[i], p.link_radius[i], max(length, 0.1)))
        link.add("joint", name=ARM_JOINTS[i], type="hinge", axis=[0, 0, 1],
                 range=[p.joint_lower[i], p.joint_upper[i]], armature=p.armature, damping=p.damping)
        _add_link_geoms(link, p.link_radius[i], next_pos, ROBOT_DARK if i == 6 else ROBOT_WHITE)
        root.actuator.add("position", name=ARM_JOINTS[i], joint=ARM_JOINTS[i], kp=p.kp[i],
                          kv=p.kp[i] / 10, ctrlrange=[p.joint_lower[i], p.joint_upper[i]],
                          forcerange=[-p.joint_max_torque[i], p.joint_max_torque[i]])
        parent = link

    _add_hand(root, parent, p)
    return root


def _add_hand(root: mjcf.RootElement, link7, p: PandaParams) -> None:
    hand_cfg = p.hand
    yaw = np.deg2rad(hand_cfg["yaw_deg"])
    hand = link7.add("body", name="hand", pos=[0, 0, p.flange_d],
                     quat=[np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)], gravcomp=1)
    hand.add("inertial", pos=[0, 0, 0.03], mass=hand_cfg["mass"], diaginertia=[2e-3, 5e-4, 2e-3])
    hand.add("geom", type="box", pos=[0, 0, 0.03], size=[0.02, 0.095, 0.025], rgba=ROBOT_WHITE,
             **ROBOT_COLLISION)
    hand.add("site", name=TCP_SITE, pos=[0, 0, p.tcp_offset], size=[0.005], rgba=[1, 0, 0, 0],
             group=5)

    friction = hand_cfg["pad_friction"]
    for name, side in zip(FINGER_JOINTS, (1.0, -1.0)):
        finger = hand.add("body", name=name, pos=[0, 0, hand_cfg["finger_offset"]], gravcomp=1)
        finger.add("inertial", pos=[0, 0, 0.025], mass=hand_cfg["finger_mass"],
                   diaginertia=[2e-6, 2e-6, 1e-6])
        finger.add("joint", name=name, type="slide", axis=[0, side, 0],
                   range=[0, p.finger_travel], armature=0.05, damping=hand_cfg["finger_damping"])
        # The pad's inner face sits on the hand's mid-plane when the finger is at 0.
        finger.add("geom", type="box", pos=[0, side * 0.009, 0.02], size=[0.01, 0.009, 0.02],
                   rgba=ROBOT_WHITE, **ROBOT_COLLISION)
        finger.add("geom", name=f"{name}_pad", type="box", pos=[0, side * 0.006, 0.046],
                   size=[0.01, 0.006, 0.009], rgba=ROBOT_DARK, friction=[friction, 0.02, 0.002],
                   condim=4, **ROBOT_COLLISION)
        root.actuator.add("position", name=name, joint=name, kp=hand_cfg["finger_kp"],
                          ctrlrange=[0, p.finger_travel],
                          forcerange=[-hand_cfg["finger_force"], hand_cfg["finger_force"]])
    # Like the real hand, the fingers are mechanically coupled and close symmetrically,
    # so the first finger to touch an object does not push it across the gripper.
    root.equality.add("joint", joint1=FINGER_JOINTS[0], joint2=FINGER_JOINTS[1], polycoef=[0, 1, 0, 0, 0])

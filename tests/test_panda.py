import mujoco
import numpy as np

from sim.panda import ARM_JOINTS, TCP_SITE, build_panda, load_params


def modified_dh_fk(q: np.ndarray) -> np.ndarray:
    """Independent forward kinematics from Franka's table: 4x4 products, Craig's convention."""
    p = load_params()

    def transform(a, d, alpha, theta):
        ca, sa, ct, st = np.cos(alpha), np.sin(alpha), np.cos(theta), np.sin(theta)
        return np.array([[ct, -st, 0, a], [st * ca, ct * ca, -sa, -d * sa],
                         [st * sa, ct * sa, ca, d * ca], [0, 0, 0, 1]])

    pose = np.eye(4)
    for (a, d, alpha), theta in zip(p.dh_modified, q):
        pose = pose @ transform(a, d, alpha, theta)
    return pose @ transform(0, p.flange_d + p.tcp_offset, 0, 0)


def compiled_arm():
    model = mujoco.MjModel.from_xml_string(build_panda().to_xml_string())
    return model, mujoco.MjData(model)


def test_tcp_matches_franka_dh_table():
    model, data = compiled_arm()
    p = load_params()
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = rng.uniform(p.joint_lower, p.joint_upper)
        data.qpos[:7] = q
        mujoco.mj_kinematics(model, data)
        np.testing.assert_allclose(data.site(TCP_SITE).xpos, modified_dh_fk(q)[:3, 3], atol=1e-9)


def test_limits_masses_and_gains_come_from_the_parameters():
    model, _ = compiled_arm()
    p = load_params()
    for i, name in enumerate(ARM_JOINTS):
        np.testing.assert_allclose(model.joint(name).range, [p.joint_lower[i], p.joint_upper[i]])
        assert model.body(f"link{i + 1}").mass[0] == p.link_mass[i]
        assert model.actuator(name).gainprm[0] == p.kp[i]
    assert model.jnt_range[model.joint("finger_left").id][1] == p.finger_travel

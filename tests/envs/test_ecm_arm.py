"""The ECM arm: MDH kinematics against the PyBullet body, base pose, action modes and joint limits."""

import numpy as np
import pybullet as pb
import pytest

from surgical_envs.ecm import kinematics as kin
from surgical_envs.ecm.arm import ECM, EEF_LINK, TIP_DISTANCE, TIP_LINK
from surgical_envs.sim import Simulation


@pytest.fixture
def ecm():
    sim = Simulation()
    yield ECM(sim)
    sim.close()


def _random_joints(rng: np.random.Generator) -> np.ndarray:
    return rng.uniform([-1.2, -0.7, 0.0, -1.5], [1.2, 1.0, 0.25, 1.5])


def test_rcm_and_home_pose(ecm):
    np.testing.assert_allclose(ecm.rcm[:3, 3], [0.5313, 0.0, 0.7841], atol=1e-4)
    np.testing.assert_allclose(ecm.rcm[:3, :3].T, [[0, -1, 0], [0.866, 0, -0.5], [0.5, 0, 0.866]], atol=1e-3)
    home = ecm.end_frame(np.array([0.0, 0.0, 0.04, 0.0]))
    np.testing.assert_allclose(home[:3, 2], [-0.5, 0.0, -0.866], atol=1e-3)
    np.testing.assert_allclose(home[:3, 3], [0.511, 0.0, 0.749], atol=1e-3)


def test_forward_kinematics_matches_body(ecm):
    rng = np.random.default_rng(0)
    for _ in range(5):
        joints = _random_joints(rng)
        ecm.reset(joints)
        frame = ecm.end_frame(joints)
        position, orientation = ecm.sim.link_pose(ecm.body, EEF_LINK)
        np.testing.assert_allclose(position, frame[:3, 3], atol=1e-7)
        np.testing.assert_allclose(np.reshape(pb.getMatrixFromQuaternion(orientation), (3, 3)), frame[:3, :3], atol=1e-6)
        tip, _ = ecm.sim.link_pose(ecm.body, TIP_LINK)
        np.testing.assert_allclose(tip, frame[:3, 3] + TIP_DISTANCE * frame[:3, 2], atol=1e-7)
        np.testing.assert_allclose(ecm.joints(), joints, atol=1e-12)


def test_jacobian_matches_finite_differences():
    rng = np.random.default_rng(1)
    joints = _random_joints(rng)
    jac = kin.jacobian(kin.forward_frames(joints))
    eps = 1e-6
    for i in range(4):
        step = np.zeros(4)
        step[i] = eps
        plus, minus = kin.forward_frames(joints + step)[-1], kin.forward_frames(joints - step)[-1]
        np.testing.assert_allclose((plus[:3, 3] - minus[:3, 3]) / (2 * eps), jac[:3, i], atol=1e-7)
        spin = (plus[:3, :3] - minus[:3, :3]) / (2 * eps) @ kin.forward_frames(joints)[-1][:3, :3].T
        np.testing.assert_allclose([spin[2, 1], spin[0, 2], spin[1, 0]], jac[3:, i], atol=1e-6)


def test_inverse_position_is_exact():
    rng = np.random.default_rng(2)
    for _ in range(20):
        joints = _random_joints(rng)
        joints[3] = 0.0
        eye = kin.forward_frames(joints)[-1][:3, 3]
        np.testing.assert_allclose(kin.inverse_position(eye), joints[:3], atol=1e-10)


def test_euler_convention_is_pybullets():
    rng = np.random.default_rng(3)
    for _ in range(10):
        rotation = kin.forward_frames(_random_joints(rng))[-1][:3, :3]
        quaternion = pb.getQuaternionFromEuler(kin.euler_from_matrix(rotation).tolist())
        np.testing.assert_allclose(np.reshape(pb.getMatrixFromQuaternion(quaternion), (3, 3)), rotation, atol=1e-9)


def _step(ecm: ECM) -> None:
    ecm.sim.step(24)


def test_cvc_joint_mapping_from_home(ecm):
    """SurRoL measured +0.023 rad on yaw / pitch per unit x / y action and -0.5 mm insertion per unit z."""
    home = np.array([0.0, 0.0, 0.04, 0.0])
    for axis, joint, expected in ((0, 0, 0.023), (1, 1, 0.023), (2, 2, -0.00046)):
        ecm.reset(home)
        action = np.zeros(3)
        action[axis] = 1.0
        assert ecm.cvc(action)
        _step(ecm)
        delta = ecm.joints() - home
        assert delta[joint] == pytest.approx(expected, rel=0.05)
        others = np.delete(delta, joint)
        assert np.abs(others).max() < 1e-3 * abs(expected) / 0.023


def test_dmove_moves_eye_along_rcm_axis(ecm):
    joints = np.append(kin.inverse_position(ecm.to_rcm(np.array([0.5, 0.0, 0.7]))), 0.0)
    ecm.reset(joints)
    before = ecm.to_rcm(ecm.eye_position(ecm.joints()))
    assert ecm.dmove(np.array([0.0, 0.0, 1.0]))
    _step(ecm)
    moved = ecm.to_rcm(ecm.eye_position(ecm.joints())) - before
    # the motors reach ~92 % of a target within one 0.1 s step (SurRoL: 8.7-9.1 mm per unit)
    assert moved[2] == pytest.approx(0.0092, abs=0.0005)
    assert np.abs(moved[:2]).max() < 1e-4


def test_droll_turns_roll_joint(ecm):
    ecm.reset(np.array([0.1, 0.1, 0.1, 0.0]))
    assert ecm.droll(np.array([-1.0]))
    assert ecm.targets[3] == pytest.approx(-np.deg2rad(3.0))
    _step(ecm)
    assert ecm.joints()[3] == pytest.approx(-np.deg2rad(3.0) * 0.92, rel=0.02)


def test_commands_outside_soft_limits_are_dropped(ecm):
    start = np.array([0.0, np.deg2rad(-44.5), 0.1, 0.0])
    ecm.reset(start)
    assert not ecm.move_joints(np.array([0.0, np.deg2rad(-46.0), 0.1, 0.0]))
    assert not ecm.move_joints(np.array([np.nan, 0.0, 0.1, 0.0]))
    np.testing.assert_allclose(ecm.targets, start)
    assert ecm.move_joints(np.array([0.0, 0.0, -0.005, 0.0]))
    # accepted, but held inside the mechanical range (insertion >= 0), as the URDF limits do in SurRoL
    assert ecm.targets[2] == 0.0


def test_roll_error_is_zero_at_reference_and_follows_roll(ecm):
    assert ecm.roll_error(np.zeros(4)) == pytest.approx(0.0, abs=1e-12)
    assert abs(ecm.roll_error(np.array([0.0, 0.0, 0.1, 0.2]))) == pytest.approx(0.2, abs=0.05)
    assert np.sign(ecm.roll_error(np.array([0.0, 0.0, 0.1, 0.2]))) == -np.sign(ecm.roll_error(np.array([0.0, 0.0, 0.1, -0.2])))

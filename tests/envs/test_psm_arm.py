"""PSM kinematics, the arm built in PyBullet, and its action semantics."""

import math

import gymnasium as gym
import numpy as np
import pybullet as pb
import pytest

import surgical_envs  # noqa: F401  (registers the ids)
from surgical_envs.psm import kinematics
from surgical_envs.psm.arm import JAW_OPEN, Psm
from surgical_envs.psm.robot import PSM1, tool_down
from surgical_envs.sim import Simulation

# SurRoL's measured initial joints for PSM1 with the EEF at (2.5, 0.25, 3.776), tool down, yaw 90 deg
SURROL_Q_TOP = np.array([0.2505, -0.0078, 0.1068, -0.3389, -0.0776, -0.2386])


@pytest.fixture
def arm():
    sim = Simulation()
    yield Psm(sim, 5.0, PSM1.position, PSM1.yaw)
    sim.close()


def test_ik_inverts_fk():
    rng = np.random.default_rng(0)
    for _ in range(500):
        q = rng.uniform(kinematics.JOINT_LOWER, kinematics.JOINT_UPPER)
        q[2] = rng.uniform(0.02, 0.24)
        q[3] = rng.uniform(-3.0, 3.0)
        pos, rot = kinematics.forward(q)
        np.testing.assert_allclose(kinematics.inverse(pos, rot), q, atol=1e-10)


def test_rcm_and_initial_joints_match_surrol(arm):
    np.testing.assert_allclose(arm.rcm, [2.5353, 0.3682, 4.262], atol=1e-4)
    q = arm.ik(np.array([2.5, 0.25, 3.776]), tool_down(math.pi / 2))
    np.testing.assert_allclose(q, SURROL_Q_TOP, atol=2e-4)


def test_pybullet_link_frame_is_the_kinematic_eef(arm):
    rng = np.random.default_rng(1)
    for _ in range(5):
        q = SURROL_Q_TOP + rng.uniform(-0.2, 0.2, 6) * np.array([1, 1, 0.2, 1, 1, 1])
        arm.reset_joints(q, JAW_OPEN)
        arm.read()
        pos, rot = arm.fk(q)
        np.testing.assert_allclose(arm.eef_pos, pos, atol=1e-6)
        np.testing.assert_allclose(arm.eef_rot, rot, atol=1e-6)
        np.testing.assert_allclose(arm.tip_position(), pos + rot[:, 1] * 0.0102 * 5, atol=1e-6)
        assert arm.jaw == pytest.approx(JAW_OPEN, abs=1e-6)


def test_move_outside_joint_limits_is_dropped(arm):
    q = arm.ik(np.array([2.5, 0.25, 3.776]), tool_down(math.pi / 2))
    arm.reset_joints(q, JAW_OPEN)
    # wrist pitch would need to exceed 80 deg to hold this orientation
    tilted = tool_down(math.pi / 2) @ np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]])
    assert arm.ik(np.array([2.5, 0.25, 3.776]), tilted) is None
    assert not arm.move(np.array([2.5, 0.25, 3.776]), tilted)
    arm.sim.step(48)
    arm.read()
    np.testing.assert_allclose(arm.eef_pos, [2.5, 0.25, 3.776], atol=1e-4)


def test_action_step_size_and_motion_box():
    env = gym.make("NeedlePick-v0").unwrapped
    obs, _ = env.reset(seed=0)
    start = obs["observation"][:3].copy()
    obs, *_ = env.step(np.array([0.0, 0.0, 1.0, 0.0, 1.0]))
    # 0.01 S per unit (1 cm real), reached to within the motor's residual after 48 substeps
    assert obs["observation"][2] - start[2] == pytest.approx(0.05, abs=1e-3)
    for _ in range(40):
        obs, *_ = env.step(np.array([1.0, -1.0, 1.0, 0.0, 1.0]))
    low, high = env.robot.motion_boxes[0]
    np.testing.assert_allclose(high, [3.02, 0.27, 3.856], atol=1e-9)
    np.testing.assert_allclose(low, [2.48, -0.27, 3.426], atol=1e-9)
    assert np.all(obs["observation"][:3] <= high + 1e-3) and obs["observation"][1] >= low[1] - 1e-3
    env.close()


def test_yaw_mode_and_jaw_sign_rule():
    env = gym.make("NeedlePick-v0").unwrapped
    obs, _ = env.reset(seed=0)
    yaw0 = obs["observation"][5]
    obs, *_ = env.step(np.array([0.0, 0.0, 0.0, 0.5, -1.0]))
    # roll and pitch forced to the tool-down values, yaw turned 15 deg, jaw closed
    assert obs["observation"][3] == pytest.approx(-math.pi / 2, abs=1e-3)
    assert obs["observation"][4] == pytest.approx(0.0, abs=1e-3)
    assert obs["observation"][5] - yaw0 == pytest.approx(math.radians(15), abs=2e-3)
    assert obs["observation"][6] == pytest.approx(0.0, abs=0.02)
    obs, *_ = env.step(np.array([0.0, 0.0, 0.0, 0.0, 0.0]))  # a[4] = 0 opens
    assert obs["observation"][6] == pytest.approx(JAW_OPEN, abs=0.02)
    env.close()


def test_needle_reach_locks_rotation_and_gripper():
    env = gym.make("NeedleReach-v0").unwrapped
    obs, _ = env.reset(seed=0)
    yaw0 = obs["observation"][5]
    for _ in range(3):
        obs, *_ = env.step(np.array([0.0, 0.0, 0.0, 1.0, 1.0]))
    assert obs["observation"][5] == pytest.approx(yaw0, abs=1e-3)
    assert obs["observation"][6] == pytest.approx(0.0, abs=0.02)
    # achieved goal is the jaw tip, 10.2 mm (real) below the EEF with the tool down
    np.testing.assert_allclose(obs["achieved_goal"], obs["observation"][:3] - [0, 0, 0.051], atol=1e-4)
    env.close()


def test_tool_passes_through_fixtures_but_not_objects():
    env = gym.make("GauzeRetrieve-v0").unwrapped
    obs, _ = env.reset(seed=0)
    kw = {"physicsClientId": env.sim.client}
    away = np.array([0.0, -1.0, 0.0, 0.0, 1.0])
    for _ in range(8):
        obs, *_ = env.step(away)
    for _ in range(6):
        obs, *_ = env.step(np.array([0.0, 0.0, -1.0, 0.0, 1.0]))
    # as in SurRoL the EEF reaches the floor of the motion box (the tip below the tray floor) ...
    assert obs["observation"][2] == pytest.approx(env.robot.motion_boxes[0][0][2], abs=2e-3)
    arm = env.robot.arms[0].body
    # ... but here without contacts against the fixtures
    for fixture in env.fixtures:
        assert not pb.getContactPoints(arm, fixture, **kw)
    # fingers still collide with objects: the gauze is pushed when the closed jaw comes down on it
    obs, _ = env.reset(seed=0)
    gauze = obs["observation"][7:10].copy()
    target = gauze + np.array([0.0, 0.0, 0.0102 * 5 + 0.005])
    for _ in range(30):
        d = np.clip((target - obs["observation"][:3]) / 0.05, -1, 1)
        obs, *_ = env.step(np.array([*d, 0.0, -1.0]))
    assert np.linalg.norm(obs["observation"][7:10] - gauze) > 0.005
    env.close()

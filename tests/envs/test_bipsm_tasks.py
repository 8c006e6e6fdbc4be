"""The two bimanual PSM tasks, NeedleRegrasp and BiPegTransfer: spaces, rewards, reset grasp, hand-over, experts,
determinism, robustness."""

import math
import statistics
import time

import gymnasium as gym
import numpy as np
import pybullet as pb
import pytest
from psm_checks import (
    check_adversarial_actions,
    check_bad_actions,
    check_determinism,
    check_env_passes,
    check_expert_fidelity,
    check_reward,
    run_expert,
)

from surgical_envs.psm.arm import JAW_OPEN

TASKS = ["NeedleRegrasp-v0", "BiPegTransfer-v0"]
#: SurRoL's median first-success step of its scripted experts
SURROL_FIRST_SUCCESS = {"NeedleRegrasp-v0": 38, "BiPegTransfer-v0": 43}
#: SurRoL's expert success at the last step (measured there: 98 % and 93 %)
MIN_SUCCESS = {"NeedleRegrasp-v0": 0.95, "BiPegTransfer-v0": 0.93}
#: PSM1 holds and closes, PSM2 open, no motion
PSM1_CLOSED = np.array([0, 0, 0, 0, -1, 0, 0, 0, 0, 1], dtype=float)


@pytest.fixture
def regrasp():
    env = gym.make("NeedleRegrasp-v0")
    yield env
    env.close()


@pytest.mark.parametrize("task", TASKS)
def test_spaces_and_observation_layout(task):
    env = gym.make(task)
    u = env.unwrapped
    obs, info = env.reset(seed=0)
    assert env.action_space.shape == (10,)
    assert env.observation_space["observation"].shape == (35,)
    assert env.observation_space["achieved_goal"].shape == env.observation_space["desired_goal"].shape == (3,)
    assert env.observation_space.contains(obs)
    assert set(info) == {"is_success"}
    assert env.spec.max_episode_steps == 50
    o = obs["observation"]
    com = u.task.obj.com_pose()[0]
    np.testing.assert_allclose(o[14:17], com, atol=1e-5)
    np.testing.assert_allclose(o[17:20], o[14:17] - o[0:3], atol=1e-5)
    np.testing.assert_allclose(o[20:23], o[14:17] - o[7:10], atol=1e-5)
    first, second = u.task.obs_frames
    np.testing.assert_allclose(o[23:26], u.task.obj.frame_pose(first)[0], atol=1e-5)
    np.testing.assert_allclose(o[29:32], u.task.obj.frame_pose(second)[0], atol=1e-5)
    if task == "NeedleRegrasp-v0":
        assert u.task.obs_frames == (4, 5)
        np.testing.assert_allclose(obs["achieved_goal"], o[23:26], atol=1e-6)
    else:
        assert u.task.obs_frames == (1, 2)
        np.testing.assert_allclose(obs["achieved_goal"], o[14:17], atol=1e-6)
        # both arms start at the outer top corner of their workspaces, tool down
        np.testing.assert_allclose(o[0:3], [2.5, 0.25, 3.776], atol=1e-4)
        np.testing.assert_allclose(o[7:10], [2.5, -0.25, 3.776], atol=1e-4)
        np.testing.assert_allclose(o[[3, 4, 10, 11]], [-math.pi / 2, 0, -math.pi / 2, 0], atol=1e-3)
        # six blocks resting on the -y pegs, the goal on a +y peg
        assert all(b.com_pose()[0][1] < 0 for b in u.task.blocks) and len(u.task.blocks) == 6
        assert obs["desired_goal"][1] > 0 and obs["desired_goal"][2] == pytest.approx(3.5405, abs=1e-6)
    env.close()


@pytest.mark.parametrize("task", TASKS)
def test_check_env(task):
    check_env_passes(task)


@pytest.mark.parametrize("task", TASKS)
def test_reward_matches_success_and_is_vectorised(task):
    offsets = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, -0.019], [0.0, 0.0, 0.021], [0.024, 0.0, 0.0], [0.0, 0.026, 0.0]])
    # NeedleRegrasp: within 5 mm real (0.025 scaled); BiPegTransfer: 5 mm in xy and 4 mm (0.02 scaled) in z
    check_reward(task, offsets, [0, 0, 0, 0, -1] if task == "NeedleRegrasp-v0" else [0, 0, -1, 0, -1])


def test_needle_regrasp_reset_grasp(regrasp):
    u = regrasp.unwrapped
    times = []
    for seed in range(4):
        start = time.perf_counter()
        obs, _ = regrasp.reset(seed=seed)
        times.append(time.perf_counter() - start)
        o = obs["observation"]
        # PSM1 holds the needle with a weld, both fingers on the wire, the jaw closed on it
        assert u.robot.grasp.holder == 0 and u.robot.grasp.weld is not None
        assert u.robot.grasp.touching(0) == (True, True)
        assert 0.1 < o[6] < 0.2
        # PSM2 waits at its workspace centre with Euler (0, -90, -90) deg (gimbal lock), jaw open
        np.testing.assert_allclose(o[7:10], [2.875, -0.225, 3.651], atol=1e-3)
        assert o[11] == pytest.approx(-math.pi / 2, abs=1e-3)
        assert o[13] == pytest.approx(JAW_OPEN, abs=0.02)
        # the needle's centre of mass is in the middle third of PSM1's box
        np.testing.assert_array_less([2.833 - 1e-3, 0.167 - 1e-3, 3.609 - 2e-3], o[14:17])
        np.testing.assert_array_less(o[14:17], [2.917 + 1e-3, 0.283 + 1e-3, 3.693 + 1e-3])
        # pitch mode: PSM1 keeps roll 0 and yaw -90 deg, so the jaw points along world +x; the tip is 1.5 mm (real)
        # beyond waypoint frame 5 and the wire crosses the jaw (its tangent along the EEF z axis)
        arm = u.robot.arms[0]
        assert o[3] == pytest.approx(0.0, abs=1e-3) and o[5] == pytest.approx(-math.pi / 2, abs=1e-3)
        frame_pos, frame_orn = u.task.needle.frame_pose(5)
        np.testing.assert_allclose(arm.tip_position() - frame_pos, [0.0075, 0.0, 0.0], atol=1.5e-3)
        tangent = np.array(pb.getMatrixFromQuaternion(frame_orn)).reshape(3, 3)[:, 1]
        assert abs(tangent @ arm.eef_rot[:, 2]) > 0.999
        # goal: centre of PSM2's box + N(0, 0.025^2) per axis
        assert np.all(np.abs(obs["desired_goal"] - [2.875, -0.225, 3.651]) < 0.125)
    assert statistics.median(times) < 0.15


def test_needle_regrasp_pitch_mode(regrasp):
    obs, _ = regrasp.reset(seed=0)
    o0 = obs["observation"]
    # PSM1 +1: pitch +15 deg; PSM2 -1 from -90 deg: clipped at -90 deg
    obs, *_ = regrasp.step(np.array([0, 0, 0, 1, -1, 0, 0, 0, -1, 1], dtype=float))
    o1 = obs["observation"]
    assert o1[4] - o0[4] == pytest.approx(math.radians(15), abs=2e-3)
    assert o1[3] == pytest.approx(0.0, abs=1e-3) and o1[5] == pytest.approx(-math.pi / 2, abs=1e-3)
    assert o1[11] == pytest.approx(-math.pi / 2, abs=1e-3)
    obs, *_ = regrasp.step(np.array([0, 0, 0, 0, -1, 0, 0, 0, 1, 1], dtype=float))
    o2 = obs["observation"]
    assert o2[11] == pytest.approx(math.radians(-75), abs=2e-3)
    # PSM2 keeps Euler (-180, pitch, 90) deg away from the gimbal lock
    assert abs(o2[10]) == pytest.approx(math.pi, abs=1e-3) and o2[12] == pytest.approx(math.pi / 2, abs=1e-3)
    # the welded needle turned with PSM1's jaw about the jaw axis (world x) through waypoint frame 5
    np.testing.assert_allclose(o1[29:32], o0[29:32], atol=2e-3)
    assert np.linalg.norm(o1[23:26] - o0[23:26]) > 0.03


def test_needle_regrasp_hand_over(regrasp, monkeypatch):
    u = regrasp.unwrapped
    obs, _ = regrasp.reset(seed=2)
    # the expert's third waypoint closes PSM2 on frame 4 while PSM1 still holds
    while u.task.expert.current < 3:
        obs, *_ = regrasp.step(u.expert_action(obs))
    assert u.robot.grasp.touching(1) == (True, True)
    assert u.robot.grasp.holder == 0
    # PSM2's close, with both its fingers on the wire, is a no-op while PSM1 holds
    obs, *_ = regrasp.step(np.array([0, 0, 0, 0, -1, 0, 0, 0, 0, -1], dtype=float))
    assert u.robot.grasp.touching(1) == (True, True)
    assert u.robot.grasp.holder == 0
    # fourth waypoint: PSM1 opens; PSM1's jaw is processed first, so PSM2 takes over and welds in the same step
    action = u.expert_action(obs)
    assert action[4] > 0 and action[9] < 0
    obs, *_ = regrasp.step(action)
    assert u.robot.grasp.holder == 1 and u.robot.grasp.weld is not None
    # PSM2 carries the needle on its own
    before = obs["achieved_goal"].copy()
    for _ in range(3):
        obs, *_ = regrasp.step(np.array([0, 0, 0, 0, 1, 0, 0, -1, 0, -1], dtype=float))
    assert u.robot.grasp.holder == 1
    assert obs["achieved_goal"][2] < before[2] - 0.1

    # the other way round takes a step more: PSM1's close comes before PSM2's release
    monkeypatch.setattr(u.robot.grasp, "touching", lambda arm_index: (True, True))
    regrasp.step(np.array([0, 0, 0, 0, -1, 0, 0, 0, 0, 1], dtype=float))
    assert u.robot.grasp.holder == -1
    regrasp.step(np.array([0, 0, 0, 0, -1, 0, 0, 0, 0, 1], dtype=float))
    assert u.robot.grasp.holder == 0


@pytest.mark.parametrize("task", TASKS)
def test_expert_small_sample(task):
    env = gym.make(task)
    for seed in range(2):
        success, first, holders = run_expert(env, seed)
        assert success == 1.0, f"{task} seed {seed}"
        assert 0.75 * SURROL_FIRST_SUCCESS[task] <= first <= 1.25 * SURROL_FIRST_SUCCESS[task]
        changes = [(a, b, act) for a, b, act in holders if a != b]
        # the holder changes only through a release by the holder and an activation by a closed arm
        assert all(b == -1 or act[5 * b + 4] < 0 for _, b, act in changes)
        assert all(a == -1 or act[5 * a + 4] >= 0 or b == -1 for a, b, act in changes)
        pairs = [(a, b) for a, b, _ in changes]
        if task == "NeedleRegrasp-v0":
            # PSM1 holds from the reset and hands over directly to PSM2
            assert pairs[0] == (0, 1)
        else:
            # PSM2 picks the block, releases it; PSM1 activates the step after, and places it
            assert pairs[:3] == [(-1, 1), (1, -1), (-1, 0)]
            release = next(t for t, (a, b, _) in enumerate(holders) if (a, b) == (1, -1))
            assert holders[release + 1][:2] == (-1, 0)
    env.close()


@pytest.mark.slow
@pytest.mark.parametrize("task", TASKS)
def test_expert_success_and_fidelity(task):
    check_expert_fidelity(task, 200, MIN_SUCCESS[task], SURROL_FIRST_SUCCESS[task])


def test_tools_of_the_two_arms_collide():
    env = gym.make("BiPegTransfer-v0")
    u = env.unwrapped
    obs, _ = env.reset(seed=0)
    kw = {"physicsClientId": u.sim.client}
    # both jaws to the same point over the board's middle (y = 0 is inside both motion boxes)
    target = np.array([2.7, 0.0, 3.7])
    touched = False
    for _ in range(30):
        o = obs["observation"]
        d1 = np.clip((target - o[0:3]) / 0.05, -1, 1)
        d2 = np.clip((target - o[7:10]) / 0.05, -1, 1)
        obs, *_ = env.step(np.concatenate([d1, [0, 1], d2, [0, 1]]))
        touched |= len(pb.getContactPoints(u.robot.arms[0].body, u.robot.arms[1].body, **kw)) > 0
    assert touched
    env.close()


@pytest.mark.parametrize("task", TASKS)
def test_bad_actions(task):
    check_bad_actions(task)


@pytest.mark.parametrize("task", TASKS)
def test_determinism(task):
    check_determinism(task, 20)


@pytest.mark.parametrize("task", TASKS)
def test_object_flying_off_and_adversarial_actions(task):
    env = gym.make(task)
    u = env.unwrapped
    obs, _ = env.reset(seed=0)
    # the object thrown far away: the episode goes on, the expert keeps answering
    u.task.obj.set_com_pose([60.0, -40.0, 30.0], (0.0, 0.0, 0.0, 1.0))
    pb.resetBaseVelocity(u.task.obj.body, [500.0, 300.0, -200.0], [80.0, 0.0, 0.0], physicsClientId=u.sim.client)
    for _ in range(10):
        obs, reward, _, _, info = env.step(u.expert_action(obs))
        assert all(np.all(np.isfinite(v)) for v in obs.values())
        assert reward == -1.0 and not info["is_success"]
    env.close()
    check_adversarial_actions(task, 2, 25)


def test_needle_regrasp_non_finite_state_is_recovered(regrasp):
    u = regrasp.unwrapped
    obs, _ = regrasp.reset(seed=0)
    start = obs["observation"].copy()
    for _ in range(3):
        obs, *_ = regrasp.step(u.expert_action(obs))
    pb.resetBasePositionAndOrientation(u.task.needle.body, [math.nan, 0.0, 3.5], [0, 0, 0, 1], physicsClientId=u.sim.client)
    obs, _, _, truncated, info = regrasp.step(PSM1_CLOSED)
    assert truncated and info["physics_failure"]
    # back to the episode's start: PSM1 holding the needle as after the reset grasp
    np.testing.assert_allclose(obs["observation"], start, atol=1e-3)
    assert u.robot.grasp.holder == 0 and u.robot.grasp.weld is not None
    obs, _ = regrasp.reset(seed=1)
    _, _, _, truncated, info = regrasp.step(PSM1_CLOSED)
    assert not truncated and "physics_failure" not in info


@pytest.mark.parametrize("task", TASKS)
def test_render_and_close(task):
    env = gym.make(task, render_mode="rgb_array")
    env.reset(seed=0)
    img = env.render()
    assert img.shape == (480, 640, 3) and img.dtype == np.uint8
    assert img.std() > 10
    env.close()
    assert not env.unwrapped.sim.connected
    env.close()

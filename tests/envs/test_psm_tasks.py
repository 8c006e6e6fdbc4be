"""The four single-arm PSM tasks: spaces, rewards, grasping, experts, determinism, isolation, robustness."""

import gc
import math
import os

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
    rollout,
    run_expert,
)

from surgical_envs.objects import Needle

TASKS = ["NeedleReach-v0", "GauzeRetrieve-v0", "NeedlePick-v0", "PegTransfer-v0"]
OBS_DIM = {"NeedleReach-v0": 7, "GauzeRetrieve-v0": 19, "NeedlePick-v0": 19, "PegTransfer-v0": 19}
#: SurRoL's median first-success step of its scripted experts
SURROL_FIRST_SUCCESS = {"NeedleReach-v0": 19, "GauzeRetrieve-v0": 34, "NeedlePick-v0": 40, "PegTransfer-v0": 34}


@pytest.mark.parametrize("task", TASKS)
def test_spaces_and_observation(task):
    env = gym.make(task)
    obs, info = env.reset(seed=0)
    assert env.action_space.shape == (5,)
    assert env.observation_space["observation"].shape == (OBS_DIM[task],)
    assert env.observation_space["achieved_goal"].shape == env.observation_space["desired_goal"].shape == (3,)
    assert env.observation_space.contains(obs)
    assert set(info) == {"is_success"}
    assert env.spec.max_episode_steps == 50
    env.close()


@pytest.mark.parametrize("task", TASKS)
def test_check_env(task):
    check_env_passes(task)


@pytest.mark.parametrize("task", TASKS)
def test_reward_matches_success_and_is_vectorised(task):
    # within 5 mm real (0.025 scaled); PegTransfer bounds z separately by 4 mm real (0.02 scaled)
    offsets = np.array([[0.0, 0.0, 0.0], [0.02, 0.0, 0.0], [0.0, 0.0, 0.03], [1.0, 0.0, 0.0]])
    check_reward(task, offsets, [0.0, 0.0, -1.0, -1.0])


def test_peg_transfer_success_rule():
    env = gym.make("PegTransfer-v0").unwrapped
    g = np.zeros(3)
    ag = np.array([[0.024, 0.0, -0.019], [0.0, 0.0, 0.021], [0.018, 0.018, 0.0], [0.0, 0.0, -0.0175]])
    np.testing.assert_array_equal(env.compute_reward(ag, np.tile(g, (4, 1)), None), [0.0, -1.0, -1.0, 0.0])
    env.close()


def test_object_observation_layout():
    env = gym.make("NeedlePick-v0").unwrapped
    obs, _ = env.reset(seed=2)
    o = obs["observation"]
    com, _ = pb.getBasePositionAndOrientation(env.task.needle.body, physicsClientId=env.sim.client)
    np.testing.assert_allclose(o[7:10], com, atol=1e-5)
    np.testing.assert_allclose(o[10:13], o[7:10] - o[0:3], atol=1e-5)
    np.testing.assert_allclose(o[13:16], obs["achieved_goal"], atol=1e-6)
    # COM 2R/pi (scaled) from the arc centre towards the arc middle; the mid-arc waypoint R from the centre
    centre = np.asarray(env.task.needle.frame_pose(0)[0])
    assert np.linalg.norm(o[7:10] - centre) == pytest.approx(2 * Needle.RADIUS * 5 / math.pi, abs=1e-5)
    assert np.linalg.norm(o[13:16] - centre) == pytest.approx(Needle.RADIUS * 5, abs=1e-5)
    # the needle settled on the pad (arc centre 3.4106 scaled in SurRoL)
    assert centre[2] == pytest.approx(3.4106, abs=5e-4)
    env.close()

    env = gym.make("GauzeRetrieve-v0").unwrapped
    obs, _ = env.reset(seed=2)
    o = obs["observation"]
    np.testing.assert_allclose(o[13:16], o[7:10])
    np.testing.assert_allclose(obs["achieved_goal"], o[7:10])
    assert o[9] == pytest.approx(3.3997, abs=5e-4)
    env.close()

    env = gym.make("PegTransfer-v0").unwrapped
    obs, _ = env.reset(seed=2)
    np.testing.assert_allclose(obs["achieved_goal"], obs["observation"][7:10])
    assert obs["observation"][9] == pytest.approx(3.523, abs=1e-3)
    assert obs["desired_goal"][2] == pytest.approx(3.5405, abs=1e-6)
    assert obs["desired_goal"][1] > 0 > obs["observation"][8]
    env.close()


def test_grasp_activation_weld_and_release():
    env = gym.make("NeedlePick-v0").unwrapped
    obs, _ = env.reset(seed=0)
    grasp = env.robot.grasp
    # closing in the air touches nothing: no activation
    for _ in range(3):
        obs, *_ = env.step(np.array([0.0, 0.0, 0.0, 0.0, -1.0]))
        assert grasp.holder == -1 and grasp.weld is None
    env.step(np.array([0.0, 0.0, 0.0, 0.0, 1.0]))
    obs, _ = env.reset(seed=0)
    history = []
    for _ in range(45):
        action = env.expert_action(obs)
        touching = grasp.touching(0)
        obs, *_ = env.step(action)
        history.append((action[4] < 0, touching, grasp.holder, grasp.weld is not None, obs["achieved_goal"][2]))
    activated = next(t for t, h in enumerate(history) if h[2] == 0)
    welded = next(t for t, h in enumerate(history) if h[3])
    # activation only on a close command with both fingers touching (contacts of the previous physics step)
    assert all(h[2] == -1 for h in history[:activated])
    assert history[activated][0] and all(history[activated][1])
    # the weld comes after the friction lift of 5 mm real above the settled height
    assert welded > activated
    assert history[welded][4] > env.task.start_z + 0.025
    assert not history[welded - 1][3]
    # opening releases
    obs, *_ = env.step(np.array([0.0, 0.0, 0.0, 0.0, 1.0]))
    assert grasp.holder == -1 and grasp.weld is None
    env.close()


def test_weld_released_when_fingers_lose_the_object(monkeypatch):
    env = gym.make("NeedlePick-v0").unwrapped
    obs, _ = env.reset(seed=0)
    for _ in range(40):
        obs, *_ = env.step(env.expert_action(obs))
    assert env.robot.grasp.weld is not None
    monkeypatch.setattr(env.robot.grasp, "touching", lambda arm_index: (False, False))
    env.step(np.array([0.0, 0.0, 0.0, 0.0, -1.0]))
    assert env.robot.grasp.holder == -1 and env.robot.grasp.weld is None
    env.close()


@pytest.mark.parametrize("task", TASKS)
def test_expert_small_sample(task):
    env = gym.make(task)
    for seed in range(3):
        success, _, _ = run_expert(env, seed)
        assert success == 1.0, f"{task} seed {seed}"
    env.close()


@pytest.mark.slow
@pytest.mark.parametrize("task", TASKS)
def test_expert_success_and_fidelity(task):
    check_expert_fidelity(task, 200, 0.98, SURROL_FIRST_SUCCESS[task])


@pytest.mark.parametrize("task", TASKS)
def test_bad_actions(task):
    check_bad_actions(task)


@pytest.mark.parametrize("task", TASKS)
def test_determinism(task):
    check_determinism(task, 25)


def test_envs_are_isolated():
    actions = np.random.default_rng(2).uniform(-1, 1, (20, 5))
    alone = {task: rollout(gym.make(task), 5, actions) for task in ("NeedlePick-v0", "PegTransfer-v0")}
    a, b = gym.make("NeedlePick-v0"), gym.make("PegTransfer-v0")
    assert a.unwrapped.sim.client != b.unwrapped.sim.client
    obs_a, _ = a.reset(seed=5)
    obs_b, _ = b.reset(seed=5)
    out_a, out_b = [obs_a], [obs_b]
    for act in actions:
        out_a.append(a.step(act)[0])
        out_b.append(b.step(act)[0])
    for key, out in (("NeedlePick-v0", out_a), ("PegTransfer-v0", out_b)):
        got = np.array([np.concatenate([o["observation"], o["desired_goal"]]) for o in out])
        np.testing.assert_array_equal(got, alone[key])
    a.close()
    b.close()


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6


def test_create_and_close_200_envs_leaks_nothing():
    fds, rss, clients = [], [], set()
    for i in range(200):
        env = gym.make(TASKS[i % 4])
        env.reset(seed=i)
        clients.add(env.unwrapped.sim.client)
        env.close()
        assert not env.unwrapped.sim.connected
        if i in (39, 199):
            gc.collect()
            fds.append(len(os.listdir("/proc/self/fd")))
            rss.append(_rss_mb())
    assert fds[1] <= fds[0]
    assert max(clients) < 4
    assert rss[1] - rss[0] < 20.0, f"memory grew from {rss[0]:.0f} MB to {rss[1]:.0f} MB"


@pytest.mark.parametrize("task", TASKS)
def test_adversarial_actions_never_break_the_env(task):
    check_adversarial_actions(task, 2, 50)


def test_non_finite_state_is_recovered():
    env = gym.make("NeedlePick-v0")
    u = env.unwrapped
    obs, _ = env.reset(seed=0)
    start = obs["observation"].copy()
    pb.resetBasePositionAndOrientation(u.task.needle.body, [math.nan, 0.0, 3.5], [0, 0, 0, 1], physicsClientId=u.sim.client)
    obs, _, _, truncated, info = env.step(np.zeros(5))
    assert truncated and info["physics_failure"]
    assert np.all(np.isfinite(obs["observation"]))
    np.testing.assert_allclose(obs["observation"][7:10], start[7:10], atol=1e-6)
    obs, _ = env.reset(seed=1)
    _, _, _, truncated, info = env.step(np.zeros(5))
    assert not truncated and "physics_failure" not in info
    env.close()


def test_non_finite_welded_object_is_recovered():
    # through the weld the failure reaches the arm, even its fixed base's pose
    env = gym.make("NeedlePick-v0")
    u = env.unwrapped
    obs, _ = env.reset(seed=0)
    start = obs["observation"].copy()
    for _ in range(40):
        obs, *_ = env.step(u.expert_action(obs))
    assert u.robot.grasp.weld is not None
    pb.resetBasePositionAndOrientation(u.task.needle.body, [math.nan, 0.0, 3.5], [0, 0, 0, 1], physicsClientId=u.sim.client)
    obs, _, _, truncated, info = env.step(np.array([0.0, 0.0, 0.0, 0.0, -1.0]))
    assert truncated and info["physics_failure"]
    np.testing.assert_allclose(obs["observation"], start, atol=1e-5)
    obs, *_ = env.step(np.array([0.0, 0.0, 1.0, 0.0, -1.0]))
    assert np.all(np.isfinite(obs["observation"]))
    env.close()


def test_render_rgb_array():
    env = gym.make("PegTransfer-v0", render_mode="rgb_array")
    env.reset(seed=0)
    img = env.render()
    assert img.shape == (480, 640, 3) and img.dtype == np.uint8
    assert img.std() > 10
    env.close()
    env = gym.make("NeedlePick-v0")
    env.reset(seed=0)
    assert env.render() is None
    env.close()

"""The four ECM tasks: spaces, rewards, action effects, centroid, experts, determinism, defect flags, robustness."""

import gymnasium as gym
import numpy as np
import pybullet as pb
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import surgical_envs  # noqa: F401  (registers the ids)
from surgical_envs.base import InvalidActionError
from surgical_envs.ecm.arm import ROLL_GAIN
from surgical_envs.tasks.misorient import misorientation

ECM_TASKS = ("ECMReach-v0", "MisOrient-v0", "StaticTrack-v0", "ActiveTrack-v0")
#: observation, goal and action sizes (goal 0: not a goal task)
DIMS = {"ECMReach-v0": (6, 3, 3), "MisOrient-v0": (9, 1, 1), "StaticTrack-v0": (10, 3, 3), "ActiveTrack-v0": (10, 0, 3)}


def make(env_id: str, **kwargs) -> gym.Env:
    return gym.make(env_id, **kwargs).unwrapped


def flat(obs: dict | np.ndarray) -> np.ndarray:
    return np.concatenate([obs[key].ravel() for key in sorted(obs)]) if isinstance(obs, dict) else np.asarray(obs)


def rollout(env: gym.Env, seed: int, actions: np.ndarray) -> list[np.ndarray]:
    obs, _ = env.reset(seed=seed)
    out = [flat(obs)]
    for action in actions:
        obs, *_ = env.step(action)
        out.append(flat(obs))
    return out


def expert_episode(env: gym.Env, seed: int, steps: int) -> tuple[list[float], dict]:
    """Run the expert; returns the per-step rewards and the last info."""
    obs, info = env.reset(seed=seed)
    rewards = []
    for _ in range(steps):
        obs, reward, terminated, _, info = env.step(env.expert_action(obs))
        rewards.append(reward)
        if terminated:
            break
    return rewards, info


@pytest.mark.parametrize("env_id", ECM_TASKS)
def test_spaces_and_dimensions(env_id):
    env = make(env_id)
    obs_dim, goal_dim, act_dim = DIMS[env_id]
    assert env.action_space.shape == (act_dim,)
    obs, info = env.reset(seed=0)
    if goal_dim:
        assert env.observation_space["observation"].shape == (obs_dim,)
        assert env.observation_space["achieved_goal"].shape == env.observation_space["desired_goal"].shape == (goal_dim,)
        assert set(info) == {"is_success"}
    else:
        assert env.observation_space.shape == (obs_dim,)
        assert "is_success" not in info
    assert env.observation_space.contains(obs)
    env.close()


@pytest.mark.parametrize("env_id", ECM_TASKS)
def test_env_checkers(env_id):
    env = make(env_id)
    gym_check_env(env, skip_render_check=True)
    sb3_check_env(env, warn=True)
    env.close()


@pytest.mark.parametrize("env_id", ["ECMReach-v0", "MisOrient-v0", "StaticTrack-v0"])
def test_sparse_reward_and_vectorised_compute_reward(env_id):
    env = make(env_id)
    obs, _ = env.reset(seed=1)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert reward == env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info) == info["is_success"] - 1.0
    assert not terminated and not truncated
    goals = np.repeat(obs["desired_goal"][None], 4, axis=0)
    achieved = goals.copy()
    achieved[1] += env.task.distance_threshold * 0.5
    achieved[2] += env.task.distance_threshold * 2.0
    achieved[3] -= env.task.distance_threshold * 1.5
    rewards = env.compute_reward(achieved, goals, [info] * 4)
    assert rewards.shape == (4,)
    np.testing.assert_array_equal(rewards, [0.0, 0.0, -1.0, -1.0])
    env.close()


def test_static_track_success_ignores_wz_by_default_and_checks_it_with_the_flag():
    achieved = np.array([[0.004, -0.003, 0.0], [0.004, -0.003, 0.05], [0.02, 0.0, 0.0]])
    goals = np.zeros((3, 3))
    default, strict = make("StaticTrack-v0"), make("StaticTrack-v0", orientation_success=True)
    np.testing.assert_array_equal(default.compute_reward(achieved, goals, None), [0.0, 0.0, -1.0])
    np.testing.assert_array_equal(strict.compute_reward(achieved, goals, None), [0.0, -1.0, -1.0])


def test_pixel_error_flag_makes_wz_independent_of_expert_calls():
    """Default (SurRoL): asking the expert changes the next w_z; with the flag it does not."""
    actions = np.tile([0.6, -0.4, 0.2], (6, 1))
    for flag, expect_equal in ((False, False), (True, True)):
        wz = []
        for ask in (False, True):
            env = make("StaticTrack-v0", pixel_error_from_centroid=flag)
            obs, _ = env.reset(seed=3)
            for action in actions:
                obs, *_ = env.step(action)
            if ask:
                env.expert_action(obs)
            obs, *_ = env.step(actions[0])
            wz.append(obs["observation"][9])
            env.close()
        assert wz[0] != 0.0
        assert bool(wz[0] == wz[1]) is expect_equal, (flag, wz)
    # default and no expert call: h = 0, so w_z is the bare roll correction 25 * delta
    env = make("StaticTrack-v0")
    obs, _ = env.reset(seed=3)
    for action in actions:
        obs, *_ = env.step(action)
    delta = env.robot.arm.roll_error(env.robot.arm.joints())
    env.step(actions[0])
    assert env.robot.arm.wz == pytest.approx(ROLL_GAIN * delta)


def test_ecm_reach_dmove_moves_camera_the_right_way():
    env = make("ECMReach-v0")
    obs, _ = env.reset(seed=0)
    np.testing.assert_allclose(obs["achieved_goal"], [0.5, 0.0, 0.7], atol=1e-6)
    after, *_ = env.step(np.array([1.0, 0.0, 0.0]))
    # RCM x is world -y; about 9.2 mm per unit action (the motors reach ~92 % of the target in one step)
    np.testing.assert_allclose(after["achieved_goal"] - obs["achieved_goal"], [0.0, -0.0092, 0.0], atol=5e-4)
    np.testing.assert_allclose(after["observation"][:3] - obs["observation"][:3], [0.0092, 0.0, 0.0], atol=5e-4)


def test_ecm_reach_command_past_a_joint_limit_is_dropped():
    env = make("ECMReach-v0")
    env.reset(seed=0)
    dropped = []
    for _ in range(12):  # up the RCM z-axis: the pitch runs into its -45 deg limit after 7 steps
        env.step(np.array([0.0, 0.0, 1.0]))
        dropped.append(env.robot.command_dropped)
    assert dropped == [False] * 7 + [True] * 5
    assert np.deg2rad(-45.0) < env.robot.arm.joints()[1] < np.deg2rad(-30.0)
    np.testing.assert_allclose(env.robot.arm.joints(), env.robot.arm.targets, atol=1e-5)


def test_misorient_roll_sign_and_measure():
    env = make("MisOrient-v0")
    obs, _ = env.reset(seed=0)
    after, *_ = env.step(np.array([1.0]))
    # SurRoL: a = +1 changes the misorientation by about -2.7 deg
    assert np.rad2deg(after["achieved_goal"][0] - obs["achieved_goal"][0]) == pytest.approx(-2.7, abs=0.3)
    ecm = env.robot.arm

    def measure(joints):
        frame = ecm.end_frame(np.asarray(joints))
        return misorientation(frame[:3, 3] + 0.02 * frame[:3, 2], ecm.camera_rotation(np.asarray(joints)), *env.task.reference)

    assert measure([0.0, 0.0, 0.0, 0.0]) == pytest.approx(0.0, abs=1e-9)
    # a pure roll about the optical axis turns the image by exactly that angle (insertion does not matter)
    assert measure([0.0, 0.0, 0.15, 0.3]) == pytest.approx(-0.3, abs=1e-9)
    assert abs(measure([0.4, -0.2, 0.1, 0.0])) > 0.01


def test_centroid_from_mask_agrees_with_projection_and_full_render():
    env = make("StaticTrack-v0")
    rng = np.random.default_rng(0)
    checked = 0
    for seed in range(4):
        env.reset(seed=seed)
        for _ in range(3):
            env.step(rng.uniform(-1, 1, 3))
            joints = env.robot.arm.joints()
            mask, view = env.robot.endoscope.target_mask(joints, env.task.cubes)
            _, full = env.robot.endoscope.render(joints)
            # rendering only the possible occluders gives exactly the target pixels of a full render
            np.testing.assert_array_equal(mask, full == env.task.cubes.target)
            in_view, centroid = env.robot.endoscope.centroid(joints, env.task.cubes)
            if in_view:
                projected = env.robot.endoscope.project(view, env.task.cubes.positions()[0])
                assert np.abs(centroid - projected).max() < 0.05
                checked += 1
    assert checked >= 8


def test_out_of_view_target_uses_projection():
    env = make("StaticTrack-v0")
    env.reset(seed=0)
    env.task.cubes.place(env.task.cubes.target, np.array([0.08, 2.0, 0.05]), 0.0)
    obs, *_ = env.step(np.zeros(3))
    assert obs["observation"][6] == 0.0
    # image right is world +y at the home pose: far to the right, beyond the image edge
    assert obs["observation"][7] > 1.0


@pytest.mark.parametrize("env_id", ["ECMReach-v0", "MisOrient-v0", "StaticTrack-v0"])
def test_expert_succeeds_on_a_few_seeds(env_id):
    env = make(env_id)
    successes = [expert_episode(env, seed, 50)[1]["is_success"] for seed in range(6)]
    assert np.mean(successes) >= 5 / 6
    env.close()


def test_active_track_expert_tracks():
    env = make("ActiveTrack-v0")
    rewards, info = expert_episode(env, 0, 150)
    assert len(rewards) == 150 and not info["target_lost"]
    assert np.mean(rewards) > 0.9
    assert set(info) == {"achieved_goal", "in_view", "tracking_error", "target_lost"}


@pytest.mark.parametrize("env_id", ECM_TASKS)
def test_determinism_under_a_seed(env_id):
    dims = DIMS[env_id][2]
    actions = np.random.default_rng(4).uniform(-1, 1, (12, dims))
    first, second = make(env_id), make(env_id)
    rollout(second, 3, actions[::-1])  # history must not matter: a seeded reset is a fresh start
    a, b = rollout(first, 7, actions), rollout(second, 7, actions)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(rollout(first, 8, actions)[0], a[0])


def test_active_track_trajectory_is_seeded_and_start_index_carries_over():
    env, other = make("ActiveTrack-v0"), make("ActiveTrack-v0")
    env.reset(seed=5)
    other.reset(seed=5)
    np.testing.assert_array_equal(env.task.trajectory.points, other.task.trajectory.points)
    points = env.task.trajectory.points
    assert points.shape == (2000, 2)
    assert points[:, 0].min() > -0.45 and points[:, 0].max() < 0.75 and np.abs(points[:, 1]).max() < 0.55
    gaps = np.linalg.norm(np.diff(np.vstack([points, points[:1]]), axis=0), axis=1)
    assert gaps.max() < 5 * np.median(gaps)  # closed, no jump from the last sample back to the first
    other.reset(seed=6)
    assert not np.array_equal(other.task.trajectory.points, points)
    for _ in range(7):
        env.step(np.zeros(3))
    assert env.task.path_index == 70
    env.reset()
    assert env.task.path_index == 70
    np.testing.assert_allclose(env.task.cubes.positions()[0][:2], env.task.trajectory[70], atol=2e-3)
    env.reset(seed=5)
    assert env.task.path_index == 0


def test_active_track_target_pushes_sleeping_distractors_away():
    env = make("ActiveTrack-v0")
    env.reset(seed=0)
    blocker = env.task.cubes.bodies[1]
    ahead = np.array([*env.task.trajectory[env.task.path_index + 30], 0.04])
    env.task.cubes.place(blocker, ahead, 0.0)
    env.sim.step(30)
    env.task.cubes.rest()
    for _ in range(8):
        env.step(np.zeros(3))
    assert np.linalg.norm(env.sim.base_pose(blocker)[0][:2] - ahead[:2]) > 0.02


def test_active_track_terminates_when_target_leaves_view():
    env = make("ActiveTrack-v0")
    env.reset(seed=0)
    far = np.array([-2.0, 0.0])
    env.task.trajectory.points[:] = far
    env.task.cubes.place(env.task.cubes.target, np.array([*far, 0.05]), 0.0)
    env.task.pin_target()
    _, reward, terminated, _, info = env.step(np.zeros(3))
    assert terminated and info["target_lost"] and not info["in_view"]
    assert reward < 0.5


def test_bad_actions_raise_clear_errors_and_big_ones_are_clipped():
    env = make("ECMReach-v0")
    env.reset(seed=0)
    with pytest.raises(InvalidActionError, match="shape"):
        env.step(np.zeros(4))
    with pytest.raises(InvalidActionError, match="NaN"):
        env.step(np.array([np.nan, 0.0, 0.0]))
    with pytest.raises(InvalidActionError, match="numeric"):
        env.step("up")
    clipped = rollout(env, 0, [np.array([5.0, 0.0, 0.0])])
    unit = rollout(env, 0, [np.array([1.0, 0.0, 0.0])])
    np.testing.assert_array_equal(clipped[-1], unit[-1])


def test_flying_cube_does_not_break_the_env():
    env = make("StaticTrack-v0")
    env.reset(seed=0)
    env.sim.call(pb.resetBaseVelocity, env.task.cubes.target, [0.0, 0.0, 400.0], [50.0, 0.0, 0.0])
    for _ in range(20):
        obs, *_ = env.step(env.action_space.sample())
        assert np.all(np.isfinite(flat(obs))) and env.observation_space.contains(obs)
    assert np.abs(env.task.cubes.positions()).max() < 5.0


def test_close_releases_the_world():
    env = make("StaticTrack-v0")
    env.reset(seed=0)
    client = env.sim.client
    env.close()
    assert not pb.isConnected(physicsClientId=client)
    env.close()


@pytest.mark.parametrize(("env_id", "width"), [("ECMReach-v0", 640), ("MisOrient-v0", 1120), ("StaticTrack-v0", 1120)])
def test_render_does_not_change_the_episode(env_id, width):
    actions = np.full((3, DIMS[env_id][2]), 0.5)
    plain = rollout(make(env_id), 0, actions)
    env = make(env_id, render_mode="rgb_array")
    obs, _ = env.reset(seed=0)
    pictured = [flat(obs)]
    for action in actions:
        picture = env.render()
        assert picture.shape == (480, width, 3) and picture.dtype == np.uint8 and picture.std() > 10
        pictured.append(flat(env.step(action)[0]))
    for x, y in zip(plain, pictured, strict=True):
        np.testing.assert_array_equal(x, y)
    assert make(env_id).render() is None


@pytest.mark.slow
@pytest.mark.parametrize("env_id", ["ECMReach-v0", "MisOrient-v0", "StaticTrack-v0"])
def test_expert_success_at_last_step_over_200_resets(env_id):
    env = gym.make(env_id).unwrapped
    success = [expert_episode(env, seed, 50)[1]["is_success"] for seed in range(200)]
    print(f"{env_id}: expert success at the last step {np.mean(success):.3f} over 200 resets")
    assert np.mean(success) >= 0.97


@pytest.mark.slow
def test_active_track_expert_reward_over_full_episodes():
    env = gym.make("ActiveTrack-v0").unwrapped
    rewards, lost = [], 0
    for seed in range(10):
        episode, info = expert_episode(env, seed, 500)
        rewards += episode + [0.0] * (500 - len(episode))  # an early end counts as zero reward for the lost steps
        lost += info["target_lost"]
    print(f"ActiveTrack-v0: expert mean reward per step {np.mean(rewards):.4f} over 10 x 500 steps, {lost} lost")
    assert np.mean(rewards) >= 0.9

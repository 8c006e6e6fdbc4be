"""Misuse of an env gets gymnasium's error types with a message that says what to do, never a raw pybullet.error."""

import gymnasium as gym
import numpy as np
import pybullet as pb
import pytest
from gymnasium import error

import surgical_envs

IDS = surgical_envs.task_ids()


@pytest.mark.parametrize("env_id", IDS)
def test_step_before_the_first_reset_of_the_unwrapped_env(env_id):
    env = gym.make(env_id).unwrapped
    try:
        with pytest.raises(error.ResetNeeded, match=r"reset\(\) before"):
            env.step(env.action_space.sample())
        env.reset(seed=0)
        env.step(np.zeros(env.action_space.shape))
    finally:
        env.close()


@pytest.mark.parametrize("env_id", ["NeedlePick-v0", "StaticTrack-v0"])
@pytest.mark.parametrize("unwrapped", [False, True])
def test_step_reset_and_render_after_close(env_id, unwrapped):
    env = gym.make(env_id, render_mode="rgb_array")
    target = env.unwrapped if unwrapped else env
    target.reset(seed=0)
    target.close()
    action = np.zeros(env.action_space.shape)
    with pytest.raises(error.ClosedEnvironmentError, match=r"step\(\) called after close\(\)"):
        target.step(action)
    with pytest.raises(error.ClosedEnvironmentError, match=r"reset\(\) called after close\(\)"):
        target.reset(seed=0)
    with pytest.raises(error.ClosedEnvironmentError, match=r"render\(\) called after close\(\)"):
        target.render()
    target.close()  # closing twice is fine


def test_errors_are_not_pybullet_errors():
    env = gym.make("ECMReach-v0").unwrapped
    env.close()
    with pytest.raises(error.ClosedEnvironmentError) as caught:
        env.step(np.zeros(3))
    assert not isinstance(caught.value, pb.error)


def test_only_goal_tasks_have_compute_reward():
    """gymnasium's and SB3's env checkers take an env with ``compute_reward`` for a goal env."""
    for env_id in IDS:
        env = gym.make(env_id).unwrapped
        assert hasattr(env, "compute_reward") is (env_id != "ActiveTrack-v0"), env_id
        env.close()


def test_task_registry_is_the_one_list_of_ids_and_domains():
    assert IDS == list(surgical_envs.TASKS)
    assert [len(surgical_envs.task_ids(domain)) for domain in surgical_envs.DOMAINS] == [4, 4, 2]
    assert all(env_id in gym.registry for env_id in IDS)
    for env_id, info in surgical_envs.TASKS.items():
        assert gym.spec(env_id).max_episode_steps == info.max_episode_steps
    with pytest.raises(ValueError, match="unknown domain"):
        surgical_envs.task_ids("ECM")

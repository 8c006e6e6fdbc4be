"""Checks shared by the single-arm and the bimanual PSM task tests (any number of arms)."""

from __future__ import annotations

import statistics
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import surgical_envs  # noqa: F401  (registers the ids)
from surgical_envs.base import InvalidActionError


def run_expert(env: gym.Env, seed: int) -> tuple[float, int | None, list[tuple[int, int, np.ndarray]]]:
    """One expert episode of 50 steps.

    :return: success at the last step, the first successful step (1-based, ``None`` if never) and per step the
        grasp holder before and after it and the action
    """
    u = env.unwrapped
    obs, _ = env.reset(seed=seed)
    first = None
    info = {"is_success": 0.0}
    holders = []
    for t in range(50):
        before = u.robot.grasp.holder if u.robot.grasp is not None else -1
        action = u.expert_action(obs)
        obs, _, _, _, info = env.step(action)
        holders.append((before, u.robot.grasp.holder if u.robot.grasp is not None else -1, action))
        if first is None and info["is_success"]:
            first = t + 1
    return info["is_success"], first, holders


def rollout(env: gym.Env, seed: int, actions: np.ndarray) -> np.ndarray:
    """Observations and goals of an episode driven by ``actions``, one row per step (reset included)."""
    obs, _ = env.reset(seed=seed)
    out = [np.concatenate([obs["observation"], obs["desired_goal"]])]
    for a in actions:
        obs, *_ = env.step(a)
        out.append(np.concatenate([obs["observation"], obs["desired_goal"]]))
    return np.array(out)


def check_env_passes(task: str) -> None:
    """gymnasium's and SB3's env checkers accept the task."""
    env = gym.make(task).unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # infinite observation bounds, as in SurRoL
        gym_check_env(env, skip_render_check=True)
        sb3_check_env(env, warn=False)
    env.close()


def check_reward(task: str, offsets: np.ndarray, expected: list[float]) -> None:
    """The step reward is success - 1 and equals ``compute_reward``; batched ``compute_reward`` of goal + ``offsets``
    gives ``expected``."""
    env = gym.make(task)
    obs, _ = env.reset(seed=1)
    u = env.unwrapped
    for _ in range(3):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert reward == info["is_success"] - 1.0
        assert reward == u.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
        assert not terminated and not truncated
    g = obs["desired_goal"]
    rewards = u.compute_reward(g + offsets, np.tile(g, (len(offsets), 1)), [{}] * len(offsets))
    assert rewards.shape == (len(offsets),)
    np.testing.assert_array_equal(rewards, expected)
    env.close()


def check_expert_fidelity(task: str, episodes: int, min_success: float, surrol_median_first: int) -> None:
    """Expert success at the last step over seeded episodes, and its median first-success step within 25 % of
    SurRoL's."""
    env = gym.make(task)
    results = [run_expert(env, seed)[:2] for seed in range(episodes)]
    env.close()
    success = np.mean([r[0] for r in results])
    median_first = statistics.median(r[1] for r in results if r[1] is not None)
    print(f"{task}: success {success:.3f}, median first success {median_first}")
    assert success >= min_success
    assert abs(median_first - surrol_median_first) <= 0.25 * surrol_median_first


def check_bad_actions(task: str) -> None:
    """Wrong shapes, NaN and non-numeric actions raise clear errors; out-of-range actions are clipped."""
    env = gym.make(task)
    n = env.action_space.shape[0]
    env.reset(seed=0)
    with pytest.raises(InvalidActionError, match="shape"):
        env.step(np.zeros(n - 1))
    with pytest.raises(InvalidActionError, match="NaN"):
        env.step(np.r_[0.0, np.nan, np.zeros(n - 2)])
    with pytest.raises(InvalidActionError, match="numeric"):
        env.step("left")
    env.close()
    big = np.random.default_rng(0).uniform(-5, 5, (6, n))
    a, b = gym.make(task), gym.make(task)
    np.testing.assert_array_equal(rollout(a, 3, big), rollout(b, 3, np.clip(big, -1, 1)))
    a.close()
    b.close()


def check_determinism(task: str, steps: int) -> None:
    """A reused env (another episode first) replays a seed exactly like a fresh one; another seed differs."""
    a, b = gym.make(task), gym.make(task)
    actions = np.random.default_rng(1).uniform(-1, 1, (steps, a.action_space.shape[0]))
    rollout(a, 100, actions)
    first = rollout(a, 7, actions)
    np.testing.assert_array_equal(first, rollout(b, 7, actions))
    assert not np.array_equal(first[0], rollout(b, 8, actions)[0])
    a.close()
    b.close()


def check_adversarial_actions(task: str, episodes: int, steps: int) -> None:
    """Bang-bang motion, full turns and jaw flips every step, with huge values now and then: observations stay finite."""
    env = gym.make(task)
    n = env.action_space.shape[0]
    rng = np.random.default_rng(3)
    for episode in range(episodes):
        obs, _ = env.reset(seed=episode)
        for t in range(steps):
            action = np.sign(rng.uniform(-1, 1, n)) * (1.0 if t % 7 else 100.0)
            obs, *_ = env.step(np.clip(action, -1e3, 1e3))
            assert all(np.all(np.isfinite(v)) for v in obs.values())
    env.close()

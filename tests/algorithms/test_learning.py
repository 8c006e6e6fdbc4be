"""Learning checks (slow): DEX with 20 demonstrations solves a sparse pick-and-place task that TD3 + HER does not
solve in the same budget. Run with ``pytest -m slow tests/algorithms/test_learning.py`` (about 10 minutes on one core)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3 import TD3, HerReplayBuffer
from stable_baselines3.common.noise import NormalActionNoise

from sb3_dex import DEX

BUDGET = 20_000
SHARED = dict(learning_starts=500, batch_size=128, train_freq=50, gradient_steps=40, buffer_size=BUDGET, seed=0)


def success_rate(model, episodes: int = 50) -> float:
    env = gym.make("PointPickPlace-v0")
    scores = []
    for episode in range(episodes):
        obs, info = env.reset(seed=10_000 + episode)
        done = False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
        scores.append(info["is_success"])
    return float(np.mean(scores))


@pytest.mark.slow
def test_dex_with_20_demos_beats_td3_her_on_pick_and_place():
    th.set_num_threads(1)
    # the guidance weight decays from the paper's 5 to 0 over training: with only 20 demos the kNN estimate is
    # coarse, and a constant α keeps pulling a policy that already succeeds back towards it
    dex = DEX("MultiInputPolicy", gym.make("PointPickPlace-v0"), n_demos=20, alpha=lambda progress: 5.0 * progress, **SHARED)
    dex.learn(BUDGET)
    td3 = TD3(
        "MultiInputPolicy",
        gym.make("PointPickPlace-v0"),
        replay_buffer_class=HerReplayBuffer,
        action_noise=NormalActionNoise(np.zeros(3), 0.1 * np.ones(3)),
        policy_kwargs=dict(net_arch=[256, 256, 256]),
        **SHARED,
    )
    td3.learn(BUDGET)
    dex_success, td3_success = success_rate(dex), success_rate(td3)
    print(f"after {BUDGET} steps: DEX {dex_success:.2f}, TD3+HER {td3_success:.2f}")
    # measured: DEX 0.90, TD3+HER 0.16 (seed 0); DEX 0.87-0.97 at 20k steps over seeds 0 and 1
    assert dex_success >= 0.8
    assert td3_success <= dex_success - 0.3

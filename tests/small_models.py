"""Small, fast DEX models on the toy tasks, shared by the tests of the algorithms and of the tools."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_dex import DEX

#: the benchmark CLI's settings of a tiny sweep on the toy pick-and-place task (seconds per cell)
TINY = [
    "--tasks",
    "PointPickPlace-v0",
    "--steps",
    "1500",
    "--n-demos",
    "2",
    "--eval-every",
    "500",
    "--eval-episodes",
    "3",
    "--set",
    "learning_starts=300",
    "--set",
    "gradient_steps=5",
    "--set",
    "batch_size=32",
    "--gym-packages",
    "toy_envs",
]

FAST = dict(learning_starts=50, batch_size=32, demo_batch_size=32, train_freq=25, gradient_steps=5, buffer_size=5000)


def small_dex(env: gym.Env, algo: type[DEX] = DEX, **kwargs) -> DEX:
    """DEX (or a subclass, ``algo``) with tiny networks and few updates; ``kwargs`` override any setting."""
    params = {**FAST, "policy_kwargs": dict(net_arch=[32, 32]), "seed": 0, **kwargs}
    return algo("MultiInputPolicy" if isinstance(env.observation_space, gym.spaces.Dict) else "MlpPolicy", env, **params)


def assert_same_networks(reference: BaseAlgorithm, model: BaseAlgorithm) -> None:
    """``model``'s networks equal ``reference``'s (an SB3 model), bit for bit; its own normaliser aside."""
    expected = reference.policy.state_dict()
    params = {key: value for key, value in model.policy.state_dict().items() if "normalizer" not in key}
    assert set(expected) == set(params)
    for key, value in expected.items():
        assert th.equal(value, params[key]), key


def learn_briefly(env: gym.Env, demonstrations: Any) -> DEX:
    """DEX given ``demonstrations``, after 60 steps (10 updates) on ``env``."""
    model = DEX(
        "MultiInputPolicy", env, demonstrations=demonstrations, learning_starts=50, batch_size=32, buffer_size=2000, seed=0
    )
    model.learn(60)
    return model

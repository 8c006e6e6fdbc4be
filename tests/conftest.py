"""Shared fixtures: an isolated demo cache, the toy tasks, and demonstrations for SB3's BitFlippingEnv."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from stable_baselines3.common.envs import BitFlippingEnv

sys.path.insert(0, str(Path(__file__).parent))

import toy_envs  # noqa: F401  (registers the toy tasks)

from sb3_dex.demos import Demonstrations, Episode


@pytest.fixture(autouse=True)
def _isolated_demo_cache(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> Path:
    cache = tmp_path_factory.mktemp("demo_cache")
    monkeypatch.setenv("SB3_DEX_CACHE_DIR", str(cache))
    return cache


def bit_flipping_demos(n_episodes: int = 4, n_bits: int = 4, seed: int = 0) -> Demonstrations:
    """Expert episodes for BitFlippingEnv(continuous=True): flip exactly the bits that differ from the goal."""
    env = BitFlippingEnv(n_bits=n_bits, continuous=True, max_steps=n_bits)
    episodes = []
    for i in range(n_episodes):
        obs, _ = env.reset(seed=seed + i)
        observations, actions, rewards, terms = [obs], [], [], []
        for _ in range(n_bits):
            # flip the first bit that differs from the goal: several transitions per episode
            action = -np.ones(n_bits, dtype=np.float32)
            differs = np.flatnonzero(obs["observation"] != obs["desired_goal"])
            if len(differs):
                action[differs[0]] = 1.0
            obs, reward, terminated, truncated, _ = env.step(action)
            observations.append(obs)
            actions.append(action)
            rewards.append(reward)
            terms.append(terminated)
            if terminated or truncated:
                break
        obs_arrays = {key: np.stack([o[key] for o in observations]) for key in observations[0]}
        episodes.append(Episode(obs_arrays, np.stack(actions), np.array(rewards), np.array(terms)))
    return Demonstrations(episodes, {"env_id": None})


@pytest.fixture
def bitflip_demos() -> Demonstrations:
    return bit_flipping_demos()

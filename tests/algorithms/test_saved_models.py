"""Models saved by an earlier release load with the current code, act as they did, and learn on.

The files in ``tests/data/`` and the actions recorded with them come from ``tests/data/make_saved_models.py`` (its
docstring says how they were made).
"""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from sb3_dex.baselines import DDPGBC
from sb3_dex.buffers import DemoHerReplayBuffer
from sb3_dex.dex import DEX

DATA = Path(__file__).resolve().parent.parent / "data"
RECORD = json.loads((DATA / "saved_models.json").read_text())
CLASSES = {"dex": DEX, "ddpgbc": DDPGBC}
PROBE_SEEDS = (0, 1, 2)


def _probe() -> dict[str, np.ndarray]:
    env = gym.make(RECORD["env_id"])
    observations = [env.reset(seed=seed)[0] for seed in PROBE_SEEDS]
    return {key: np.stack([obs[key] for obs in observations]) for key in observations[0]}


@pytest.mark.parametrize("name", sorted(RECORD["models"]))
def test_model_of_an_earlier_release_acts_as_it_did(name: str) -> None:
    saved = RECORD["models"][name]
    model = CLASSES[name].load(DATA / saved["file"], device="cpu")
    actions, _ = model.predict(_probe(), deterministic=True)
    np.testing.assert_allclose(actions, np.array(saved["actions"]), rtol=0, atol=1e-6)


@pytest.mark.parametrize("name", sorted(RECORD["models"]))
def test_model_of_an_earlier_release_learns_on(name: str) -> None:
    saved = RECORD["models"][name]
    model = CLASSES[name].load(DATA / saved["file"], env=gym.make(RECORD["env_id"]), device="cpu")
    steps = model.num_timesteps
    weights = [param.detach().clone() for param in model.actor.parameters()]
    model.learn(60, reset_num_timesteps=False)
    assert model.num_timesteps == steps + 60
    # the demonstrations came back (collected again from the recorded seed) and training changed the actor
    assert isinstance(model.replay_buffer, DemoHerReplayBuffer) and model.replay_buffer.n_demo_transitions > 0
    after = model.actor.parameters()
    assert any(not np.array_equal(a.numpy(), b.detach().numpy()) for a, b in zip(weights, after, strict=True))
    actions, _ = model.predict(_probe(), deterministic=True)
    assert actions.shape == (len(PROBE_SEEDS), 3) and np.all(np.abs(actions) <= 1.0)

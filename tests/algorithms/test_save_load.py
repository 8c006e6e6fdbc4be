"""Saving, loading and resuming DEX: model, normaliser, estimator and (when asked) buffers with their demos."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from small_models import small_dex
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.save_util import load_from_pkl
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from sb3_dex import DEX, BCExpert


def _observations(env_id: str, n: int = 20) -> list:
    env = gym.make(env_id)
    observations = []
    for i in range(n):
        obs, _ = env.reset(seed=100 + i)
        observations.append(obs)
    return observations


def _predictions(model: DEX, observations: list) -> np.ndarray:
    return np.stack([model.predict(obs, deterministic=True)[0] for obs in observations])


@pytest.mark.parametrize("estimator", ["knn", "bc"])
def test_save_load_round_trip(tmp_path, estimator):
    model = small_dex(
        gym.make("PointPickPlace-v0"), n_demos=2, expert_estimator=estimator, bc_kwargs=dict(net_arch=[16], pretrain_steps=10)
    )
    model.learn(150)
    observations = _observations("PointPickPlace-v0")
    expected = _predictions(model, observations)
    stats = {k: v.clone() for k, v in model.policy.normalizer.state_dict().items()}
    assert stats["stats.observation.count"] > 0
    model.save(tmp_path / "model.zip")

    without_env = DEX.load(tmp_path / "model.zip")
    assert without_env.replay_buffer is None
    np.testing.assert_array_equal(_predictions(without_env, observations), expected)
    for key, value in without_env.policy.normalizer.state_dict().items():
        assert th.equal(value, stats[key]), key

    with_env = DEX.load(tmp_path / "model.zip", env=gym.make("PointPickPlace-v0"))
    np.testing.assert_array_equal(_predictions(with_env, observations), expected)
    if estimator == "bc":
        assert isinstance(with_env.expert, BCExpert)
        for name, value in model.expert.state_dict().items():
            assert th.equal(value, with_env.expert.state_dict()[name]), name
        assert with_env._bc_pretrained
    # training continues (demos come back from the cache; the normaliser keeps its statistics)
    with_env.learn(100, reset_num_timesteps=False)
    assert with_env.replay_buffer.n_demo_transitions == 40
    assert with_env.policy.normalizer.stats["observation"].count > stats["stats.observation.count"]


def test_load_without_env_then_set_env_and_learn(tmp_path):
    model = small_dex(gym.make("PointPickPlace-v0"), n_demos=2)
    model.learn(100)
    model.save(tmp_path / "model.zip")
    loaded = DEX.load(tmp_path / "model.zip")
    loaded.set_env(gym.make("PointPickPlace-v0"))
    loaded.learn(100)
    assert loaded.replay_buffer.n_demo_transitions == 40
    assert "train/guidance_distance" in loaded.logger.name_to_value


def test_set_env_with_vec_env():
    model = small_dex(gym.make("PointPickPlace-v0"), n_demos=2)
    model.learn(60)
    model.set_env(DummyVecEnv([lambda: gym.make("PointPickPlace-v0")]))
    model.learn(60)


def test_replay_buffer_save_load_keeps_demos(tmp_path):
    model = small_dex(gym.make("PointPickPlace-v0"), n_demos=2)
    model.learn(150)
    demo_obs = model.replay_buffer.demo_store.observations["observation"].copy()
    agent_pos = model.replay_buffer.pos
    model.save(tmp_path / "model.zip")
    model.save_replay_buffer(tmp_path / "buffer.pkl")
    assert model.replay_buffer._valid_index is not None
    assert load_from_pkl(tmp_path / "buffer.pkl")._valid_index is None  # derived, so not saved

    resumed = DEX.load(tmp_path / "model.zip", env=gym.make("PointPickPlace-v0"))
    resumed.load_replay_buffer(tmp_path / "buffer.pkl")
    buffer = resumed.replay_buffer
    assert buffer.pos == agent_pos
    np.testing.assert_array_equal(buffer.demo_store.observations["observation"], demo_obs)
    assert buffer.demo_store.env is not None and buffer.demo_store.device == resumed.device
    samples = buffer.sample_demos(8)
    assert samples.next_actions.shape == (8, 3)
    resumed.learn(100, reset_num_timesteps=False)


def test_vecnormalize_statistics_survive_save_load(tmp_path):
    venv = VecNormalize(make_vec_env("PointPickPlace-v0", n_envs=2, seed=0), norm_reward=False, clip_obs=5.0)
    model = small_dex(venv, n_demos=2)
    model.learn(100)
    model.save(tmp_path / "model.zip")
    venv.save(tmp_path / "vecnormalize.pkl")
    eval_env = VecNormalize.load(tmp_path / "vecnormalize.pkl", make_vec_env("PointPickPlace-v0", n_envs=1))
    eval_env.training = False
    loaded = DEX.load(tmp_path / "model.zip", env=eval_env)
    obs = eval_env.reset()
    np.testing.assert_allclose(loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])
    assert not bool(loaded.policy.normalizer.enabled)


def test_in_memory_demos_must_be_passed_again_after_load(tmp_path):
    from sb3_dex.demos import DemoError, collect_demonstrations

    demos = collect_demonstrations("PointPickPlace-v0", 2, progress_bar=False)
    model = small_dex(gym.make("PointPickPlace-v0"), demonstrations=demos)
    model.learn(60)
    model.save(tmp_path / "model.zip")
    loaded = DEX.load(tmp_path / "model.zip", env=gym.make("PointPickPlace-v0"))
    with pytest.raises(DemoError, match="pass them again"):
        loaded.learn(60)
    loaded.add_demonstrations(demos)
    loaded.learn(60)


def test_demo_file_path_is_reloaded_lazily(tmp_path):
    from sb3_dex.demos import collect_demonstrations

    collect_demonstrations("PointPickPlace-v0", 2, progress_bar=False).save(tmp_path / "demos.npz")
    model = small_dex(gym.make("PointPickPlace-v0"), demonstrations=str(tmp_path / "demos.npz"))
    model.learn(60)
    model.save(tmp_path / "model.zip")
    loaded = DEX.load(tmp_path / "model.zip", env=gym.make("PointPickPlace-v0"))
    assert loaded.replay_buffer.n_demo_transitions == 0
    loaded.learn(60)
    assert loaded.replay_buffer.n_demo_transitions == 40

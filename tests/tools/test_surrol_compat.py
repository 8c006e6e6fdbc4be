"""The SurRoL adapter, run against a stand-in SurRoL package (tests/fake_surrol) that has SurRoL's API shape."""

from __future__ import annotations

import gc
import logging
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.envs.registration import registry
from small_models import FAST
from stable_baselines3.common.callbacks import EvalCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import SubprocVecEnv

from sb3_dex import DEX
from sb3_dex.compat import surrol as adapter
from sb3_dex.compat.surrol import (
    NUMPY_ALIASES,
    SURROL_TASKS,
    SurRoLInstanceError,
    SurRoLNotInstalledError,
    SurRoLNumpyError,
    env_id,
    restore_numpy_aliases,
)

FAKE_ROOT = Path(__file__).parents[1] / "fake_surrol"

#: task -> (observation size or None for a plain Box env, goal size, action size), from SurRoL
DIMS = {
    "NeedleReach": (7, 3, 5),
    "GauzeRetrieve": (19, 3, 5),
    "NeedlePick": (19, 3, 5),
    "PegTransfer": (19, 3, 5),
    "NeedleRegrasp": (35, 3, 10),
    "BiPegTransfer": (35, 3, 10),
    "ECMReach": (6, 3, 3),
    "MisOrient": (9, 1, 1),
    "StaticTrack": (10, 3, 3),
    "ActiveTrack": (10, None, 3),
}
#: the tasks that need numpy's removed aliases
USES_ALIASES = ("StaticTrack", "ActiveTrack")


@pytest.fixture
def fake_surrol(monkeypatch: pytest.MonkeyPatch):
    monkeypatch.syspath_prepend(str(FAKE_ROOT))
    yield
    # a failing test may leave an env open, and the stand-in's modules must not leak into other tests
    live = adapter._live_env()
    if live is not None:
        live.close()
    for name in [name for name in sys.modules if name == "surrol" or name.startswith("surrol.")]:
        del sys.modules[name]


@pytest.fixture
def numpy_without_aliases():
    missing = [name for name in NUMPY_ALIASES if not hasattr(np, name)]
    if "float" not in missing:
        pytest.skip("this numpy (< 1.24) still has np.float")
    yield
    for name in missing:
        if name in vars(np):
            delattr(np, name)


def _make(task: str, **kwargs) -> gym.Env:
    return gym.make(env_id(task), numpy_aliases=task in USES_ALIASES, **kwargs)


@pytest.mark.parametrize("task", list(SURROL_TASKS))
def test_spaces_and_time_limits_are_surrol_s(fake_surrol, numpy_without_aliases, task):
    from importlib import import_module

    obs_dim, goal_dim, action_dim = DIMS[task]
    env = _make(task)
    try:
        module, class_name, _ = SURROL_TASKS[task]
        surrol_class = getattr(import_module(module), class_name)
        assert env.spec.max_episode_steps == surrol_class._max_episode_steps
        assert env.action_space == spaces.Box(-1.0, 1.0, (action_dim,), np.float32)
        space = env.observation_space
        if goal_dim is None:
            assert isinstance(space, spaces.Box) and space.shape == (obs_dim,) and space.dtype == np.float32
        else:
            assert isinstance(space, spaces.Dict)
            assert {key: sub.shape for key, sub in space.spaces.items()} == {
                "observation": (obs_dim,),
                "achieved_goal": (goal_dim,),
                "desired_goal": (goal_dim,),
            }
            assert all(isinstance(sub, spaces.Box) and sub.dtype == np.float32 for sub in space.spaces.values())
        obs, info = env.reset(seed=0)
        assert space.contains(obs) and info == {}
        assert env.unwrapped.metadata["render_fps"] == (10 if task in ("ECMReach", "MisOrient", *USES_ALIASES) else 5)
    finally:
        env.close()


def test_reset_seed_drives_surrol_s_global_rng(fake_surrol):
    env = gym.make("SurRoL/NeedlePick-v0")
    first, _ = env.reset(seed=3)
    for _ in range(3):
        env.step(env.action_space.sample())
    np.random.uniform(size=10)  # whatever else used the global RNG in between
    again, _ = env.reset(seed=3)
    other, _ = env.reset(seed=4)
    unseeded, _ = env.reset()
    for key in first:
        np.testing.assert_array_equal(first[key], again[key])
    assert not np.allclose(first["desired_goal"], other["desired_goal"])
    assert not np.allclose(other["desired_goal"], unseeded["desired_goal"])
    with pytest.raises(ValueError, match=r"seeds in \[0, 2\*\*32\)"):
        env.reset(seed=2**40)
    env.close()


def test_truncation_at_surrol_s_50_steps_and_step_api(fake_surrol):
    env = gym.make("SurRoL/NeedlePick-v0")
    env.reset(seed=0)
    for t in range(1, 51):
        _, reward, terminated, truncated, info = env.step(np.zeros(5, dtype=np.float32))
        assert isinstance(reward, float) and reward in (-1.0, 0.0)
        assert isinstance(info["is_success"], float)
        assert not terminated
        assert truncated == (t == 50)
    env.close()


def test_active_track_truncates_at_500_and_terminates_from_surrol_s_done(fake_surrol, numpy_without_aliases):
    env = gym.make("SurRoL/ActiveTrack-v0", numpy_aliases=True)
    obs, _ = env.reset(seed=0)
    steps, terminated, truncated = 0, False, False
    while not (terminated or truncated):
        obs, _, terminated, truncated, info = env.step(env.unwrapped.expert_action(obs))
        steps += 1
    assert (steps, terminated, truncated) == (500, False, True)
    assert "achieved_goal" in info and "is_success" not in info
    env.reset(seed=0)
    steps, terminated, truncated = 0, False, False
    while not (terminated or truncated):
        # pushing the camera away: SurRoL ends the episode (done) once the target leaves the view
        _, _, terminated, truncated, _ = env.step(np.array([-1.0, 0.0, 0.0], dtype=np.float32))
        steps += 1
    assert terminated and not truncated and steps < 50
    env.close()


def test_dex_learns_with_surrol_s_oracle_collecting_the_demos(fake_surrol, caplog):
    env = gym.make("SurRoL/NeedlePick-v0")
    model = DEX("MultiInputPolicy", env, n_demos=3, seed=0, policy_kwargs=dict(net_arch=[32, 32]), **FAST)
    with caplog.at_level(logging.INFO, logger="sb3_dex"):
        model.learn(150)
    assert "scripted expert of SurRoL/NeedlePick-v0" in caplog.text
    store = model.replay_buffer.demo_store
    assert model.replay_buffer.n_demo_transitions == 150
    assert (store.rewards[: store.size()] == 0).any(), "the oracle's demos must reach the goal"
    assert "train/actor_loss" in model.logger.name_to_value
    # the demos were collected with the training env itself (no second instance), outside its Monitor
    assert len(model.env.envs[0].get_episode_rewards()) == 3
    model.env.close()


def test_a_second_live_instance_is_refused(fake_surrol):
    first = gym.make("SurRoL/NeedlePick-v0")
    for task in ("NeedlePick", "NeedleReach"):
        with pytest.raises(SurRoLInstanceError, match="SubprocVecEnv"):
            gym.make(env_id(task))
    first.close()
    second = gym.make("SurRoL/NeedleReach-v0")
    del second  # dropped without close(): the next env may reuse the world once it is collected
    third = gym.make("SurRoL/NeedlePick-v0")
    third.reset(seed=0)
    third.close()


def test_the_stand_in_shares_one_world_as_surrol_does(fake_surrol):
    """Why the refusal matters: two raw instances in one process see one world."""
    from surrol.tasks.needle_pick import NeedlePick

    first, second = NeedlePick(), NeedlePick()
    first.reset()
    before = first._get_obs()["observation"]
    second.reset()
    assert not np.allclose(first._get_obs()["observation"], before)
    second.close()
    with pytest.raises(RuntimeError, match="Not connected"):
        first._get_obs()
    del first, second
    gc.collect()


def test_without_surrol_the_ids_exist_and_making_one_says_how_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "surrol", None)
    assert all(env_id(task) in registry for task in SURROL_TASKS)
    with pytest.raises(SurRoLNotInstalledError, match=r"git clone https://github.com/med-air/SurRoL\.git"):
        gym.make("SurRoL/NeedlePick-v0")
    assert adapter._live_env() is None


def test_an_incomplete_surrol_install_is_named(fake_surrol, monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "surrol.tasks.needle_pick", None)
    with pytest.raises(SurRoLNotInstalledError, match=r"has no module surrol\.tasks\.needle_pick"):
        gym.make("SurRoL/NeedlePick-v0")
    (tmp_path / "task_needing_gym.py").write_text("import gym\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setitem(sys.modules, "gym", None)
    monkeypatch.setitem(SURROL_TASKS, "NeedleReach", ("task_needing_gym", "NeedleReach", 50))
    with pytest.raises(SurRoLNotInstalledError, match=r"missing \(gym\).*pip install gym"):
        gym.make("SurRoL/NeedleReach-v0")


def test_removed_numpy_aliases_fail_clearly_and_the_opt_in_restores_them(fake_surrol, numpy_without_aliases, caplog):
    with pytest.raises(SurRoLNumpyError, match=r"np\.float.*numpy_aliases=True"):
        gym.make("SurRoL/StaticTrack-v0")
    assert adapter._live_env() is None
    with caplog.at_level(logging.WARNING, logger="sb3_dex"):
        env = gym.make("SurRoL/StaticTrack-v0", numpy_aliases=True)
    assert "Restored the numpy aliases np.float, np.int" in caplog.text
    assert np.float is float
    assert restore_numpy_aliases() == []
    env.reset(seed=0)
    env.close()


def test_compute_reward_render_and_bad_actions(fake_surrol):
    env = gym.make("SurRoL/NeedlePick-v0", render_mode="rgb_array")
    obs, _ = env.reset(seed=0)
    goals = np.repeat(obs["desired_goal"][None], 8, axis=0)
    achieved = goals + np.linspace(0.0, 0.1, 8)[:, None]
    rewards = env.unwrapped.compute_reward(achieved, goals, [{}] * 8)
    assert rewards.shape == (8,) and rewards[0] == 0.0 and rewards[-1] == -1.0
    assert env.render().shape == (480, 640, 3)
    with pytest.raises(ValueError, match=r"shape \(5,\)"):
        env.step(np.zeros(3))
    with pytest.raises(ValueError, match="NaN"):
        env.step(np.full(5, np.nan))
    env.close()
    with pytest.raises(RuntimeError, match="is closed"):
        env.reset()
    with pytest.raises(ValueError, match="unknown SurRoL task"):
        adapter.SurRoLEnv("NeedleThreading")


def _subprocess_envs(n_envs: int) -> SubprocVecEnv:
    return make_vec_env(
        "sb3_dex.compat.surrol:SurRoL/NeedlePick-v0",
        n_envs=n_envs,
        vec_env_cls=SubprocVecEnv,
        vec_env_kwargs=dict(start_method="spawn"),  # spawn: the children get this test's sys.path (the stand-in)
    )


def _learn_with_evaluation(env, eval_env, log_path: Path) -> EvalCallback:
    callback = EvalCallback(eval_env, n_eval_episodes=1, eval_freq=100, log_path=str(log_path), verbose=0)
    model = DEX("MultiInputPolicy", env, n_demos=2, seed=0, policy_kwargs=dict(net_arch=[32, 32]), **FAST)
    model.learn(200, callback=callback)
    return callback


@pytest.mark.filterwarnings("ignore:Training and eval env are not of the same type")
def test_documented_pattern_train_in_process_and_evaluate_in_a_subprocess(fake_surrol, tmp_path):
    env = gym.make("SurRoL/NeedlePick-v0")
    eval_env = _subprocess_envs(1)
    try:
        assert len(_learn_with_evaluation(env, eval_env, tmp_path).evaluations_results) == 2
    finally:
        eval_env.close()
        env.close()


def test_documented_pattern_train_and_evaluate_in_subprocesses(fake_surrol, tmp_path):
    env, eval_env = _subprocess_envs(2), _subprocess_envs(1)
    try:
        # the demos are collected by an env made (and closed) in this process, which holds no other SurRoL env
        assert len(_learn_with_evaluation(env, eval_env, tmp_path).evaluations_results) == 1
    finally:
        eval_env.close()
        env.close()

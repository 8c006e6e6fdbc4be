"""robomimic-style HDF5 files, written here with h5py."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

h5py = pytest.importorskip("h5py")

from small_models import learn_briefly  # noqa: E402

import surgical_envs  # noqa: E402, F401  (registers the tasks)
from sb3_dex.demos import DemoError, Demonstrations, as_demonstrations, collect_demonstrations  # noqa: E402
from sb3_dex.demos.hdf5 import load_robomimic  # noqa: E402


@pytest.fixture(scope="module")
def reach_demos() -> Demonstrations:
    return collect_demonstrations("NeedleReach-v0", 2, progress_bar=False)


@pytest.fixture(scope="module")
def reach_env() -> gym.Env:
    env = gym.make("NeedleReach-v0")
    yield env
    env.close()


def write_goal_file(path, demos: Demonstrations, next_obs: bool = True, robomimic_names: bool = False) -> None:
    """robomimic's layout; with ``robomimic_names`` the observation is split into named float64 parts."""
    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        data.attrs["env_args"] = json.dumps({"env_name": "NeedleReach-v0", "type": 4, "env_kwargs": {}})
        for i, ep in enumerate(demos):
            group = data.create_group(f"demo_{i}")
            if robomimic_names:
                o = ep.observations
                parts = {
                    "robot0_eef_pos": o["observation"][:, :3],
                    "robot0_state": o["observation"][:, 3:],
                    "object": np.concatenate([o["achieved_goal"], np.zeros((len(o["achieved_goal"]), 3))], axis=1),
                    "goal": o["desired_goal"],
                }
                parts = {k: v.astype(np.float64) for k, v in parts.items()}
            else:
                parts = ep.observations
            for key, values in parts.items():
                group.create_dataset(f"obs/{key}", data=values[:-1])
                if next_obs:
                    group.create_dataset(f"next_obs/{key}", data=values[1:])
            group.create_dataset("actions", data=ep.actions)
            group.create_dataset("rewards", data=ep.rewards + 1.0)  # robomimic's sparse 1-on-success
            dones = np.zeros(len(ep), dtype=np.int64)
            dones[-1] = 1
            group.create_dataset("dones", data=dones)
            group.attrs["num_samples"] = len(ep)
        f.create_dataset("mask/valid", data=np.array([b"demo_1"]))


def test_goal_keys_are_inferred_and_steps_are_exact(tmp_path, reach_demos, reach_env):
    path = tmp_path / "reach.hdf5"
    write_goal_file(path, reach_demos)
    demos = load_robomimic(path, env=reach_env, dones="truncations", reward_offset=-1.0)
    assert demos.metadata["env_id"] == "NeedleReach-v0"
    assert demos.metadata["produced_by"]["env_args"]["env_name"] == "NeedleReach-v0"
    for ours, theirs in zip(reach_demos, demos, strict=True):
        for key in ours.observations:
            np.testing.assert_array_equal(theirs.observations[key], ours.observations[key])
        np.testing.assert_array_equal(theirs.actions, ours.actions)
        np.testing.assert_array_equal(theirs.rewards, ours.rewards)
        np.testing.assert_array_equal(theirs.truncations, ours.truncations)
        assert not theirs.terminations.any() and theirs.successes is None
    # robomimic's own reading of dones: terminal
    assert load_robomimic(path)[0].terminations[-1]
    # a .hdf5 path given to DEX is read with the inferred mapping
    assert as_demonstrations(path).n_transitions == reach_demos.n_transitions


def test_explicit_mapping_with_slices_and_no_next_obs(tmp_path, reach_demos, reach_env):
    path = tmp_path / "named.hdf5"
    write_goal_file(path, reach_demos, next_obs=False, robomimic_names=True)
    mapping = {"observation": ["robot0_eef_pos", "robot0_state"], "achieved_goal": "object[0:3]", "desired_goal": "goal"}
    demos = load_robomimic(path, mapping, env=reach_env)
    episode, ours = demos[0], reach_demos[0]
    # no next_obs: the last action's outcome is unknown, so it is dropped
    assert len(episode) == len(ours) - 1
    assert episode.observations["observation"].dtype == np.float32
    np.testing.assert_array_equal(episode.observations["observation"], ours.observations["observation"][:-1])
    np.testing.assert_array_equal(episode.observations["achieved_goal"], ours.observations["achieved_goal"][:-1])
    assert episode.truncations[-1]
    demos.check_spaces(reach_env.observation_space, reach_env.action_space)
    # a subset through robomimic's filter keys
    subset = load_robomimic(path, mapping, env=reach_env, filter_key="valid")
    np.testing.assert_array_equal(subset[0].actions, demos[1].actions)


def test_flat_observations_from_a_list_of_keys(tmp_path, reach_demos):
    path = tmp_path / "named.hdf5"
    write_goal_file(path, reach_demos, robomimic_names=True)
    demos = load_robomimic(path, ["robot0_eef_pos", "robot0_state", "goal"])
    assert demos.observation_keys is None and demos[0].observations.shape == (len(reach_demos[0]) + 1, 10)


def _edit(path, fn) -> None:
    with h5py.File(path, "a") as f:
        fn(f)


@pytest.mark.parametrize(
    ("edit", "kwargs", "message"),
    [
        (lambda f: f.move("data", "other"), {}, "no 'data' group"),
        (lambda f: [f["data"].move(k, "x" + k) for k in list(f["data"])], {}, "no demo_\\* groups"),
        (lambda f: None, {"obs_keys": ["nope"]}, "'nope' is not in the file"),
        (lambda f: None, {"obs_keys": ["goal[x]"]}, "cannot parse"),
        (lambda f: None, {"obs_keys": None}, "cannot infer"),
        (lambda f: None, {"obs_keys": ["goal"], "env": "reach"}, "obs_keys is a list, but the env has Dict"),
        (lambda f: None, {"obs_keys": {"observation": "goal"}, "env": "reach"}, "obs_keys maps to"),
        (
            lambda f: None,
            {"obs_keys": {"observation": "goal", "achieved_goal": "goal", "desired_goal": "goal"}, "env": "reach"},
            r"'observation' \(from \['goal'\]\) has shape \(3,\), the env expects \(7,\)",
        ),
        (lambda f: None, {"filter_key": "train"}, "no filter key 'train'"),
        (lambda f: f["data/demo_1"].pop("rewards"), {}, "demo_1 has no 'rewards'"),
        (lambda f: _shorten(f, "data/demo_0/dones"), {}, "'dones' has 49 entries"),
        (lambda f: _shorten(f, "data/demo_0/obs/goal"), {}, "'goal' has 49 rows"),
    ],
)
def test_every_mismatch_is_a_clear_error(tmp_path, reach_demos, reach_env, edit, kwargs, message):
    path = tmp_path / "named.hdf5"
    write_goal_file(path, reach_demos, robomimic_names=True)
    _edit(path, edit)
    kwargs = dict(kwargs)
    kwargs.setdefault("obs_keys", ["robot0_eef_pos", "robot0_state", "goal"])
    if kwargs.get("env") == "reach":
        kwargs["env"] = reach_env
    with pytest.raises(DemoError, match=message):
        load_robomimic(path, **kwargs)


def _shorten(f, name: str) -> None:
    values = f[name][()]
    del f[name]
    f.create_dataset(name, data=values[:-1])


def test_not_an_hdf5_file(tmp_path):
    path = tmp_path / "bad.hdf5"
    path.write_bytes(b"not hdf5")
    with pytest.raises(DemoError, match=r"cannot read .* as HDF5"):
        load_robomimic(path)


def test_dex_learns_from_an_hdf5_file(tmp_path, reach_demos):
    path = tmp_path / "reach.hdf5"
    write_goal_file(path, reach_demos)
    model = learn_briefly(gym.make("NeedleReach-v0"), str(path))
    assert model.replay_buffer.n_demo_transitions == reach_demos.n_transitions

"""Demonstrations: the file format, other formats, validation, the scripted-expert collector and the CLI."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from sb3_dex.demos import (
    DemoError,
    Demonstrations,
    Episode,
    NoExpertError,
    cached_demonstrations,
    collect_demonstrations,
    find_expert,
)

TESTS = Path(__file__).parents[1]


def test_collect_keeps_successful_episodes_with_metadata():
    demos = collect_demonstrations("PointPickPlace-v0", 5, seed=3, progress_bar=False)
    assert len(demos) == 5 and all(ep.succeeded for ep in demos)
    assert all(len(ep) == 20 for ep in demos)
    assert demos[0].truncations[-1] and not demos[0].terminations.any()
    meta = demos.metadata
    assert meta["env_id"] == "PointPickPlace-v0"
    assert meta["produced_by"]["source"] == "scripted expert" and meta["produced_by"]["seed"] == 3
    assert meta["observation_space"]["spaces"]["observation"]["shape"] == [5]
    assert meta["action_space"]["low"] == [-1.0, -1.0, -1.0]
    assert "stable-baselines3" in meta["versions"]


def test_collection_is_reproducible():
    a = collect_demonstrations("PointPickPlace-v0", 3, seed=7, progress_bar=False)
    b = collect_demonstrations("PointPickPlace-v0", 3, seed=7, progress_bar=False)
    for ea, eb in zip(a, b, strict=True):
        np.testing.assert_array_equal(ea.actions, eb.actions)
        np.testing.assert_array_equal(ea.observations["observation"], eb.observations["observation"])


def test_fixed_length_demos_for_env_without_success_flag():
    demos = collect_demonstrations("PointTrack-v0", 2, progress_bar=False)
    assert demos[0].successes is None
    assert demos.metadata["produced_by"]["require_success"] is False


def test_round_trip_is_exact_and_pickle_free(tmp_path):
    demos = collect_demonstrations("PointPickPlace-v0", 3, progress_bar=False)
    path = tmp_path / "demos.npz"
    demos.save(path)
    with np.load(path, allow_pickle=False) as npz:
        assert all(npz[key].dtype != object for key in npz.files)
        assert {"meta", "episode_lengths", "obs.observation", "actions", "successes"} <= set(npz.files)
        assert json.loads(str(npz["meta"]))["format"] == "sb3_dex.demos"
    loaded = Demonstrations.load(path)
    assert len(loaded) == 3 and loaded.metadata["env_id"] == "PointPickPlace-v0"
    for a, b in zip(demos, loaded, strict=True):
        for key in a.observations:
            np.testing.assert_array_equal(a.observations[key], b.observations[key])
        for field in ("actions", "rewards", "terminations", "truncations", "successes"):
            np.testing.assert_array_equal(getattr(a, field), getattr(b, field))


def test_box_observations_round_trip(tmp_path):
    demos = collect_demonstrations("PointTrack-v0", 2, progress_bar=False)
    demos.save(tmp_path / "track.npz")
    loaded = Demonstrations.load(tmp_path / "track.npz")
    np.testing.assert_array_equal(loaded[1].observations, demos[1].observations)
    loaded.check_spaces(gym.make("PointTrack-v0").observation_space, gym.make("PointTrack-v0").action_space)


def test_minari_style_episode_dicts():
    demos = collect_demonstrations("PointPickPlace-v0", 2, progress_bar=False)
    minari = [
        {
            "observations": ep.observations,
            "actions": ep.actions,
            "rewards": ep.rewards,
            "terminations": ep.terminations,
            "truncations": ep.truncations,
            "infos": {"is_success": ep.successes},
        }
        for ep in demos
    ]
    rebuilt = Demonstrations(minari)
    np.testing.assert_array_equal(rebuilt[0].successes, demos[0].successes)
    # a list of observation dicts works too
    as_list = {**minari[0], "observations": [{k: v[t] for k, v in demos[0].observations.items()} for t in range(21)]}
    assert Episode.from_mapping(as_list).observations["observation"].shape == (21, 5)


def _surrol_style_file(path: Path, demos: Demonstrations) -> None:
    obs = np.empty((len(demos), 21), dtype=object)
    info = np.empty((len(demos), 20), dtype=object)
    for i, ep in enumerate(demos):
        for t in range(21):
            obs[i, t] = {k: v[t] for k, v in ep.observations.items()}
        for t in range(20):
            info[i, t] = {"is_success": float(ep.successes[t])}
    np.savez_compressed(path, acs=np.stack([ep.actions for ep in demos]), obs=obs, info=info)


def test_surrol_files_need_explicit_trust_and_convert(tmp_path):
    demos = collect_demonstrations("PointPickPlace-v0", 2, progress_bar=False)
    path = tmp_path / "data_PointPickPlace_random_2.npz"
    _surrol_style_file(path, demos)
    with pytest.raises(DemoError, match="trusted=True"):
        Demonstrations.load(path)
    with pytest.warns(UserWarning, match="pickle enabled"):
        loaded = Demonstrations.load(path, trusted=True)
    np.testing.assert_allclose(loaded[1].rewards, demos[1].rewards)
    np.testing.assert_array_equal(loaded[1].observations["desired_goal"], demos[1].observations["desired_goal"])
    assert loaded.metadata["env_id"] == "PointPickPlace-v0"
    loaded.save(tmp_path / "safe.npz")
    Demonstrations.load(tmp_path / "safe.npz")


class _Payload:
    def __init__(self, marker: str):
        self.marker = marker

    def __reduce__(self):
        return (Path.write_text, (Path(self.marker), "executed"))


def test_crafted_pickle_payload_is_not_executed_without_opt_in(tmp_path):
    marker = tmp_path / "pwned"
    obs = np.empty((1, 2), dtype=object)
    obs[0, 0] = obs[0, 1] = _Payload(str(marker))
    np.savez(tmp_path / "evil.npz", acs=np.zeros((1, 1, 3)), obs=obs)
    with pytest.raises(DemoError, match="pickled objects"):
        Demonstrations.load(tmp_path / "evil.npz")
    assert not marker.exists()
    result = subprocess.run(
        [sys.executable, "-m", "sb3_dex.demos", "info", str(tmp_path / "evil.npz")], capture_output=True, text=True
    )
    assert result.returncode == 2 and "--trusted" in result.stderr
    assert not marker.exists()


@pytest.mark.parametrize("damage", ["truncate", "garbage", "empty"])
def test_damaged_files_give_a_clear_error(tmp_path, damage):
    path = tmp_path / "demos.npz"
    collect_demonstrations("PointPickPlace-v0", 2, progress_bar=False).save(path)
    data = path.read_bytes()
    path.write_bytes({"truncate": data[: len(data) // 2], "garbage": b"\x00" * 100, "empty": b""}[damage])
    with pytest.raises(DemoError, match="truncated or corrupt"):
        Demonstrations.load(path)


def test_inconsistent_arrays_are_refused(tmp_path):
    path = tmp_path / "demos.npz"
    collect_demonstrations("PointPickPlace-v0", 2, progress_bar=False).save(path)
    with np.load(path) as npz:
        arrays = {k: npz[k] for k in npz.files}
    arrays["actions"] = arrays["actions"][:-3]
    np.savez(path, **arrays)
    with pytest.raises(DemoError, match="'actions' has 37 rows"):
        Demonstrations.load(path)


def test_episode_validation():
    with pytest.raises(DemoError, match="needs 3 observations"):
        Episode(np.zeros((2, 4)), np.zeros((2, 1)), np.zeros(2))
    with pytest.raises(DemoError, match="at least one action"):
        Episode(np.zeros((1, 4)), np.zeros((0, 1)), np.zeros(0))
    with pytest.raises(DemoError, match="no demonstration episodes"):
        Demonstrations([])
    with pytest.raises(DemoError, match="episode 1 does not match episode 0"):
        Demonstrations(
            [
                Episode(np.zeros((2, 4)), np.zeros((1, 1)), np.zeros(1)),
                Episode(np.zeros((2, 5)), np.zeros((1, 1)), np.zeros(1)),
            ]
        )


def test_actions_outside_bounds_are_refused():
    demos = collect_demonstrations("PointPickPlace-v0", 1, progress_bar=False)
    demos[0].actions[4] = 3.0
    env = gym.make("PointPickPlace-v0")
    with pytest.raises(DemoError, match=r"episode 0 step 4: action .* outside the env's action bounds"):
        demos.check_spaces(env.observation_space, env.action_space)


def test_env_without_expert():
    from stable_baselines3.common.envs import BitFlippingEnv

    with pytest.raises(NoExpertError, match="no scripted expert"):
        find_expert(BitFlippingEnv(continuous=True))


def test_cache_collects_once(tmp_path):
    demos, path, collected = cached_demonstrations("PointPickPlace-v0", 2, seed=1, cache_dir=tmp_path, progress_bar=False)
    again, path2, collected2 = cached_demonstrations("PointPickPlace-v0", 2, seed=1, cache_dir=tmp_path, progress_bar=False)
    assert collected and not collected2 and path == path2
    np.testing.assert_array_equal(demos[0].actions, again[0].actions)
    path.write_bytes(b"broken")
    _, _, recollected = cached_demonstrations("PointPickPlace-v0", 2, seed=1, cache_dir=tmp_path, progress_bar=False)
    assert recollected


def test_cli_collect_and_info(tmp_path):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")])}
    out = tmp_path / "demos.npz"
    command = [sys.executable, "-m", "sb3_dex.demos", "collect", "--env", "PointPickPlace-v0", "-n", "2", "-o", str(out)]
    result = subprocess.run([*command, "--gym-packages", "toy_envs"], capture_output=True, text=True, env=env)
    assert result.returncode == 0, result.stderr
    assert "saved 2 episodes" in result.stdout
    info = subprocess.run([sys.executable, "-m", "sb3_dex.demos", "info", str(out)], capture_output=True, text=True)
    assert info.returncode == 0 and "PointPickPlace-v0" in info.stdout
    missing = subprocess.run(
        [sys.executable, "-m", "sb3_dex.demos", "info", str(tmp_path / "nope.npz")], capture_output=True, text=True
    )
    assert missing.returncode == 2 and "not found" in missing.stderr

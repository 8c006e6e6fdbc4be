"""Minari datasets in and out, made locally with minari itself (nothing is downloaded)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

minari = pytest.importorskip("minari")
from minari.data_collector import EpisodeBuffer  # noqa: E402
from small_models import learn_briefly  # noqa: E402

import surgical_envs  # noqa: E402, F401  (registers the tasks)
from sb3_dex.demos import DemoError, Demonstrations, as_demonstrations, collect_demonstrations  # noqa: E402
from sb3_dex.demos.minari import from_minari, to_minari  # noqa: E402

# the dataset fields Minari asks for; absent, it warns about each
CREDITS = {"author": "sb3_dex tests", "author_email": "tests@example.org", "code_permalink": "tests/demos/test_minari.py"}


@pytest.fixture(autouse=True)
def _minari_root(tmp_path, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))


@pytest.fixture(scope="module")
def reach_demos() -> Demonstrations:
    return collect_demonstrations("NeedleReach-v0", 3, progress_bar=False)


def assert_same(a: Demonstrations, b: Demonstrations) -> None:
    assert len(a) == len(b)
    for ep_a, ep_b in zip(a, b, strict=True):
        if isinstance(ep_a.observations, dict):
            assert list(ep_a.observations) == list(ep_b.observations)
            for key in ep_a.observations:
                assert ep_a.observations[key].dtype == ep_b.observations[key].dtype
                np.testing.assert_array_equal(ep_a.observations[key], ep_b.observations[key])
        else:
            np.testing.assert_array_equal(ep_a.observations, ep_b.observations)
        for name in ("actions", "rewards", "terminations", "truncations", "successes"):
            x, y = getattr(ep_a, name), getattr(ep_b, name)
            assert (x is None) == (y is None), name
            if x is not None:
                assert x.dtype == y.dtype, name
                np.testing.assert_array_equal(x, y, err_msg=name)


def test_round_trip_through_minari_is_exact(reach_demos):
    dataset = to_minari(reach_demos, "sb3dex/needle-reach/expert-v0", **CREDITS)
    assert dataset.total_episodes == 3 and dataset.total_steps == reach_demos.n_transitions
    # the env spec is recorded: Minari users can recover the env
    assert dataset.env_spec.id == "NeedleReach-v0"
    env = dataset.recover_environment()
    assert env.observation_space == gym.make("NeedleReach-v0").observation_space
    env.close()
    # Minari's own view of an episode: reset info included, so T + 1 success flags
    episode = next(dataset.iterate_episodes())
    assert episode.infos["is_success"].shape == (len(reach_demos[0]) + 1,)

    loaded = from_minari("sb3dex/needle-reach/expert-v0")
    assert_same(reach_demos, loaded)
    assert loaded.metadata == {**reach_demos.metadata, "observation_keys": reach_demos.observation_keys}
    assert_same(reach_demos, as_demonstrations("minari:sb3dex/needle-reach/expert-v0"))


def test_dataset_folder_and_open_dataset_are_accepted(reach_demos, tmp_path):
    dataset = to_minari(reach_demos, "reach-v0", **CREDITS)
    folder = tmp_path / "minari" / "reach-v0"
    assert_same(from_minari(folder), from_minari(folder / "data"))
    assert_same(reach_demos, from_minari(dataset))
    assert len(from_minari(dataset, episode_indices=[2])) == 1


def _foreign_dataset(dataset_id: str, with_success: bool, flat: bool = False) -> None:
    """A dataset written by Minari alone, as another project would: no sb3_dex record, the reset info included.

    The flat one comes from a toy task registered with a class, whose spec gymnasium cannot serialise: it is
    written without an env, from the spaces alone.
    """
    env = gym.make("PointTrack-v0") if flat else gym.make("NeedleReach-v0")
    buffers = [
        EpisodeBuffer(
            id=i,
            observations=ep.observations,
            actions=ep.actions,
            rewards=list(ep.rewards),
            terminations=list(ep.terminations),
            truncations=list(ep.truncations),
            infos={"is_success": np.concatenate([[0.0], ep.successes])} if with_success else {},
        )
        for i, ep in enumerate(collect_demonstrations(env, 2, progress_bar=False))
    ]
    minari.create_dataset_from_buffers(
        dataset_id,
        buffers,
        env=None if flat else env,
        eval_env=None if flat else env,
        observation_space=env.observation_space,
        action_space=env.action_space,
        algorithm_name="scripted",
        description="test",
        **CREDITS,
    )


def test_foreign_goal_dataset_with_success_flags():
    _foreign_dataset("reach-v1", with_success=True)
    demos = from_minari("reach-v1")
    assert demos.metadata["env_id"] == "NeedleReach-v0"
    assert demos.metadata["produced_by"] == {"source": "Minari dataset", "dataset_id": "reach-v1"}
    assert set(demos.observation_keys or ()) == {"observation", "achieved_goal", "desired_goal"}
    # the reset info is dropped: one flag per step
    assert len(demos[0].successes) == len(demos[0]) and demos[0].succeeded
    assert demos[0].truncations[-1] or demos[0].terminations[-1]
    env = gym.make("NeedleReach-v0")
    demos.check_spaces(env.observation_space, env.action_space)


@pytest.mark.filterwarnings("ignore:.*(eval_env|env_spec).* None:UserWarning")
def test_foreign_flat_dataset_without_success_flags():
    _foreign_dataset("track-v0", with_success=False, flat=True)
    demos = from_minari("track-v0")
    assert demos.observation_keys is None and demos[0].successes is None
    assert demos[0].observations.shape == (len(demos[0]) + 1, *gym.make("PointTrack-v0").observation_space.shape)


def test_unknown_dataset_names_the_local_ones(reach_demos):
    to_minari(reach_demos, "known-v0", **CREDITS)
    with pytest.raises(DemoError, match=r"no local Minari dataset 'missing-v0'.*known-v0"):
        from_minari("missing-v0")


def test_unsupported_spaces_are_refused():
    env = gym.make("CartPole-v1")
    obs, _ = env.reset(seed=0)
    buffer = EpisodeBuffer(
        id=0, observations=np.stack([obs, obs]), actions=[0], rewards=[1.0], terminations=[False], truncations=[True], infos={}
    )
    minari.create_dataset_from_buffers(
        "cartpole-v0", [buffer], env=env, eval_env=env, algorithm_name="x", description="x", **CREDITS
    )
    with pytest.raises(DemoError, match="Box action space"):
        from_minari("cartpole-v0")


def test_demos_for_another_env_are_refused(reach_demos):
    with pytest.raises(DemoError, match="shape differs"):
        to_minari(reach_demos, "wrong-v0", env="NeedlePick-v0", **CREDITS)


def test_dex_learns_from_a_minari_dataset(reach_demos):
    to_minari(reach_demos, "reach-expert-v0", **CREDITS)
    env = gym.make("NeedleReach-v0")
    model = learn_briefly(env, "minari:reach-expert-v0")
    assert model.replay_buffer.n_demo_transitions == reach_demos.n_transitions

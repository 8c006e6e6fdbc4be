"""The observation normaliser on its own: running statistics, clipping, shared goal statistics, switching off, state_dict."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from gymnasium import spaces

from sb3_dex.normalization import ObservationNormalizer, RunningStat, default_input_keys

GOAL_SPACE = spaces.Dict(
    {
        "observation": spaces.Box(-np.inf, np.inf, (3,)),
        "achieved_goal": spaces.Box(-np.inf, np.inf, (2,)),
        "desired_goal": spaces.Box(-np.inf, np.inf, (2,)),
    }
)


def _goal_batch(rng: np.random.Generator, n: int) -> dict[str, np.ndarray]:
    return {
        "observation": rng.normal(3.0, 2.0, (n, 3)),
        "achieved_goal": rng.normal(-1.0, 0.5, (n, 2)),
        "desired_goal": rng.normal(1.0, 1.5, (n, 2)),
    }


def _expected(x: np.ndarray, mean: np.ndarray, std: np.ndarray, raw_clip: float, norm_clip: float) -> np.ndarray:
    return np.clip((np.clip(x, -raw_clip, raw_clip) - mean) / std, -norm_clip, norm_clip)


def test_running_stat_equals_numpy_over_several_batches() -> None:
    rng = np.random.default_rng(0)
    batches = [rng.normal(2.0, 3.0, (n, 4)) for n in (5, 17, 1)]
    stat = RunningStat(4, eps=0.01)
    for batch in batches:
        stat.update(batch)
    data = np.concatenate(batches)
    assert stat.count.item() == len(data)
    np.testing.assert_allclose(stat.mean.numpy(), data.mean(0), rtol=1e-6)
    np.testing.assert_allclose(stat.std.numpy(), data.std(0), rtol=1e-5)


def test_std_floor() -> None:
    stat = RunningStat(3, eps=0.01)
    # a constant column and a nearly constant one end on the floor, the third one keeps its own std
    stat.update(np.array([[1.0, 5.0, 0.0], [1.0, 5.001, 2.0]]))
    np.testing.assert_allclose(stat.std.numpy(), [0.01, 0.01, 1.0], rtol=1e-6)
    np.testing.assert_allclose(stat.mean.numpy(), [1.0, 5.0005, 1.0], rtol=1e-6)


def test_box_forward_normalises_and_clips() -> None:
    rng = np.random.default_rng(1)
    space = spaces.Box(-np.inf, np.inf, (4,))
    norm = ObservationNormalizer(space, None, raw_clip=10.0, norm_clip=2.0, eps=0.01)
    data = rng.normal(0.0, 4.0, (50, 4))
    data[0, 0] = 500.0  # clipped to the raw bound before it enters the statistics
    norm.update(data)
    clipped = np.clip(data, -10.0, 10.0)
    mean, std = clipped.mean(0), clipped.std(0)
    np.testing.assert_allclose(norm.mean.numpy(), mean, rtol=1e-5)
    np.testing.assert_allclose(norm.std.numpy(), std, rtol=1e-5)

    x = np.array([[0.0, 1.0, -30.0, 1e4], [mean[0], mean[1] + 10 * std[1], mean[2], -1e4]])
    out = norm(th.as_tensor(x, dtype=th.float32)).numpy()
    np.testing.assert_allclose(out, _expected(x, mean, std, 10.0, 2.0), rtol=1e-5, atol=1e-6)
    assert out[1, 0] == pytest.approx(0.0, abs=1e-5)
    assert out[1, 1] == 2.0 and out[0, 3] == 2.0 and out[1, 3] == -2.0


def test_goal_keys_share_one_statistic() -> None:
    rng = np.random.default_rng(2)
    norm = ObservationNormalizer(GOAL_SPACE, default_input_keys(GOAL_SPACE))
    assert norm.input_keys == ("observation", "desired_goal")
    assert set(norm.stats) == {"observation", "goal"}
    first, second = _goal_batch(rng, 20), _goal_batch(rng, 7)
    norm.update(first)
    norm.update(second)
    goals = np.concatenate([first["achieved_goal"], first["desired_goal"], second["achieved_goal"], second["desired_goal"]])
    observations = np.concatenate([first["observation"], second["observation"]])
    assert norm.stat("achieved_goal") is norm.stat("desired_goal")
    assert norm.stat("desired_goal").count.item() == len(goals)
    np.testing.assert_allclose(norm.stat("desired_goal").mean.numpy(), goals.mean(0), rtol=1e-6)
    np.testing.assert_allclose(norm.stat("desired_goal").std.numpy(), goals.std(0), rtol=1e-5)

    # the network input is observation ‖ desired_goal, each part with its own statistic
    mean = np.concatenate([observations.mean(0), goals.mean(0)])
    std = np.concatenate([observations.std(0), goals.std(0)])
    batch = _goal_batch(rng, 4)
    out = norm({key: th.as_tensor(value, dtype=th.float32) for key, value in batch.items()}).numpy()
    x = np.concatenate([batch["observation"], batch["desired_goal"]], axis=1)
    np.testing.assert_allclose(out, _expected(x, mean, std, 200.0, 5.0), rtol=1e-5, atol=1e-6)


def test_disabled_only_concatenates() -> None:
    rng = np.random.default_rng(3)
    norm = ObservationNormalizer(GOAL_SPACE, ("observation", "desired_goal"), enabled=False)
    norm.update(_goal_batch(rng, 10))
    batch = {key: value * 100 for key, value in _goal_batch(rng, 3).items()}
    out = norm({key: th.as_tensor(value, dtype=th.float32) for key, value in batch.items()})
    expected = np.concatenate([batch["observation"], batch["desired_goal"]], axis=1).astype(np.float32)
    np.testing.assert_array_equal(out.numpy(), expected)

    norm.set_enabled(True)
    assert bool(norm.enabled)
    assert not np.allclose(norm({key: th.as_tensor(v, dtype=th.float32) for key, v in batch.items()}).numpy(), expected)


def test_state_dict_round_trip_rebuilds_mean_and_std() -> None:
    rng = np.random.default_rng(4)
    keys = ("observation", "desired_goal")
    source = ObservationNormalizer(GOAL_SPACE, keys, raw_clip=50.0, norm_clip=3.0)
    source.update(_goal_batch(rng, 30))
    state = source.state_dict()
    # the laid-out mean/std are derived, so they are not saved; the flag and the running sums are
    assert "mean" not in state and "std" not in state
    assert {"enabled", "stats.goal.count", "stats.observation.total_sq"} <= set(state)

    target = ObservationNormalizer(GOAL_SPACE, keys, enabled=False, raw_clip=50.0, norm_clip=3.0)
    target.load_state_dict(state)
    assert bool(target.enabled)
    np.testing.assert_array_equal(target.mean.numpy(), source.mean.numpy())
    np.testing.assert_array_equal(target.std.numpy(), source.std.numpy())
    batch = {key: th.as_tensor(value, dtype=th.float32) for key, value in _goal_batch(rng, 5).items()}
    th.testing.assert_close(target(batch), source(batch), rtol=0, atol=0)

    # further updates continue from the loaded sums, exactly as in the source
    more = _goal_batch(rng, 6)
    source.update(more)
    target.update(more)
    np.testing.assert_array_equal(target.std.numpy(), source.std.numpy())
